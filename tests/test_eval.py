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

from camon.tools.evaluate import (
    EvalConfig,
    _batches,
    _run_config,
    _run_one,
    aggregate,
    episode_name,
    markdown,
    run_eval,
)
from camon.tools.paired import Paired, paired, pairs_for_power, sentence


def _episode(progress: float, messages: int, mpc: float | None) -> dict:
    return {"goals": ["bed"], "found": ["bed"] if progress == 1.0 else [],
            "metrics": {"success": float(progress == 1.0), "progress": progress, "spl": progress / 2,
                        "ppl": progress / 4, "steps": 100}, "comm": {"messages": messages,
                                                                     "messages_per_consultation": mpc},
            "wall_s": 1.0}


def test_aggregate_means_and_spread_by_hand(tmp_path):
    cfg = EvalConfig(organizations=["camon"], agents=[2], seeds=[0, 1, 2], out=str(tmp_path), greedy=False)
    eps = tmp_path / "episodes"
    eps.mkdir()
    for seed, (p, m, c) in enumerate([(1.0, 10, 2.0), (0.5, 20, 2.5), (0.0, 30, None)]):
        ep = _episode(p, m, c)
        ep["metrics"]["collisions"] = 4.0 * seed  # 0, 4, 8: mean 4, sd 4
        # 1000, 2000, 3000 tokens: mean 2000, sd 1000; per decision 100, 300 and none (no decision)
        ep["llm"] = {"tokens": 1000 * (seed + 1), "calls": 10, "tokens_per_decision": [100.0, 300.0, None][seed]}
        (eps / f"{episode_name('camon', 2, seed)}.json").write_text(json.dumps(ep))
    (row,) = aggregate(cfg)
    assert row["episodes"] == 3 and row["seeds"] == [0, 1, 2]
    assert row["progress"] == 0.5 and row["progress_sd"] == 0.5
    assert row["success"] == round(1 / 3, 4)
    assert row["messages"] == 20.0 and row["messages_sd"] == 10.0
    assert row["messages_per_consultation"] == 2.25  # the episode without consultations left out
    assert row["collisions"] == 4.0 and row["collisions_sd"] == 4.0
    assert row["tokens"] == 2000.0 and row["tokens_sd"] == 1000.0
    assert row["tokens_per_decision"] == 200.0 and row["tokens_per_decision_sd"] == round(2 ** 0.5 * 100, 4)
    md = markdown([row], cfg)
    assert "| camon | 2 | 3 | 0.333 ± 0.577 | 0.500 ± 0.500 |" in md
    line = next(x for x in md.splitlines() if x.startswith("| camon | 2 | 3 |"))
    # messages per consultation, collisions, tokens, tokens per decision
    assert line.endswith("| 2.25 ± 0.35 | 4.0 ± 4.0 | 2000 ± 1000 | 200 ± 141 |")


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


