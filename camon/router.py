"""`camon router`: a team's Zenoh router, as a Python session in router mode
(it routes between clients and peers; no separate zenohd binary needed).

It holds no team state: robots, the simulator and dashboards connect to it
as clients, and when it is restarted they reconnect (the client's own
reconnection, see `deploy/agent.json5`).
"""

from __future__ import annotations

import logging
import threading

from camon.zconf import make_config, open_session

log = logging.getLogger("camon.router")


def run_router(listen: list[str], connect: list[str], config_file: str | None, lease_ms: int | None,
               stop: threading.Event) -> int:
    conf = make_config("router", listen=listen, connect=connect, config_file=config_file, lease_ms=lease_ms)
    with open_session(conf) as session:
        where = ", ".join(listen) or "the endpoints of " + (config_file or "the defaults")
        print(f"camon router {session.zid()}: listening on {where}", flush=True)
        stop.wait()
        log.info("router stopping")
    return 0
