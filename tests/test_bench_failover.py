"""camon bench failover: 20 leaders SIGKILLed at random moments in a team of
real processes over Zenoh on 127.0.0.1; every kill is followed by a served
decision, and the figure comes with the liveliness delete time of the same run."""

import json
import os
import subprocess
import sys

import pytest

CAMON = os.path.join(os.path.dirname(sys.executable), "camon")


@pytest.mark.slow
def test_twenty_kills_each_followed_by_a_served_decision():
    r = subprocess.run([CAMON, "bench", "failover", "--kills", "20", "--json"], capture_output=True, text=True,
                       timeout=600)
    assert r.returncode == 0, r.stderr[-3000:]
    rows = json.loads(r.stdout)
    assert [(x["figure"], x["params"]["stat"]) for x in rows] == [("failover_ms", "p50"), ("failover_ms", "p99")]
    for x in rows:
        # No kill left the team without a served decision (or without a delete) for 10 s.
        assert x["params"]["skipped"] == [] and x["params"]["kills"] == 20, x["params"]
        # (the ratio is rounded to 3 places, so a small one is off by more than 1%)
        assert x["limit"] > 0 and x["value"] > 0 \
            and x["ratio"] == pytest.approx(x["value"] / x["limit"], rel=1e-2, abs=1e-3)
    assert r.stderr.count("next decision served after") == 20


def test_bad_arguments_are_refused():
    r = subprocess.run([CAMON, "bench", "failover", "--kills", "0"], capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "--kills" in r.stderr