def test_logs_stay_only_for_failed_episodes(tmp_path):
    from camon.tools.evaluate import log_dir_of

    cfg = EvalConfig(organizations=["camon"], agents=[2], seeds=[0, 1, 2], out=str(tmp_path), greedy=False)
    calls = []

    def runner(cfg, org, n, seed, stop):
        calls.append(seed)
        logs = log_dir_of(cfg, episode_name(org, n, seed))
        logs.mkdir(parents=True, exist_ok=True)
        (logs / "team.log").write_text(f"seed {seed}\n")
        if seed == 1 and calls.count(1) == 1:
            raise RuntimeError("robot 1 exited")
        return {**_episode(1.0, 5, 2.0), "config": {"log_dir": str(logs)}}

    stale = log_dir_of(cfg, "camon-2r-team-seed7")  # a stopped run's kept team, say
    stale.mkdir(parents=True)
    run_eval(cfg, runner=runner, out=open(os.devnull, "w"))
    logs = tmp_path / "logs"
    assert sorted(p.name for p in logs.iterdir()) == ["camon-2r-seed1"]
    assert (logs / "camon-2r-seed1" / "team.log").read_text() == "seed 1\n"
    err = json.loads((tmp_path / "episodes" / "camon-2r-seed1.json").read_text())
    assert err["log_dir"] == str(logs / "camon-2r-seed1")
    ok = json.loads((tmp_path / "episodes" / "camon-2r-seed0.json").read_text())
    assert ok["config"]["log_dir"] is None  # the result says its logs were not kept
    run_eval(cfg, runner=runner, out=open(os.devnull, "w"))  # the retry succeeds: nothing is left
    assert not logs.exists()
    kept = EvalConfig(**{**cfg.__dict__, "out": str(tmp_path / "k"), "keep_logs": True})
    run_eval(kept, runner=runner, out=open(os.devnull, "w"))
    assert sorted(p.name for p in (tmp_path / "k" / "logs").iterdir()) == [f"camon-2r-seed{s}" for s in (0, 1, 2)]
    ok = json.loads((tmp_path / "k" / "episodes" / "camon-2r-seed0.json").read_text())
    assert ok["config"]["log_dir"] == str(tmp_path / "k" / "logs" / "camon-2r-seed0")


def test_recordings_stay_only_for_episodes_that_failed_or_missed_a_goal(tmp_path):
    from camon.tools.evaluate import recording_of

    cfg = EvalConfig(organizations=["camon"], agents=[2], seeds=[0, 1, 2], out=str(tmp_path), greedy=False,
                     record=True)
    assert [len(b) for b in _batches(cfg, cfg.episodes(), _run_one)] == [1, 1, 1]  # a recorder per episode

    def runner(cfg, org, n, seed, stop):
        recording_of(cfg, episode_name(org, n, seed)).write_bytes(b"mcap")
        if seed == 2:
            raise RuntimeError("robot 1 exited")
        return _episode(1.0 if seed == 0 else 0.0, 5, 2.0)

    run_eval(cfg, runner=runner, out=open(os.devnull, "w"))
    assert sorted(p.name for p in (tmp_path / "recordings").iterdir()) == ["camon-2r-seed1.mcap",
                                                                          "camon-2r-seed2.mcap"]
    assert _run_config(cfg, "camon", 2, 1).record == str(recording_of(cfg, "camon-2r-seed1"))


def test_paired_statistics_by_hand():
    # d = (0.1, 0.2, -0.05, 0.3, 0.15): mean 0.14. Ranks of |d|: 0.05 -> 1,
    # 0.1 -> 2, 0.15 -> 3, 0.2 -> 4, 0.3 -> 5, so W- = 1. Of the 2^5 sign
    # patterns, two have W- <= 1 (none negative, or only rank 1): the exact
    # two-sided p is 2 * 2/32 = 0.125.
    c = paired([0.6, 0.7, 0.45, 0.8, 0.65], [0.5] * 5)
    assert c.delta == pytest.approx(0.14) and c.p == pytest.approx(0.125) and c.n == 5
    assert -0.05 <= c.lo < c.delta < c.hi <= 0.3  # a resampled mean lies between the extremes
    # Two pairs, d = (0, 1): resampled means 0, 0.5, 1 with chances 1/4, 1/2,
    # 1/4, so the 2.5th and 97.5th percentiles are 0 and 1.
    c = paired([0.0, 1.0], [0.0, 0.0])
    assert (c.delta, c.lo, c.hi) == (0.5, 0.0, 1.0)
    # Four equal gains: the interval is the gain itself; p = 2 * 1/16.
    c = paired([1.0] * 4, [0.0] * 4)
    assert (c.lo, c.hi) == (1.0, 1.0) and c.p == pytest.approx(0.125)
    assert paired([0.3, 0.4], [0.3, 0.4]).p == 1.0  # no difference at all
    assert paired([0.3], [0.1]).p is None  # one pair: no test
    # Ten seeds all better by 0.05-0.14: p = 2/1024.
    c = paired([0.5 + 0.01 * k for k in range(5, 15)], [0.5] * 10)
    assert c.p == pytest.approx(2 / 1024) and c.significant and c.lo > 0
    with pytest.raises(ValueError):
        paired([], [])


