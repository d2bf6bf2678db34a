"""Process plumbing shared by every process of the runtime (the simulator,
each robot, the tools): logging, and SIGINT/SIGTERM turned into a stop event
so that each process closes its Zenoh session."""

from __future__ import annotations

import asyncio
import logging
import signal
import sys
import threading

LOG_LEVELS = ("debug", "info", "warning", "error")


def setup_logging(level: str = "info", name: str = "camon") -> None:
    if level not in LOG_LEVELS:
        raise SystemExit(f"invalid --log-level {level!r}: expected one of {', '.join(LOG_LEVELS)}")
    logging.basicConfig(
        level=getattr(logging, level.upper()),
        format=f"%(asctime)s %(levelname)s [{name}] %(message)s",
        stream=sys.stderr,
    )


def stop_on_signals() -> threading.Event:
    """An event set by SIGINT or SIGTERM (the main loop then exits cleanly)."""
    stop = threading.Event()

    def handler(signum: int, frame: object) -> None:  # noqa: ARG001 - signal API
        stop.set()

    signal.signal(signal.SIGINT, handler)
    signal.signal(signal.SIGTERM, handler)
    return stop


def signal_event(also: threading.Event | None = None) -> asyncio.Event:
    """Inside the running loop: an event set by SIGINT or SIGTERM (and `also`
    set with it, for code that waits on a threading.Event)."""
    loop = asyncio.get_running_loop()
    event = asyncio.Event()

    def on_signal() -> None:
        event.set()
        if also is not None:
            also.set()

    for sig in (signal.SIGINT, signal.SIGTERM):
        loop.add_signal_handler(sig, on_signal)
    if also is not None and also.is_set():
        event.set()
    return event
