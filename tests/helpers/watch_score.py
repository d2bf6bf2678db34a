"""Print the simulator's score as JSON lines until the episode is done (or
--seconds pass): a client of the router, runnable inside a namespace.

    python -m tests.helpers.watch_score --connect tcp/10.0.0.1:7447 --team T
"""

from __future__ import annotations

import argparse
import json
import queue
import sys
import time

import zenoh

from camon.bus.zconf import make_config, open_session
from camon.protocol import Keys, MalformedMessage, Score, decode


def main() -> int:
    p = argparse.ArgumentParser()
    p.add_argument("--connect", required=True)
    p.add_argument("--team", required=True)
    p.add_argument("--seconds", type=float, default=300)
    a = p.parse_args()
    q: queue.SimpleQueue = queue.SimpleQueue()
    with open_session(make_config("client", connect=[a.connect], lease_ms=1000), wait_s=30) as s:
        sub = s.declare_subscriber(Keys(a.team).score, zenoh.handlers.Callback(
            lambda x: q.put(x.payload.to_bytes()), None, indirect=False))
        print(json.dumps({"ready": True}), flush=True)
        end = time.monotonic() + a.seconds
        while time.monotonic() < end:
            try:
                sc = decode(q.get(timeout=0.5), Score)
            except (queue.Empty, MalformedMessage):
                continue
            print(json.dumps({"episode": sc.episode, "round": sc.round, "done": sc.done,
                              "progress": sc.metrics.get("progress", 0.0), "found": sc.found,
                              "alive": [r.alive for r in sc.robots], "steps": [r.steps for r in sc.robots],
                              "dropped": sc.dropped}), flush=True)
            if sc.done:
                break
        sub.undeclare()
    return 0


if __name__ == "__main__":
    sys.exit(main())