def test_pairs_for_power_by_hand():
    # d = (0.1, -0.2, 0.3, 0.0): mean 0.05, squared deviations sum to 0.13,
    # sd = sqrt(0.13 / 3) = 0.2082. z_0.975 + z_0.8 = 1.95996 + 0.84162 =
    # 2.80158; (2.80158 * 0.2082 / 0.05)^2 = 136.04, so 137 pairs.
    c = paired([0.6, 0.3, 0.8, 0.5], [0.5] * 4)
    assert c.sd == pytest.approx(0.2082, abs=1e-4) and c.pairs_for_power == 137
    assert pairs_for_power(-0.05, c.sd) == 137  # the direction does not matter
    # Twice the difference needs a quarter of the pairs: (11.66 / 2)^2 = 34.01 -> 35.
    assert pairs_for_power(0.1, c.sd) == 35
    assert pairs_for_power(0.0, 0.2) is None and pairs_for_power(0.1, 0.0) is None
    assert paired([0.3], [0.1]).pairs_for_power is None  # one pair: no spread to judge by
    assert pairs_for_power(10.0, 0.1) == 2  # never fewer than two pairs


def test_significance_in_words():
    yes = Paired(0.031, 0.005, 0.06, 0.021, 30)
    assert sentence("camon", "independent", 3, "spl", yes) == (
        "camon against independent, 3 robots, SPL: +0.031 [+0.005, +0.060], p = 0.021: higher (better), "
        "significant at the 5% level.")
    assert sentence("camon", "independent", 6, "makespan", Paired(-12.0, -20.0, -4.0, 0.01, 30)).endswith(
        "p = 0.010: lower (better), significant at the 5% level.")
    assert sentence("broadcast", "independent", 3, "messages", Paired(40.0, 30.0, 50.0, 0.001, 30)).endswith(
        "higher (worse), significant at the 5% level.")
    assert sentence("camon", "independent", 3, "ppl", Paired(0.004, -0.02, 0.03, 0.61, 30)).endswith(
        "p = 0.610: no significant difference.")


