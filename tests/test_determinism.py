"""Lockstep episodes are a function of their configuration: the same
`camon run --clock lockstep` twice, the second time beside a CPU hog, gives the
same result JSON apart from timestamps and latencies, for the organizations
that talk (real simulator and robot processes over Zenoh)."""

import json
import os
import subprocess
import sys

import pytest

BIN = os.path.dirname(sys.executable)
CAMON = os.path.join(BIN, "camon")
HOG = "import time\nwhile True: sum(range(10000))"
STEPS = 100  # rounds of every episode here
SEED = 2  # a small house where 100 rounds hold 5 consultations and 4 handoffs (camon)


def comparable(result: dict) -> dict:
    """The result without what measures time: timestamps, latencies, the
    wall time, where the logs went, the top-down frames (a stream at
    --frame-hz of the wall clock, counted on the wire), the robots' asks
    whether the episode has begun (one every 0.2 s until the simulator is
    up: as many as its start-up takes), and the telemetry's size (it
    carries timestamps and latencies; its count stays)."""
    r = json.loads(json.dumps(result))
    r.pop("wall_s")
    r["config"].pop("log_dir")
    for leader in r["leaders"]:
        leader.pop("t")
    comm = r["comm"]
    comm.pop("ask_latency_ms")
    comm["ask_log"] = [[outcome, robot] for _t, _ms, outcome, robot in comm["ask_log"]]
    comm["by_kind"].pop("sim_info", None)
    for part in ("messages", "bytes"):
        comm["wire"][part].pop("frame", None)
    comm["wire"]["bytes"].pop("telemetry", None)
    return r


def differences(a, b, path: str = "") -> list[str]:
    if isinstance(a, dict) and isinstance(b, dict):
        return [d for k in sorted(set(a) | set(b)) for d in differences(a.get(k), b.get(k), f"{path}.{k}")]
    if isinstance(a, list) and isinstance(b, list) and len(a) == len(b):
        return [d for i, (x, y) in enumerate(zip(a, b, strict=True)) for d in differences(x, y, f"{path}[{i}]")]
    return [] if a == b else [f"{path}: {a!r} != {b!r}"]


def run_episode(tmp_path, organization: str, i: int, seed: int = SEED) -> dict:
    team = f"det{os.getpid()}{organization.replace('-', '')}"  # the same in every run: it is in the result
    out = tmp_path / f"{organization}{i}.json"
    r = subprocess.run([CAMON, "run", "--clock", "lockstep", "--agents", "4", "--seed", str(seed), "--house", "small",
                        "--max-steps", str(STEPS), "--organization", organization, "--team", team, "--quiet",
                        "--out", str(out), "--log-dir", str(tmp_path / f"logs-{organization}{i}")],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-3000:]
    return json.loads(out.read_text())


def test_comparable_drops_only_what_measures_time():
    result = {"wall_s": 1.0, "config": {"log_dir": "/x", "seed": 3}, "leaders": [{"epoch": 1, "t": 5.0}],
              "comm": {"ask_latency_ms": {}, "ask_log": [[1.0, 2.0, "leader", 1]],
                       "by_kind": {"sim_info": 4, "ask": 7},
                       "wire": {"messages": {"frame": 3, "claim": 2, "telemetry": 8},
                                "bytes": {"frame": 9, "telemetry": 800}}},
              "metrics": {"spl": 0.5}}
    other = json.loads(json.dumps(result))
    other["wall_s"], other["leaders"][0]["t"], other["comm"]["ask_log"][0][:2] = 9.0, 7.0, [3.0, 4.0]
    other["comm"]["wire"]["messages"]["frame"] = 30
    other["comm"]["by_kind"]["sim_info"], other["comm"]["wire"]["bytes"]["telemetry"] = 7, 803
    assert differences(comparable(result), comparable(other)) == []
    for change in (lambda r: r["metrics"].update(spl=0.6), lambda r: r["leaders"][0].update(epoch=2),
                   lambda r: r["comm"]["ask_log"][0].__setitem__(2, "self"),
                   lambda r: r["comm"]["by_kind"].update(ask=8),
                   lambda r: r["comm"]["wire"]["messages"].update(telemetry=9),
                   lambda r: r["comm"]["wire"]["messages"].update(claim=3)):
        changed = json.loads(json.dumps(result))
        change(changed)
        assert differences(comparable(result), comparable(changed)) != []


@pytest.mark.slow
@pytest.mark.parametrize("organization", ["camon", "broadcast", "fixed-leader"])
def test_lockstep_episode_is_the_same_again_under_load(tmp_path, organization):
    results = [run_episode(tmp_path, organization, 0)]
    # Again beside a hog on every core: the robots' timing changes, the episode must not.
    hogs = [subprocess.Popen([sys.executable, "-c", HOG]) for _ in range(os.cpu_count() or 2)]
    try:
        results.append(run_episode(tmp_path, organization, 1))
    finally:
        for h in hogs:
            h.kill()
            h.wait()
    base = comparable(results[0])
    # The episode has something to agree on: decisions went through the team.
    assert base["comm"]["consultations"] >= 4 and base["comm"]["messages"] > 0
    if organization == "camon":
        assert base["comm"]["handoffs"] >= 2
        assert all(leader["round"] >= 0 for leader in base["leaders"])
    for i, other in enumerate(results[1:], start=1):
        assert differences(base, comparable(other)) == [], f"run {i} differs from run 0"


@pytest.mark.slow
def test_a_kept_team_gives_the_episodes_of_fresh_processes(tmp_path):
    """`camon eval` keeps a team's processes from seed to seed (launcher.Team):
    its second episode must be the one `camon run` gives with new processes.
    Beyond comparable(): the simulator's episode number, and its scores on
    robots leaving (fresh robots exit after their episode, kept ones do not)."""
    from camon.tools.launcher import RunConfig, Team

    team = f"det{os.getpid()}camon"
    cfg = RunConfig(agents=4, seed=1, house="small", max_steps=STEPS, team=team, log_dir=str(tmp_path / "kept"))
    with Team(cfg) as kept:
        first = kept.run(1)
        second = kept.run(3)
    fresh = run_episode(tmp_path, "camon", 0, seed=3)

    def episode(r: dict) -> dict:
        c = comparable(r)
        c.pop("episode")
        for part in ("messages", "bytes"):
            c["comm"]["wire"][part].pop("score")
        return c

    assert first["config"]["seed"] == 1 and first["goals"] != fresh["goals"]
    # This episode's own traffic, not the team's: an act for each step its robots took (it may end before
    # STEPS), and at most one more for each robot after the one whose `found` ended it in its last round.
    steps = sum(a["steps"] for a in second["agents"])
    assert 0 < steps <= episode(second)["comm"]["by_kind"]["act"] <= steps + cfg.agents - 1
    assert differences(episode(fresh), episode(second)) == []
