"""Print the simulator's score as JSON lines until the episode is done (or
--seconds pass): a client of the router, runnable inside a namespace. With
--telemetry, each robot's telemetry report too (a line with "tel"): who
believes it leads, at which epoch, and how its decisions went.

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
from camon.protocol import Keys, MalformedMessage, Score, TeamKeys, Telemetry, decode


def main() -> int:
    p = argparse.ArgumentParser()
    p.add_argument("--connect", required=True)
    p.add_argument("--team", required=True)
    p.add_argument("--seconds", type=float, default=300)
    p.add_argument("--telemetry", action="store_true")
    a = p.parse_args()
    q: queue.SimpleQueue = queue.SimpleQueue()
    with open_session(make_config("client", connect=[a.connect], lease_ms=1000), wait_s=30) as s:
        sub = s.declare_subscriber(Keys(a.team).score, zenoh.handlers.Callback(
            lambda x: q.put(x.payload.to_bytes()), None, indirect=False))
        tel = s.declare_subscriber(f"{Keys(a.team).root}/{TeamKeys.telemetry('*')}", zenoh.handlers.Callback(
            lambda x: q.put(("tel", x.payload.to_bytes())), None, indirect=False)) if a.telemetry else None
        print(json.dumps({"ready": True}), flush=True)
        end = time.monotonic() + a.seconds
        while time.monotonic() < end:
            try:
                item = q.get(timeout=0.5)
                if isinstance(item, tuple):
                    t = decode(item[1], Telemetry)
                    print(json.dumps({"tel": t.robot, "t": t.t, "step": t.step, "leading": t.leading,
                                      "epoch": t.epoch, "asks": [list(x) for x in t.asks_new]}), flush=True)
                    continue
                sc = decode(item, Score)
            except (queue.Empty, MalformedMessage):
                continue
            print(json.dumps({"episode": sc.episode, "round": sc.round, "done": sc.done,
                              "progress": sc.metrics.get("progress", 0.0), "found": sc.found,
                              "alive": [r.alive for r in sc.robots], "steps": [r.steps for r in sc.robots],
                              "dropped": sc.dropped}), flush=True)
            if sc.done:
                break
        sub.undeclare()
        if tel is not None:
            tel.undeclare()
    return 0


if __name__ == "__main__":
    sys.exit(main())
