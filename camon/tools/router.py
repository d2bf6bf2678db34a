"""`camon router`: a team's Zenoh router, as a Python session in router mode
(it routes between clients and peers; no separate zenohd binary needed).

It holds no team state: robots, the simulator and dashboards connect to it
as clients, and when it is restarted they reconnect (the client's own
reconnection, see `deploy/agent.json5`).
"""

from __future__ import annotations

import logging
import threading

from camon.bus.zconf import open_session

log = logging.getLogger("camon.router")


def run_router(conf, stop: threading.Event, where: str) -> int:
    """A Zenoh session in router mode until `stop` is set."""
    with open_session(conf) as session:
        print(f"camon router {session.zid()}: listening on {where}", flush=True)
        stop.wait()
        log.info("router stopping")
    return 0
