"""`camon.tools.compare`: the same episode despite other timings, and a
different one caught, on hand-made result files."""

import copy
import json
import subprocess
import sys
import tarfile

from camon.tools.compare import compare, episode_of


def _result() -> dict:
    return {"config": {"seed": 1, "log_dir": "/tmp/a", "team": "x"}, "goals": ["bed", "sofa"], "found": ["bed"],
            "metrics": {"success": 0.0, "progress": 0.5, "makespan": 120},
            "comm": {"messages": 8, "consultations": 2, "ask_latency_ms": {"p50": 1.4}, "by_kind": {"ask": 2},
                     "ask_log": [[1700000000.1, 1.42, "leader", 0]]},
            "leaders": [{"epoch": 1, "holder": 0, "round": 12, "t": 1700000000.0, "why": "bootstrap"}],
            "agents": [{"id": 0, "steps": 120, "path_length": 20.5, "collisions": 1, "found": ["bed"]}],
            "invariants": {"double_locks": 0, "split_brain_epochs": 0}, "wall_s": 12.0}


def test_timings_and_new_figures_do_not_make_another_episode():
    a, b = _result(), _result()
    b["wall_s"], b["config"]["log_dir"] = 99.0, "/tmp/b"
    b["comm"]["ask_latency_ms"] = {"p50": 3.0}
    b["comm"]["ask_log"] = [[1700000555.0, 9.0, "leader", 0]]
    b["leaders"][0]["t"] = 1700000555.0
    b["llm"] = {"tokens": 900}
    del b["comm"]["consultations"]  # a count the older file predates
    b["comm"]["by_kind"]["sim_info"] = 3  # how the simulator was reached, not the team's traffic
    assert compare({"e.json": a}, {"e.json": b}) == (["e.json"], {})


def test_what_the_robots_did_differently_is_caught():
    base = _result()
    for change in (lambda r: r["metrics"].update(makespan=121), lambda r: r["agents"][0].update(path_length=20.75),
                   lambda r: r["comm"].update(messages=9), lambda r: r["leaders"][0].update(holder=1),
                   lambda r: r["comm"]["by_kind"].update(ask=3),
                   lambda r: r["found"].append("sofa")):
        other = copy.deepcopy(base)
        change(other)
        common, diff = compare({"e.json": base}, {"e.json": other})
        assert list(diff) == ["e.json"] and len(diff["e.json"]) == 1, diff
    assert episode_of(base)["leaders"] == [(1, 0, 12, "bootstrap")]


def test_the_command_reads_folders_and_archives(tmp_path):
    (tmp_path / "new").mkdir()
    (tmp_path / "old" / "episodes").mkdir(parents=True)
    (tmp_path / "new" / "e.json").write_text(json.dumps(_result()))
    changed = _result()
    changed["metrics"]["progress"] = 1.0
    (tmp_path / "old" / "episodes" / "e.json").write_text(json.dumps(_result()))
    with tarfile.open(tmp_path / "old.tar.xz", "w:xz") as tar:
        tar.add(tmp_path / "old" / "episodes", arcname="episodes")
    run = lambda *a: subprocess.run([sys.executable, "-m", "camon.tools.compare", *map(str, a)],  # noqa: E731
                                    capture_output=True, text=True, timeout=60)
    r = run(tmp_path / "new", tmp_path / "old.tar.xz")
    assert r.returncode == 0 and "1 of 1 episodes the same" in r.stdout, r.stdout + r.stderr
    (tmp_path / "old" / "episodes" / "e.json").write_text(json.dumps(changed))
    r = run(tmp_path / "new", tmp_path / "old" / "episodes")
    assert r.returncode == 1 and "metrics.progress: 0.5 != 1.0" in r.stdout
    assert run(tmp_path / "new", tmp_path / "nowhere").returncode == 2


def test_exact_leaves_out_only_what_the_machine_decides():
    a, b = _result(), _result()
    b["wall_s"], b["config"]["log_dir"], b["config"]["team"] = 99.0, "/tmp/b", "other"
    b["comm"]["ask_latency_ms"] = {"p50": 3.0}
    b["comm"]["ask_log"] = [[1700000555.0, 9.0, "leader", 0]]
    b["leaders"][0]["t"] = 1700000555.0
    b["comm"]["wire"] = {"messages": {"frame": 9}}
    a["comm"]["wire"] = {"messages": {"frame": 7}}
    assert compare({"e.json": a}, {"e.json": b}, exact=True) == (["e.json"], {})
    # What the coarse comparison forgives, the exact one does not: tokens,
    # a sender's count, an ask's outcome or round, a new field.
    for change in (lambda r: r.update(llm={"tokens": 900}), lambda r: r["comm"]["by_kind"].update(sim_info=3),
                   lambda r: r["comm"]["ask_log"][0].__setitem__(2, "fallback"),
                   lambda r: r["comm"]["ask_log"][0].__setitem__(3, 5),
                   lambda r: r["agents"][0].update(found_rounds={"bed": 3})):
        other = copy.deepcopy(a)
        change(other)
        assert list(compare({"e.json": a}, {"e.json": other}, exact=True)[1]) == ["e.json"]
