"""Stress: 4 real 4-robot episodes on different seeds, no chaos (camon run,
real processes on 127.0.0.1, the default medium houses, short budgets). A
team never stalls: no decision falls back for want of a reply, every robot
runs to the end of its budget (or the goals are all found), and the
invariants hold. Four, not the twelve of before: lockstep episodes are now a
function of their seed, so a seed is run the same way every time, and the
timing that used to vary between runs is what tests/test_determinism.py
varies on purpose (the suite has to stay under 30 minutes on 2 cores)."""

import json
import os
import subprocess
import sys

import pytest

pytestmark = pytest.mark.slow
CAMON = os.path.join(os.path.dirname(sys.executable), "camon")
SEEDS = range(100, 104)
STEPS = 120


@pytest.mark.parametrize("seed", SEEDS)
def test_four_robots_never_stall(tmp_path, seed):
    out = tmp_path / "r.json"
    r = subprocess.run([CAMON, "run", "--agents", "4", "--seed", str(seed), "--max-steps", str(STEPS),
                        "--team", f"stress{os.getpid()}s{seed}", "--quiet", "--out", str(out),
                        "--log-dir", str(tmp_path / "logs"), "--timeout", "240"],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-3000:]
    res = json.loads(out.read_text())
    comm = res["comm"]
    assert comm["fallbacks"].get("no_reply", 0) == 0, comm["fallbacks"]
    assert comm["fallbacks"].get("timeout", 0) == 0, comm["fallbacks"]
    assert res["invariants"] == {"double_locks": 0, "split_brain_epochs": 0}
    assert all(a["alive"] for a in res["agents"]), res["agents"]
    assert res["metrics"]["teammate_collisions"] == 0, res["steps_by_cause"]  # teammates are moving obstacles
    if res["metrics"]["success"] < 1.0:
        assert all(a["steps"] == STEPS for a in res["agents"]), res["agents"]
    assert comm["consultations"] > 0
