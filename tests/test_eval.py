"""camon eval: the aggregation on hand-made episode files, and (slow) a real
evaluation of 2 organizations x 2 team sizes x 3 seeds, interrupted with
SIGINT and resumed, whose table must match the episodes' result JSON."""

from __future__ import annotations

import json
import os
import signal
import statistics
import subprocess
import sys
import time
from pathlib import Path

import cv2
import pytest

from camon.tools.evaluate import EvalConfig, aggregate, episode_name, markdown, run_eval


def _episode(progress: float, messages: int, mpc: float | None) -> dict:
    return {"metrics": {"success": float(progress == 1.0), "progress": progress, "spl": progress / 2,
                        "ppl": progress / 4, "steps": 100}, "comm": {"messages": messages,
                                                                     "messages_per_consultation": mpc},
            "wall_s": 1.0}


def test_aggregate_means_and_spread_by_hand(tmp_path):
    cfg = EvalConfig(organizations=["camon"], agents=[2], seeds=[0, 1, 2], out=str(tmp_path), greedy=False)
    eps = tmp_path / "episodes"
    eps.mkdir()
    for seed, (p, m, c) in enumerate([(1.0, 10, 2.0), (0.5, 20, 2.5), (0.0, 30, None)]):
        (eps / f"{episode_name('camon', 2, seed)}.json").write_text(json.dumps(_episode(p, m, c)))
    (row,) = aggregate(cfg)
    assert row["episodes"] == 3 and row["seeds"] == [0, 1, 2]
    assert row["progress"] == 0.5 and row["progress_sd"] == 0.5
    assert row["success"] == round(1 / 3, 4)
    assert row["messages"] == 20.0 and row["messages_sd"] == 10.0
    assert row["messages_per_consultation"] == 2.25  # the episode without consultations left out
    md = markdown([row], cfg)
    assert "| camon | 2 | 3 | 0.333 ± 0.577 | 0.500 ± 0.500 |" in md


def test_old_result_files_load_and_a_missing_metric_is_absent_not_zero(tmp_path):
    cfg = EvalConfig(organizations=["camon"], agents=[2], seeds=[0, 1], out=str(tmp_path), greedy=False)
    eps = tmp_path / "episodes"
    eps.mkdir()
    old = _episode(1.0, 10, 2.0)  # a file of the first rounds: no makespan, time_spl, ppl_multion
    new = _episode(1.0, 10, 2.0)
    new["metrics"].update(makespan=120.0, time_spl=0.5, ppl_multion=0.3, l_star=9.5, t_star=60.0)
    (eps / f"{episode_name('camon', 2, 0)}.json").write_text(json.dumps(old))
    (eps / f"{episode_name('camon', 2, 1)}.json").write_text(json.dumps(new))
    (row,) = aggregate(cfg)
    assert row["episodes"] == 2 and row["progress"] == 1.0
    assert row["makespan"] == 120.0 and row["time_spl"] == 0.5 and row["ppl_multion"] == 0.3
    # Only one seed has it: an absent figure is not averaged in as 0.
    md = markdown([row], cfg)
    assert "| 120.0 ± 0.0 | 0.500 ± 0.000 |" in md
    old_only = EvalConfig(organizations=["camon"], agents=[2], seeds=[0], out=str(tmp_path), greedy=False)
    (row,) = aggregate(old_only)
    assert row["makespan"] is None and row["time_spl"] is None
    assert "| - | - |" in markdown([row], old_only)


def test_a_failed_episode_is_recorded_and_retried(tmp_path):
    cfg = EvalConfig(organizations=["camon"], agents=[2], seeds=[0, 1], out=str(tmp_path), greedy=False)
    calls = []

    def runner(cfg, org, n, seed, stop):
        calls.append(seed)
        if seed == 1 and calls.count(1) == 1:
            raise RuntimeError("the simulator died mid-episode")
        return _episode(1.0, 5, 2.0)

    t = run_eval(cfg, runner=runner, out=open(os.devnull, "w"))
    assert t["missing"] == 1 and calls == [0, 1]
    err = json.loads((tmp_path / "episodes" / f"{episode_name('camon', 2, 1)}.json").read_text())
    assert "simulator died" in err["error"]
    t = run_eval(cfg, runner=runner, out=open(os.devnull, "w"))
    assert t["missing"] == 0 and calls == [0, 1, 1]  # only the failed one ran again
    assert t["rows"][0]["episodes"] == 2


def test_bad_arguments_exit_2(tmp_path):
    for args in (["--organizations", "camon,nope"], ["--agents", "0"], ["--seeds", "5-1"], ["--goals", "0"]):
        r = subprocess.run([sys.executable, "-m", "camon.tools.cli", "eval", "--out", str(tmp_path), *args],
                           capture_output=True, text=True, timeout=60)
        assert r.returncode == 2, (args, r.stderr)
        assert "eval" in r.stderr


@pytest.mark.slow
def test_two_organizations_two_sizes_three_seeds_interrupted_and_resumed(tmp_path):
    out = tmp_path / "ev"
    cmd = [sys.executable, "-m", "camon.tools.cli", "eval", "--organizations", "camon,broadcast", "--agents", "2,3",
           "--seeds", "0-2", "--max-steps", "40", "--out", str(out)]
    eps = out / "episodes"
    p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, start_new_session=True)
    try:
        deadline = time.monotonic() + 240
        while time.monotonic() < deadline and len(list(eps.glob("*.json"))) < 2:
            time.sleep(0.2)
        os.killpg(p.pid, signal.SIGINT)
        first, _ = p.communicate(timeout=120)
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait()
    assert p.returncode == 130, first[-2000:]
    assert "resume" in first
    done_first = {f.name for f in eps.glob("*.json")}
    assert 2 <= len(done_first) < 18
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    assert f"{len(done_first)} of 18 episodes already" in r.stderr
    files = sorted(eps.glob("*.json"))
    assert len(files) == 18  # 2 organizations x 2 sizes x 3 seeds, and the greedy row x 2 sizes x 3 seeds
    table = json.loads((out / "table.json").read_text())
    md = (out / "table.md").read_text()
    assert len(table["rows"]) == 6
    for row in table["rows"]:
        res = [json.loads((eps / f"{episode_name(row['organization'], row['agents'], s)}.json").read_text())
               for s in (0, 1, 2)]
        assert row["episodes"] == 3
        for k in ("success", "progress", "spl", "ppl"):
            assert row[k] == round(statistics.fmean(x["metrics"][k] for x in res), 4), (row, k)
        assert row["messages"] == round(statistics.fmean(x["comm"]["messages"] for x in res), 4)
        if row["organization"] != "greedy":
            assert all(x["config"]["organization"] == row["organization"] and x["config"]["agents"] == row["agents"]
                       for x in res)
            assert row["messages"] > 0
        assert f"| {row['organization']} | {row['agents']} | 3 | " in md
        assert f"{row['progress']:.3f} ± {row['progress_sd']:.3f}" in md
    for name in ("progress.png", "ppl.png", "messages.png"):
        img = cv2.imread(str(Path(out) / name))
        assert img is not None and img.shape[0] > 200 and img.shape[1] > 300, name
