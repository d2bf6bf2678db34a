"""`camon run --in-process` and `camon eval --in-process` (camon.tools.local_team):
the episode a real `camon run` gives, from the same parts as tasks of one
process over the in-process bus; what it refuses; Ctrl-C."""

import json
import os
import signal
import subprocess
import sys
import threading

import pytest

from camon.tools.evaluate import EvalConfig, run_eval
from camon.tools.executor import child_result
from camon.tools.launcher import RunError
from camon.tools.report import TEAM_KINDS
from tests.test_run_cli import CAMON, assert_all_gone, processes_with

# Small house, 150 steps: 6 consultations, 3 handoffs and 7 findings on seed 1,
# so the comparison covers the protocol's traffic, not only the motion.
EPISODE = ["--agents", "3", "--seed", "1", "--house", "small", "--max-steps", "150", "--quiet"]


def _run(tmp_path, name: str, *extra: str) -> dict:
    out = tmp_path / f"{name}.json"
    p = subprocess.run([CAMON, "run", *EPISODE, "--team", f"lt{name}{os.getpid()}", "--out", str(out), *extra],
                       capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr[-3000:]
    return json.loads(out.read_text())


def _team_traffic(r: dict) -> dict:
    c = r["comm"]
    return {"by_kind": {k: n for k, n in c["by_kind"].items() if k in TEAM_KINDS},
            **{k: c[k] for k in ("messages", "bytes", "consultations", "handoffs", "interrupts", "findings",
                                 "foregone", "messages_per_consultation", "remote_consultations", "traffic",
                                 "maps")},
            "asks": [a[2:] for a in c["ask_log"]],  # outcome and robot, in order (not times)
            "leaders": [(x["epoch"], x["holder"], x["round"], x["why"]) for x in r["leaders"]]}


@pytest.mark.slow
def test_the_in_process_episode_is_the_real_runs(tmp_path):
    real = _run(tmp_path, "real")
    local = _run(tmp_path, "local", "--in-process")
    assert local["config"]["in_process"] is True and "in_process" not in real["config"]
    assert local["metrics"] == real["metrics"]
    assert local["found"] == real["found"] and len(real["found"]) >= 2
    assert _team_traffic(local) == _team_traffic(real)
    assert real["comm"]["consultations"] >= 3 and real["comm"]["handoffs"] >= 1  # the protocol was exercised
    assert real["comm"]["maps"] > 0 and real["comm"]["wire"]["messages"]["map"] == real["comm"]["maps"]
    assert [(a["id"], a["steps"], a["path_length"], a["found"]) for a in local["agents"]] == \
        [(a["id"], a["steps"], a["path_length"], a["found"]) for a in real["agents"]]
    assert local["invariants"] == real["invariants"] == {"double_locks": 0, "split_brain_epochs": 0}
    assert os.path.exists(os.path.join(local["config"]["log_dir"], "team.log"))


@pytest.mark.parametrize("extra,msg", [
    (["--chaos", "kill-leader@20"], "--chaos"),
    (["--dashboard", "8799"], "--dashboard"),
    (["--clock", "realtime"], "lockstep"),
    (["--policy", "random-walk"], "camon policy"),
])
def test_in_process_refuses_what_needs_processes(extra, msg):
    p = subprocess.run([CAMON, "run", "--in-process", *extra], capture_output=True, text=True, timeout=60)
    assert p.returncode == 2
    assert "--in-process" in p.stderr and msg in p.stderr


def test_eval_refuses_in_process_on_a_cluster(tmp_path):
    cfg = EvalConfig(organizations=["camon"], agents=[2], seeds=[0], out=str(tmp_path), in_process=True,
                     cluster="127.0.0.1:6379")
    with pytest.raises(ValueError, match="--in-process"):
        cfg.validate()


@pytest.mark.slow
def test_eval_in_process_writes_episodes_and_a_table(tmp_path):
    cfg = EvalConfig(organizations=["camon", "independent"], agents=[2], seeds=[0, 1], out=str(tmp_path), goals=2,
                     max_steps=40, house="small", greedy=False, in_process=True, jobs=2)
    table = run_eval(cfg, out=open(os.devnull, "w"))
    assert table["missing"] == 0
    for org in ("camon", "independent"):
        for seed in (0, 1):
            r = json.loads((tmp_path / "episodes" / f"{org}-2r-seed{seed}.json").read_text())
            assert r["config"]["in_process"] is True and r["config"]["organization"] == org
            assert r["config"]["seed"] == seed and r["metrics"]["steps"] <= 40
    assert [(r["organization"], r["episodes"]) for r in table["rows"]] == [("camon", 2), ("independent", 2)]
    md = (tmp_path / "table.md").read_text()
    assert "(`--in-process`" in md and "camon 2 robots (2 of 2), independent 2 robots (2 of 2)" in md


@pytest.mark.slow
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_an_in_process_run_stops_on_a_signal(sig):
    team = f"ltsig{os.getpid()}{int(sig)}"
    p = subprocess.Popen([CAMON, "run", "--in-process", "--agents", "2", "--max-steps", "100000", "--team", team],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        line = p.stderr.readline()  # the first progress line: the episode runs
        assert line.startswith("step"), line
        assert len(processes_with(team)) == 1  # camon itself holds every part: no child
        p.send_signal(sig)
        rc = p.wait(timeout=30)
        assert rc == 130
        assert "interrupted" in p.stderr.read()
        assert_all_gone(team)
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()


def test_a_result_larger_than_the_pipe_is_read_while_the_child_runs():
    # 500 kB before the result: a parent that read only after the child's exit
    # would wait forever on a child blocked writing into a full pipe.
    code = "import json; print('x' * 300000); print(json.dumps({'n': 7, 'pad': 'y' * 200000}))"
    assert child_result([sys.executable, "-c", code], threading.Event())["n"] == 7


@pytest.mark.parametrize("code,msg", [
    ("print('no json here')", "not its result JSON"),
    ("import sys; print('{}'); sys.exit(3)", "exit 3"),
])
def test_a_child_without_a_result_is_a_run_error(code, msg):
    with pytest.raises(RunError, match=msg):
        child_result([sys.executable, "-c", code], threading.Event())
