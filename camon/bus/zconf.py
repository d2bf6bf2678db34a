"""Zenoh session configuration shared by every process.

Endpoints are always explicit and multicast scouting is off, so that processes
never find each other by accident (two test runs on one machine, say).
"""

from __future__ import annotations

import argparse
import json
import os
import re
import socket
import threading
import time
from collections.abc import Sequence

import zenoh

_ENDPOINT = re.compile(r"^(tcp|udp|tls|quic|ws|unixsock-stream)/[^\s]+$")


class ConfigError(ValueError):
    """A bad endpoint, mode or configuration file."""


def check_endpoint(ep: str) -> str:
    if not _ENDPOINT.match(ep):
        raise ConfigError(f"invalid Zenoh endpoint {ep!r}: expected e.g. tcp/127.0.0.1:7447")
    if ep.startswith(("tcp/", "udp/", "tls/", "quic/")) and not re.search(r":\d+(#.*)?$", ep.split("?")[0]):
        raise ConfigError(f"invalid Zenoh endpoint {ep!r}: missing :PORT")
    return ep


def make_config(
    mode: str = "client",
    listen: Sequence[str] = (),
    connect: Sequence[str] = (),
    config_file: str | None = None,
    lease_ms: int | None = None,
) -> zenoh.Config:
    """A Zenoh config: the file (if any) first, then the explicit options."""
    if mode not in ("client", "peer", "router"):
        raise ConfigError(f"invalid Zenoh mode {mode!r}: expected client, peer or router")
    try:
        conf = zenoh.Config.from_file(config_file) if config_file else zenoh.Config()
    except Exception as e:  # zenoh raises its own ZError for unreadable files
        raise ConfigError(f"cannot load Zenoh config {config_file!r}: {e}") from e
    conf.insert_json5("mode", json.dumps(mode))
    if listen:
        conf.insert_json5("listen/endpoints", json.dumps([check_endpoint(e) for e in listen]))
    if connect:
        conf.insert_json5("connect/endpoints", json.dumps([check_endpoint(e) for e in connect]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    if not config_file and mode != "router":
        # After its router restarts, a client is back within a second rather
        # than after Zenoh's default backoff of up to 4 s.
        conf.insert_json5("connect/retry", json.dumps({"period_init_ms": 250, "period_max_ms": 1000,
                                                       "period_increase_factor": 2}))
    if lease_ms is not None:
        conf.insert_json5("transport/link/tx/lease", str(int(lease_ms)))
        conf.insert_json5("transport/link/tx/keep_alive", "4")
    return conf


def open_session(conf: zenoh.Config, wait_s: float = 0.0, stop: threading.Event | None = None) -> zenoh.Session:
    """Open a session; a client whose router is not up yet retries for up to
    wait_s (in short attempts, so that a signal can still stop the process)."""
    if os.environ.get("RUST_LOG"):
        # Zenoh's own log (why a link closed, say) only when asked for: it
        # goes to stderr, into the process's log.
        zenoh.try_init_log_from_env()  # type: ignore[no-untyped-call]
    deadline = time.monotonic() + wait_s
    while True:
        try:
            return zenoh.open(conf)
        except Exception as e:  # zenoh.ZError: no finer types are exposed
            unreachable = "Unable to connect" in str(e)
            if not (unreachable and time.monotonic() < deadline) or (stop is not None and stop.is_set()):
                hint = ""
                if unreachable:
                    hint = (" (is a router listening there? over TLS, is its certificate signed by the given CA "
                            "and named for that address? with user/password, are the credentials right?)")
                raise ConfigError(f"cannot open a Zenoh session: {e}{hint}") from e
            time.sleep(0.2)


def free_port(host: str = "127.0.0.1") -> int:
    """A TCP port that is free now (the usual small race is acceptable here)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((host, 0))
        return int(s.getsockname()[1])


def add_zenoh_args(p: argparse.ArgumentParser, *, modes: Sequence[str] = ("client", "peer"),
                   default_mode: str = "client", what: str = "the simulator or a router") -> None:
    """The Zenoh flags every command shares: --mode, --connect, --listen,
    --config, --lease-ms (checked by `config_from_args`)."""
    p.add_argument("--mode", default=default_mode, choices=tuple(modes), help=f"Zenoh mode (default {default_mode})")
    p.add_argument("--connect", action="append", default=[], metavar="ENDPOINT",
                   help=f"Zenoh endpoint of {what}, e.g. tcp/127.0.0.1:7447 (repeatable)")
    p.add_argument("--listen", action="append", default=[], metavar="ENDPOINT",
                   help="Zenoh endpoint to listen on (repeatable)")
    p.add_argument("--config", metavar="FILE", help="a Zenoh JSON5 configuration file (the flags here override it)")
    p.add_argument("--lease-ms", type=int, metavar="MS",
                   help="Zenoh link lease: how soon a hung or cut-off peer is noticed")


def config_from_args(args: argparse.Namespace, connect_default: Sequence[str] = ()) -> zenoh.Config:
    """The session config of the shared flags; ConfigError says what is wrong."""
    if args.lease_ms is not None and not 200 <= args.lease_ms <= 600_000:
        raise ConfigError(f"--lease-ms must be at least 200 and at most 600000, got {args.lease_ms}")
    return make_config(args.mode, args.listen, args.connect or list(connect_default), args.config,
                       lease_ms=args.lease_ms)


def tcp_endpoints(conf: zenoh.Config) -> list[tuple[str, int]]:
    """(host, port) of the config's connect endpoints that run over TCP
    (tcp, tls, ws): the routers or peers this session depends on."""
    try:
        eps = json.loads(conf.get_json("connect/endpoints"))
    except Exception:  # a config without the field
        return []
    out = []
    for ep in eps if isinstance(eps, list) else []:
        m = re.match(r"^(?:tcp|tls|ws)/(\[[^\]]+\]|[^:/]+):(\d+)", str(ep))
        if m:
            out.append((m.group(1).strip("[]"), int(m.group(2))))
    return out


async def refused(host: str, port: int, timeout: float = 0.5) -> bool:
    """Whether `host:port` refuses a TCP connection: nothing listens there
    (the process is dead), as opposed to no answer (a cut link, which may
    heal) or an answer (a hung process: the kernel still accepts for it)."""
    import asyncio

    try:
        _, writer = await asyncio.wait_for(asyncio.open_connection(host, port), timeout)
    except ConnectionRefusedError:
        return True
    except (OSError, TimeoutError):
        return False
    writer.close()
    return False
