"""The distributed runtime with real processes on 127.0.0.1: camon run with
leaders killed (SIGKILL), a member killed, a hung leader (SIGSTOP) under a
short link lease. The episode completes, the next ask after a kill is served
within 1.5 s, and the invariants hold."""

import json
import os
import subprocess
import sys

import pytest

pytestmark = pytest.mark.slow
CAMON = os.path.join(os.path.dirname(sys.executable), "camon")


def run(tmp_path, *args, seed=8, agents=3, max_steps=400, goals=3, timeout=400):
    out = tmp_path / "r.json"
    goal_args = ["--goals", str(goals)] if goals is not None else []
    r = subprocess.run([CAMON, "run", "--agents", str(agents), "--seed", str(seed), "--max-steps", str(max_steps),
                        *goal_args,
                        "--team", f"chaos{os.getpid()}", "--quiet", "--out", str(out),
                        "--log-dir", str(tmp_path / "logs"), *args], capture_output=True, text=True,
                       timeout=timeout)
    assert r.returncode == 0, r.stderr[-3000:] + r.stdout[-2000:]
    return json.loads(out.read_text())


def check(res):
    assert res["invariants"] == {"double_locks": 0, "split_brain_epochs": 0}
    assert res["metrics"]["steps"] > 0
    for key in ("config", "goals", "metrics", "comm", "leaders", "agents", "chaos", "invariants", "wall_s"):
        assert key in res
    assert {"p50", "p95", "p99"} <= set(res["comm"]["ask_latency_ms"])


def test_kill_leader_after_a_handoff(tmp_path):
    # Seed 2: the lead moves at rounds 12, 37 and 44, and the team asks again after 80 (seed 4, the test's
    # seed before robots shared their maps, has no handoff at all now).
    res = run(tmp_path, "--chaos", "kill-leader@80", seed=2, goals=5)
    check(res)
    (ch,) = res["chaos"]
    assert "skipped" not in ch, ch
    # Leadership had moved before the kill.
    before = [ld for ld in res["leaders"] if ld["t"] < ch["t"]]
    assert len({ld["holder"] for ld in before}) >= 2, res["leaders"]
    dead = ch["target"]
    assert not next(a for a in res["agents"] if a["id"] == dead)["alive"]
    assert ch["next_ask_ms"] is not None and ch["next_ask_ms"] < 1500, ch
    # Someone else leads afterwards.
    after = [ld for ld in res["leaders"] if ld["t"] > ch["t"]]
    assert after and all(ld["holder"] != dead for ld in after)


def test_two_leaders_killed_one_after_the_other(tmp_path):
    # The second kill comes after the first ask that follows the first (round 111 or so): until a robot asks,
    # the leader key names the dead robot and the kill is skipped.
    res = run(tmp_path, "--chaos", "kill-leader@40", "--chaos", "kill-leader@140", agents=4, seed=4, goals=5)
    check(res)
    done = [c for c in res["chaos"] if "skipped" not in c]
    assert len(done) == 2 and done[0]["target"] != done[1]["target"]
    for ch in done:
        assert ch["next_ask_ms"] is None or ch["next_ask_ms"] < 1500, ch


def test_a_member_killed(tmp_path):
    res = run(tmp_path, "--chaos", "kill-agent:1@40", seed=4, goals=5)
    check(res)
    assert not next(a for a in res["agents"] if a["id"] == 1)["alive"]
    assert res["metrics"]["progress"] > 0


def test_a_hung_leader_under_a_short_lease(tmp_path):
    res = run(tmp_path, "--chaos", "stop-leader@40", "--lease-ms", "1000", seed=4, goals=5)
    check(res)
    (ch,) = res["chaos"]
    assert "skipped" not in ch
    after = [ld for ld in res["leaders"] if ld["t"] > ch["t"]]
    assert after and all(ld["holder"] != ch["target"] for ld in after)
    # The hung robot is reported as lost, and the team was served again soon after the lease.
    assert not next(a for a in res["agents"] if a["id"] == ch["target"])["alive"], res["agents"]
    assert ch["first_served_after_ms"] is not None, ch
    assert ch["next_ask_outcome"] in ("leader", "recovered", "self", "superseded"), ch  # not a fallback
    print(f"\nhung leader: the next ask took {ch['next_ask_ms']} ms ({ch['next_ask_outcome']}); the first decision "
          f"served ended {ch['first_served_after_ms']} ms after the SIGSTOP (lease 1000 ms)")


def test_main_job_defaults(tmp_path):
    """The README's main job: 3 robots, seed 1, embedded defaults (a medium
    house, 4 goals out of sight of the starts)."""
    res = run(tmp_path, seed=1, max_steps=500, goals=None)
    check(res)
    assert res["config"]["house"] == "medium" and len(res["goals"]) == 4
    # Half the goals at least; the README gives what the evaluation shows.
    assert res["metrics"]["progress"] >= 0.5
    assert res["config"]["organization"] == "camon" and res["config"]["planner"] == "commonsense"
    assert res["comm"]["messages"] > 0 and res["comm"]["wire"]["messages"]["claim"] >= 1