def test_the_table_pairs_rows_by_seed_against_the_baseline(tmp_path):
    cfg = EvalConfig(organizations=["camon", "independent"], agents=[2], seeds=[0, 1, 2, 3, 4],
                     out=str(tmp_path), greedy=False)
    eps = tmp_path / "episodes"
    eps.mkdir()
    gains = [0.1, 0.2, -0.05, 0.3, 0.15]
    for seed, g in enumerate(gains):
        base = _episode(0.5, 10, 2.0)
        mine = _episode(0.5, 10 + seed, 2.0)
        mine["metrics"]["spl"] = base["metrics"]["spl"] + g
        base["llm"] = {"tokens": 1000, "calls": 4, "tokens_per_decision": 250.0}
        mine["llm"] = {"tokens": 1000 - 100 * seed, "calls": 4, "tokens_per_decision": 250.0 - 25 * seed}
        (eps / f"{episode_name('independent', 2, seed)}.json").write_text(json.dumps(base))
        if seed != 4:  # a seed camon lacks is left out of the pairs
            (eps / f"{episode_name('camon', 2, seed)}.json").write_text(json.dumps(mine))
    rows = {r["organization"]: r for r in aggregate(cfg)}
    assert "paired" not in rows["independent"]
    spl = rows["camon"]["paired"]["spl"]
    assert spl["n"] == 4 and spl["delta"] == pytest.approx(0.1375)  # (0.1 + 0.2 - 0.05 + 0.3) / 4
    assert spl["p"] == pytest.approx(0.25)  # W- = 1 of 4: 2 * 2/16
    assert rows["camon"]["paired"]["messages"]["delta"] == 1.5  # 0, 1, 2, 3 more messages
    assert rows["camon"]["paired"]["tokens"]["delta"] == -150.0  # 0, 100, 200, 300 fewer tokens
    assert rows["camon"]["paired"]["tokens_per_decision"]["delta"] == -37.5  # 0, 25, 50, 75 fewer
    assert rows["camon"]["paired"]["progress"] == {"delta": 0.0, "ci95": [0.0, 0.0], "p": 1.0, "n": 4,
                                                    "sd": 0.0, "pairs_for_power": None}
    # sd of (0.1, 0.2, -0.05, 0.3): squared deviations from 0.1375 sum to
    # 0.066875, / 3 -> sd 0.1493; (2.8016 * 0.1493 / 0.1375)^2 = 9.25 -> 10 pairs.
    assert spl["sd"] == pytest.approx(0.1493, abs=1e-4) and spl["pairs_for_power"] == 10
    md = markdown(list(rows.values()), cfg)
    assert "## Paired differences against independent" in md
    assert "| camon | 2 | 4 | +0.000 [+0.000, +0.000] p 1.000 | +0.138 [" in md
    assert "| -150 [-250, -50] p 0.250 | -38 [-62, -12] p 0.250 |" in md  # tokens, per decision
    assert "No difference is significant at the 5% level" in md
    assert "- camon against independent, 2 robots, SPL: +0.138 (sd 0.149, 4 pairs): about 10 pairs." in md
    assert "2 robots, Progress:" not in md.split("Not significant, with the pairs")[1]  # no difference to detect
    # With ten seeds the same kind of gain is significant, and the table says so in words.
    cfg10 = EvalConfig(organizations=["camon", "independent"], agents=[2], seeds=list(range(10)),
                       out=str(tmp_path / "ten"), greedy=False)
    (tmp_path / "ten" / "episodes").mkdir(parents=True)
    for seed in range(10):
        base, mine = _episode(0.5, 10, 2.0), _episode(0.5, 10, 2.0)
        mine["metrics"]["spl"] += 0.05 + 0.01 * seed
        for org, r in (("independent", base), ("camon", mine)):
            (tmp_path / "ten" / "episodes" / f"{episode_name(org, 2, seed)}.json").write_text(json.dumps(r))
    md = markdown(aggregate(cfg10), cfg10)
    assert ("- camon against independent, 2 robots, SPL: +0.095 [" in md
            and "p = 0.002: higher (better), significant at the 5% level." in md), md


def test_a_baseline_that_is_not_evaluated_is_refused():
    cfg = EvalConfig(organizations=["camon"], agents=[2], seeds=[0], out="x", greedy=False, baseline="broadcast")
    with pytest.raises(ValueError, match="baseline"):
        cfg.validate()
    EvalConfig(organizations=["camon"], agents=[2], seeds=[0], out="x", baseline="greedy").validate()
    assert EvalConfig(organizations=["camon"], agents=[2], seeds=[0], out="x").baseline_org is None


def test_jobs_run_episodes_at_once_into_the_same_table(tmp_path):
    import threading

    together = threading.Barrier(2, timeout=20)  # passes only if two episodes run at the same time

    def runner(cfg, org, n, seed, stop):
        together.wait()
        return _episode(0.25 * seed, 10 + seed, 2.0)

    seq = EvalConfig(organizations=["camon"], agents=[2], seeds=[0, 1, 2, 3], out=str(tmp_path / "seq"), greedy=False)
    par = EvalConfig(organizations=["camon"], agents=[2], seeds=[0, 1, 2, 3], out=str(tmp_path / "par"), greedy=False,
                     jobs=2)
    t = run_eval(par, runner=runner, out=open(os.devnull, "w"))
    assert t["missing"] == 0
    plain = run_eval(seq, runner=lambda cfg, org, n, seed, stop: _episode(0.25 * seed, 10 + seed, 2.0),
                     out=open(os.devnull, "w"))
    assert (tmp_path / "par" / "table.md").read_text() == (tmp_path / "seq" / "table.md").read_text()
    assert [r["progress"] for r in t["rows"]] == [r["progress"] for r in plain["rows"]] == [0.375]
    with pytest.raises(ValueError, match="jobs"):
        EvalConfig(organizations=["camon"], agents=[2], seeds=[0], out="x", jobs=2, cluster="h:1").validate()


