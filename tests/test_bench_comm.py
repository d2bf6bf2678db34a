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
    r = subprocess.run([CAMON, "bench", "comm", "--robots", "2,4,6", "--max-steps", "90", "--asks", "40", "--json"],
                       capture_output=True, text=True, timeout=900)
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
