"""Forged team messages during real episodes (camon run, real processes on
127.0.0.1, plain TCP, no access control): claims with an overflowing epoch,
for a ghost and for a live robot that never claimed, an ask in a live
robot's name, a last observation far in the future on a robot's key, and
map patches from the wrong party or walling off a corner of the house (refuted
by the robot whose name it bears).
No robot exits, the episode completes, the drops are counted, the forged
claim for a live robot is refuted, and the invariants hold."""

import json
import os
import subprocess
import sys

import pytest

pytestmark = pytest.mark.slow
CAMON = os.path.join(os.path.dirname(sys.executable), "camon")


def test_forged_claims_and_asks_change_nothing_that_matters(tmp_path):
    out = tmp_path / "r.json"
    r = subprocess.run([CAMON, "run", "--agents", "4", "--goals", "4", "--house", "small", "--seed", "3",
                        "--max-steps", "150", "--team", f"forge{os.getpid()}", "--quiet", "--out", str(out),
                        "--log-dir", str(tmp_path / "logs"), "--chaos", "forge-claim@20", "--chaos", "forge-ask@40",
                        "--chaos", "forge-obs@60", "--chaos", "forge-alive@5", "--chaos", "forge-reset@70",
                        "--chaos", "forge-garbage@80"],
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-3000:]
    res = json.loads(out.read_text())
    assert all(a["alive"] for a in res["agents"]), res["agents"]
    assert res["metrics"]["steps"] == 150 or res["metrics"]["success"] == 1.0
    assert res["invariants"] == {"double_locks": 0, "split_brain_epochs": 0}
    alive, claim, asked, obs, reset, garbage = res["chaos"]
    assert all("skipped" not in c for c in res["chaos"]), res["chaos"]
    assert reset["replies"] == ["error"], reset  # refused: the launcher alone holds the operator's token
    assert garbage["puts"] > 0 and "ok" not in garbage["replies"], garbage
    assert "skipped" not in claim and "skipped" not in asked, res["chaos"]
    assert [f["epoch"] for f in claim["forged"]][0] == 2**64 - 1
    comm = res["comm"]
    dropped = comm["dropped_by_robots"]
    # Every robot dropped the overflow (refused while decoding: no epoch is above 2**53) and the ghost (the
    # claim for a live robot is valid on its face).
    assert dropped.get("malformed_claim", 0) >= 3 and dropped.get("holder_not_live", 0) >= 3, dropped
    assert comm["refutations"] >= 1, comm
    assert "replies" in asked, asked  # a grant nobody takes, a refusal, or silence from a handing-over leader
    assert comm["fallbacks"].get("no_reply", 0) <= 1, comm["fallbacks"]
    # The forged last observation neither ended robot 0's episode nor moved its step.
    assert dropped.get("obs_not_next", 0) >= 1, dropped
    robot0 = next(a for a in res["agents"] if a["id"] == 0)
    assert robot0["steps"] == res["metrics"]["steps"] or res["metrics"]["success"] == 1.0, res["agents"]
    # The team went on leading after both forgeries.
    assert any(ld["t"] > asked["t"] for ld in res["leaders"]), res["leaders"]
    # Tokens for robots no team has did not keep the team from bootstrapping.
    assert dropped.get("alive_foreign", 0) >= 4 and res["leaders"][0]["t"] > alive["t"], dropped
    assert res["dropped"].get("alive_foreign", 0) >= 1, res["dropped"]  # the simulator's own count
    # Garbage on the leader keys is dropped and counted.
    assert sum(n for k, n in dropped.items() if k.startswith("malformed_")) >= 4, dropped
    # So are findings that are garbage, in another robot's name, or from a robot no team has.
    assert dropped.get("malformed_finding", 0) >= 4, dropped
    assert dropped.get("finding_not_from_sender", 0) >= 4 and dropped.get("finding_foreign", 0) >= 4, dropped
    # And map patches that are garbage, in another robot's name, or from a ghost.
    assert dropped.get("malformed_map", 0) >= 4 and dropped.get("map_not_from_sender", 0) >= 3, dropped
    assert dropped.get("map_out_of_house", 0) >= 3, dropped
    # The well-formed patch in robot 1's name (a 10 m square of obstacles) is heard by robot 1 as one it
    # never put, and refuted on the wire with its own cells there, which its teammates take.
    assert dropped.get("map_forged", 0) == 1, dropped
    assert comm["wire"]["messages"].get("unmap", 0) >= 1, comm["wire"]
    assert not any("unmap" in k for k in dropped), dropped
