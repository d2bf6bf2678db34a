"""Process plumbing shared by every command: logging, and SIGINT/SIGTERM
turned into a stop event so that each process closes its Zenoh session."""

from __future__ import annotations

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

    def handler(signum, frame):  # noqa: ARG001 - signal API
        stop.set()

    signal.signal(signal.SIGINT, handler)
    signal.signal(signal.SIGTERM, handler)
    return stop
