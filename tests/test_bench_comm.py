"""Messages per leader consultation from the wire: constant in the team size
for camon, growing with N for broadcast (real episodes, real processes)."""

import json
import os
import subprocess
import sys

import pytest

CAMON = os.path.join(os.path.dirname(sys.executable), "camon")


@pytest.mark.slow
def test_messages_per_consultation_by_team_size():
    r = subprocess.run([CAMON, "bench", "comm", "--robots", "2,4,6", "--max-steps", "90", "--asks", "40",
                        "--team-asks", "0", "--json"], capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, r.stderr[-3000:]
    rows = json.loads(r.stdout)
    per = {(x["params"]["organization"], x["params"]["robots"]): x for x in rows
           if x["figure"] == "messages_per_remote_consultation"}
    assert set(per) == {(o, n) for o in ("camon", "broadcast") for n in (2, 4, 6)}
    for x in per.values():
        assert x["params"]["remote_consultations"] > 0, x
    camon = [per[("camon", n)]["value"] for n in (2, 4, 6)]
    bcast = [per[("broadcast", n)]["value"] for n in (2, 4, 6)]
    # camon: an ask, its reply and the handoff's claim whatever the size
    # (retries on a loaded machine add a little); broadcast: 2(N-1), growing.
    assert max(camon) <= 2.0 * min(camon), camon
    assert bcast[0] < bcast[1] < bcast[2] and bcast[2] >= 2.5 * bcast[0], bcast
    assert camon[2] < bcast[2]
    for n, c, b in zip((2, 4, 6), camon, bcast, strict=True):
        assert per[("camon", n)]["ratio"] == pytest.approx(c / b, abs=0.01)
    rtt = {x["params"]["stat"]: x for x in rows if x["figure"] == "ask_rtt_ms"}
    assert set(rtt) == {"p50", "p99"}
    for x in rtt.values():
        # (the ratio is rounded to 3 places, so a small one is off by more than 1%)
        assert x["value"] > 0 and x["limit"] > 0 \
            and x["ratio"] == pytest.approx(x["value"] / x["limit"], rel=0.01, abs=1e-3)


@pytest.mark.slow
def test_a_team_at_size_passes_the_lead_among_all_its_robots():
    """The team at size: N robot processes on one router, each asking its
    migrating leader; every ask is answered by a leader, the lead passes
    through every robot, and a consultation costs about as many messages
    at 6 robots as at 2."""
    r = subprocess.run([CAMON, "bench", "comm", "--robots", "2,6", "--team-only", "--team-asks", "5", "--team-rate",
                        "10", "--json"], capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-3000:]
    rows = json.loads(r.stdout)
    by = {(x["figure"], x["params"]["robots"]): x for x in rows}
    assert set(by) == {(f, n) for n in (2, 6) for f in ("team_ask_p50_ms", "team_ask_p99_ms",
                                                        "team_messages_per_consultation", "team_served_max_share")}
    for n in (2, 6):
        p = by[("team_ask_p99_ms", n)]["params"]
        # Each robot makes its 5 asks, but for the last leader: with every
        # other robot done, nobody is left to ask.
        assert 5 * n - 5 < p["consultations"] == p["answered"] <= 5 * n, p
        assert not p["fallbacks"], p
        assert p["supersessions"] == 0 and p["grants_taken_back"] == 0, p  # no stall of the team
        # Every robot was granted the lead at least once, and each leader
        # but the last served the ask that moved the lead on.
        assert p["robots_that_served"] >= n - 1 and sum(p["served"]) >= p["consultations"], p
        assert by[("team_served_max_share", n)]["limit"] == pytest.approx(1 / n, abs=1e-3)
        m = by[("team_messages_per_consultation", n)]
        # An ask, its reply and the handoff's claim; retries add a little.
        assert 3.0 <= m["value"] <= 6.0, m
    small, big = by[("team_messages_per_consultation", 2)], by[("team_messages_per_consultation", 6)]
    assert big["limit"] == small["value"] and big["ratio"] == pytest.approx(big["value"] / small["value"], abs=1e-2)


@pytest.mark.parametrize("args", [["--team-rate", "nan"], ["--team-rate", "0"], ["--team-asks", "-1"],
                                  ["--team-only", "--team-asks", "0"], ["--robots", "1,4"]])
def test_bench_comm_refuses_bad_arguments(args):
    r = subprocess.run([CAMON, "bench", "comm", *args], capture_output=True, text=True, timeout=60)
    assert r.returncode == 2, (r.stdout, r.stderr)
    assert "camon bench comm" in r.stderr or "error:" in r.stderr, r.stderr
