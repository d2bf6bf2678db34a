"""Values no robot may act on, from another Zenoh client during real episodes
(camon run, real processes on 127.0.0.1, plain TCP): NaN and out-of-house
points in interrupts, findings, a claim and an ask on the keys of the robots
they name, then a well-formed ask of 21 MB, and claims just under the epoch
ceiling before the first claim and later; and finds nobody made, `found`
and `sighted` for every goal in every robot's name and in one robot's, with
an ask whose status claims every goal, after a flood of 2,000 asks. Before the bounds, the NaN interrupt
killed its robot within a second and the big ask came back as a 21 MB
claim; before finds needed the simulator's score and sightings their
robot's word, the forged finds took the episode's progress to 0. Now every
robot lives, each message is refused and counted by reason, and the episode
(lockstep) is the one the same seed gives without the attack."""

import json
import os
import subprocess
import sys

import pytest

pytestmark = pytest.mark.slow
CAMON = os.path.join(os.path.dirname(sys.executable), "camon")


def _run(tmp_path, name, *chaos):
    out = tmp_path / f"{name}.json"
    args = [CAMON, "run", "--agents", "4", "--goals", "4", "--house", "small", "--seed", "3", "--max-steps", "150",
            "--team", f"{name}{os.getpid()}", "--quiet", "--out", str(out), "--log-dir", str(tmp_path / name)]
    for c in chaos:
        args += ["--chaos", c]
    r = subprocess.run(args, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-3000:]
    return json.loads(out.read_text())


@pytest.fixture(scope="module")
def plain(tmp_path_factory):
    return _run(tmp_path_factory.mktemp("plain"), "plain")


def test_nan_and_far_points_and_a_21_mb_ask_change_nothing(tmp_path, plain):
    attacked = _run(tmp_path, "attacked", "forge-epoch@5", "forge-points@20", "forge-big@40", "forge-epoch@70")
    assert all(a["alive"] for a in attacked["agents"]), attacked["agents"]
    epoch_early, points, big, epoch_late = attacked["chaos"]
    assert "skipped" not in points and "skipped" not in big, attacked["chaos"]
    assert big["ask_bytes"] > 20_000_000 and big["replies"] == ["error"], big
    assert points["replies"] == ["error"], points
    dropped = attacked["comm"]["dropped_by_robots"]
    n = 4
    assert dropped.get("malformed_interrupt", 0) == n and dropped.get("interrupt_out_of_house", 0) == n, dropped
    assert dropped.get("malformed_finding", 0) >= n * n, dropped  # a sighting of each goal at NaN, to every robot
    assert dropped.get("malformed_claim", 0) == n and dropped.get("oversize_ask", 0) == 1, dropped
    assert dropped.get("malformed_ask", 0) == 1 and dropped.get("handler_error", 0) == 0, dropped
    # A claim in each robot's name just under the epoch ceiling, before the
    # first claim (where a robot used to take any epoch) and later: refused
    # by every robot, twice. Before, the first froze the leadership for the
    # episode (the refutation landed above the ceiling).
    assert [len(e["forged"]) for e in (epoch_early, epoch_late)] == [n, n], attacked["chaos"]
    assert dropped.get("epoch_range", 0) == 2 * n * n, dropped
    assert [(c["epoch"], c["holder"], c["round"]) for c in attacked["leaders"]] == \
        [(c["epoch"], c["holder"], c["round"]) for c in plain["leaders"]]
    assert attacked["invariants"] == {"double_locks": 0, "split_brain_epochs": 0}
    # Nothing the robots did changed: the same finds, paths and steps as without the attack.
    assert attacked["metrics"] == plain["metrics"], (attacked["metrics"], plain["metrics"])
    assert [a["steps"] for a in attacked["agents"]] == [a["steps"] for a in plain["agents"]]
    # The robots sent what they send without the attack, and two short refusals: nothing was amplified.
    sent, alone = dict(attacked["comm"]["by_kind"]), plain["comm"]["by_kind"]
    assert sent.pop("leader_ask_reply") == alone["leader_ask_reply"] + 2
    assert sent == {k: n for k, n in alone.items() if k != "leader_ask_reply"}
    assert 0 < attacked["comm"]["bytes"] - plain["comm"]["bytes"] < 2_000


def test_finds_and_sightings_nobody_made_change_nothing(tmp_path, plain):
    attacked = _run(tmp_path, "finds", "forge-flood@14", "forge-finds@30", "forge-finds:2@60")
    assert all(a["alive"] for a in attacked["agents"]), attacked["agents"]
    flood, every, one = attacked["chaos"]
    n, goals = 4, 4
    # 2,000 asks in the members' names: each robot's asks beyond ask_burst (8)
    # a round are refused, so the grants they won, and with them the epochs,
    # stay within what real asks could reach (without the limit: 667 grants
    # in about 7 rounds, epoch 2013).
    assert flood["asks"] == 2000 and "skipped" not in flood, flood
    assert attacked["comm"]["dropped_by_robots"].get("ask_rate", 0) > 0, attacked["comm"]["dropped_by_robots"]
    assert 0 < flood["replies"].get("grant", 0) <= 8 * (n - 1) * (flood["rounds"] + 1), flood
    assert every["target"] == list(range(n)) and one["target"] == [2], attacked["chaos"]
    assert every["puts"] == n * goals * 2 and one["puts"] == goals * 2
    assert every["replies"] and one["replies"], attacked["chaos"]  # the asks were answered, their finds not taken
    dropped = attacked["comm"]["dropped_by_robots"]
    # Each robot refutes every finding in its name; each doubts each goal once;
    # the leader takes no find from either ask.
    assert dropped.get("finding_forged", 0) == (n + 1) * goals * 2, dropped
    assert 0 < dropped.get("found_unconfirmed", 0) <= n * goals, dropped
    assert dropped.get("ask_found_unconfirmed", 0) == 2 and dropped.get("handler_error", 0) == 0, dropped
    assert attacked["invariants"] == {"double_locks": 0, "split_brain_epochs": 0}
    assert attacked["metrics"]["progress"] >= plain["metrics"]["progress"] > 0, (attacked["metrics"], plain["metrics"])
    print(f"progress {attacked['metrics']['progress']} under attack, {plain['metrics']['progress']} without")