def test_bad_arguments_exit_2(tmp_path):
    for args in (["--organizations", "camon,nope"], ["--agents", "0"], ["--seeds", "5-1"], ["--goals", "0"],
                 ["--organizations", "camon", "--baseline", "broadcast"], ["--jobs", "0"],
                 ["--record", "--in-process"]):
        r = subprocess.run([sys.executable, "-m", "camon.tools.cli", "eval", "--out", str(tmp_path), *args],
                           capture_output=True, text=True, timeout=60)
        assert r.returncode == 2, (args, r.stderr)
        assert "eval" in r.stderr


@pytest.mark.slow
def test_two_organizations_two_sizes_three_seeds_interrupted_and_resumed(tmp_path):
    out = tmp_path / "ev"
    cmd = [sys.executable, "-m", "camon.tools.cli", "eval", "--organizations", "camon,broadcast", "--agents", "2,3",
           "--seeds", "0-2", "--max-steps", "40", "--baseline", "greedy", "--out", str(out)]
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
    assert table["baseline"] == "greedy" and "## Paired differences against greedy" in md
    greedy = {r["agents"]: r for r in table["rows"] if r["organization"] == "greedy"}
    for row in table["rows"]:
        if row["organization"] == "greedy":
            assert "paired" not in row
            continue
        c = row["paired"]["messages"]
        assert c["n"] == 3 and c["delta"] == pytest.approx(row["messages"] - greedy[row["agents"]]["messages"],
                                                             abs=1e-3)
        assert c["ci95"][0] <= c["delta"] <= c["ci95"][1]
    # The episodes' logs were in DIR/logs and went with their success (the
    # interrupted run's too); none were left in the temp folder.
    assert not (out / "logs").exists()
    assert all(x["config"]["log_dir"] is None for x in map(json.loads, map(Path.read_text, files))
               if "config" in x and x["config"].get("organization") != "greedy")
    for name in ("progress.png", "ppl.png", "messages.png", "paired_spl.png", "paired_makespan.png"):
        img = cv2.imread(str(Path(out) / name))
        assert img is not None and img.shape[0] > 200 and img.shape[1] > 300, name


def test_kept_teams_take_up_to_ten_seeds_of_one_organization_and_size():
    from camon.tools.evaluate import GREEDY, KEPT_SEEDS, _batches, _run_one

    cfg = EvalConfig(organizations=["camon", "broadcast"], agents=[3, 6], seeds=list(range(12)), out="x")
    batches = _batches(cfg, cfg.episodes(), _run_one)
    assert sorted(e for b in batches for e in b) == sorted(cfg.episodes())
    for b in batches:
        assert len({e[:2] for e in b}) == 1 and len(b) <= KEPT_SEEDS
        assert b[0][0] != GREEDY or len(b) == 1  # the in-process explorer keeps no processes
    assert [len(b) for b in batches if b[0][:2] == ("camon", 6)] == [10, 2]
    fresh = EvalConfig(**{**cfg.__dict__, "keep_processes": False})
    assert all(len(b) == 1 for b in _batches(fresh, fresh.episodes(), _run_one))
    assert all(len(b) == 1 for b in _batches(cfg, cfg.episodes(), lambda *a: {}))  # a caller's runner: one by one
