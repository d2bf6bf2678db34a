"""A steady flow through a router, over the runtime's own ZenohBus, for the
netns suite's check that one peer cut off does not hold up the others.

    --role send: every 20 ms ten lossy 1 KB puts on flow/bulk (as traffic,
                 telemetry or the score are: many small ones are what fills
                 a queue) and a held one on flow/cmd (as a claim or a
                 finding is), numbered
    --role recv: a JSON line {"cmd": n, "t": unix time} per flow/cmd received
                 (and subscribed to flow/bulk, so the router queues that too)
"""

from __future__ import annotations

import argparse
import asyncio
import json
import time

from camon.bus.process import signal_event
from camon.bus.zconf import make_config, open_session
from camon.bus.zenoh import ZenohBus


async def _run(a: argparse.Namespace) -> int:
    stop = signal_event()
    with open_session(make_config("client", connect=[a.connect], lease_ms=1000), wait_s=30) as session:
        bus = ZenohBus(session, "camon/flow")
        try:
            if a.role == "send":
                n, bulk = 0, bytes(a.size)
                while not stop.is_set():
                    for _ in range(a.burst):
                        bus.put("flow/bulk", bulk, "bulk", lossy=True)
                    bus.put("flow/cmd", str(n).encode(), "cmd")
                    n += 1
                    await asyncio.sleep(0.02)
            else:
                bulk = bus.subscribe("flow/bulk", "bulk")
                bulk.handle_with(lambda s: None)
                cmd = bus.subscribe("flow/cmd", "cmd")
                print(json.dumps({"ready": True}), flush=True)
                while not stop.is_set():
                    s = await cmd.get(timeout=0.2)
                    if s is not None:
                        print(json.dumps({"cmd": int(s.payload), "t": time.time()}), flush=True)
        finally:
            bus.close()
    return 0


def main() -> int:
    p = argparse.ArgumentParser()
    p.add_argument("--connect", required=True)
    p.add_argument("--role", choices=("send", "recv"), required=True)
    p.add_argument("--size", type=int, default=1000)
    p.add_argument("--burst", type=int, default=10)
    return asyncio.run(_run(p.parse_args()))


if __name__ == "__main__":
    raise SystemExit(main())
