"""`camon record`: a process of its own that writes every put on a team's
keys, and every liveliness token coming and going, to an MCAP file.

Zenoh's thread only stamps and queues each sample; this process's main
thread writes them (`camon.tools.recording`). The recorder is a subscriber
like the dashboard, so it costs the team one more copy of each put on the
router's side and nothing else. It stops on SIGINT or SIGTERM, or by itself
once the simulator (or the router it reached it through) has been gone for
`--linger` seconds, and always closes the file, so a team that is killed
leaves a complete recording up to the kill. Queries (asks, observes, resets)
are not seen by a subscriber and so are not in it; each robot's telemetry
carries its asks' outcomes and latencies.
"""

from __future__ import annotations

import argparse
import logging
import os
import queue
import sys
import threading
import time

from camon.protocol import Keys
from camon.tools.recording import RecordingWriter

log = logging.getLogger("camon.record")
READY_KEY = "alive/recorder"  # the token the recorder declares once it hears everything


def record(session, team: str, out: str, stop: threading.Event, linger_s: float = 2.0,
           wait_sim_s: float = 60.0, flush_s: float = 1.0) -> RecordingWriter:
    """Record the team over `session` until `stop` is set or the simulator is
    gone; returns the closed writer (its counts)."""
    import zenoh

    keys = Keys(team)
    q: queue.SimpleQueue = queue.SimpleQueue()
    put = zenoh.SampleKind.PUT

    def on_sample(s) -> None:  # Zenoh's thread: stamp and hand over, nothing else
        q.put((time.time_ns(), str(s.key_expr), s.payload.to_bytes()))

    def on_token(s) -> None:  # Zenoh's thread
        q.put((time.time_ns(), str(s.key_expr), s.kind == put))

    writer = RecordingWriter(out, team, flush_s=flush_s)
    subs = [session.declare_subscriber(f"{keys.root}/**", on_sample),
            session.liveliness().declare_subscriber(f"{keys.root}/alive/**", on_token, history=True)]
    ready = session.liveliness().declare_token(f"{keys.root}/{READY_KEY}")
    sim_key = keys.alive_sim
    sim_seen = False
    gone_since: float | None = None
    started = time.monotonic()
    try:
        while not stop.is_set():
            try:
                t_ns, key, data = q.get(timeout=0.1)
            except queue.Empty:
                pass
            else:
                if isinstance(data, bool):
                    writer.alive(key, data, t_ns)
                    if key == sim_key:
                        sim_seen = sim_seen or data
                        gone_since = None if data else time.monotonic()
                else:
                    writer.sample(key, data, t_ns)
                continue
            now = time.monotonic()
            if not session.info.routers_zid() and gone_since is None and sim_seen:
                gone_since = now  # the router went: no token will say so
            if gone_since is not None and now - gone_since >= linger_s:
                log.warning("the simulator has been gone for %.1f s: the recording ends", now - gone_since)
                break
            if not sim_seen and now - started > wait_sim_s:
                log.warning("no simulator of team %r within %.0f s: the recording ends", team, wait_sim_s)
                break
    finally:
        ready.undeclare()
        for s in subs:
            s.undeclare()
        while True:  # what Zenoh handed over before the undeclare is still written
            try:
                t_ns, key, data = q.get_nowait()
            except queue.Empty:
                break
            if isinstance(data, bool):
                writer.alive(key, data, t_ns)
            else:
                writer.sample(key, data, t_ns)
        writer.close()
    return writer


async def wait_for_recorder(bus, running, deadline: float, stop: threading.Event) -> str | None:
    """Until the recorder's token is up (None), or why not: it exited
    (`running()` is false), or `deadline` (monotonic) or `stop` came first."""
    while not await bus.alive(READY_KEY, timeout=0.5):
        if not running():
            return "the recorder exited at start"
        if time.monotonic() > deadline or stop.is_set():
            return "the recorder did not come up in time"
    return None


def stop_recorder(group, log_dir: str | None, grace_s: float = 30.0) -> str | None:
    """End the recording of a `ProcessGroup`'s "recorder": it writes what it
    has heard and closes the file. What went wrong, if anything."""
    import signal

    see = f": see {log_dir}/recorder.log" if log_dir else ""
    group.signal("recorder", signal.SIGINT)
    if group.wait("recorder", grace_s) is None:
        return f"the recorder did not close its file within {grace_s:.0f} s{see}"
    if group.returncode("recorder") != 0:
        return f"the recorder failed (exit {group.returncode('recorder')}){see}"
    return None


def add_record_args(p: argparse.ArgumentParser) -> None:
    from camon.bus.zconf import add_zenoh_args

    p.add_argument("--team", default="default", help="team name: keys live under camon/<team>/")
    p.add_argument("--out", required=True, metavar="FILE.mcap", help="the recording to write (replaced if there)")
    p.add_argument("--linger", type=float, default=5.0, metavar="S",
                   help="end the recording once the simulator has been gone this long (default 5)")
    p.add_argument("--nice", type=int, default=10, metavar="N",
                   help="scheduling niceness of the recorder, 0..19 (default 10: the team's processes go first)")
    p.add_argument("--wait-sim", type=float, default=60.0, metavar="S",
                   help="give up when no simulator shows up within this long (default 60)")
    add_zenoh_args(p, what="the simulator or a router")


def run_record(args: argparse.Namespace) -> int:
    from camon.bus.process import stop_on_signals
    from camon.bus.zconf import ConfigError, config_from_args, open_session

    if args.linger < 0 or args.wait_sim <= 0 or not 0 <= args.nice <= 19:
        print("camon record: --linger must be >= 0, --wait-sim positive and --nice 0..19", file=sys.stderr)
        return 2
    try:
        Keys(args.team)
        parent = os.path.dirname(os.path.abspath(args.out))
        if not os.path.isdir(parent):
            raise ValueError(f"--out {args.out}: no folder {parent}")
        conf = config_from_args(args, connect_default=["tcp/127.0.0.1:7447"])
    except (ValueError, ConfigError) as e:
        print(f"camon record: {e}", file=sys.stderr)
        return 2
    stop = stop_on_signals()
    # Where the cores are busy, the team comes first: the recorder catches up
    # from its queue in the moments between rounds.
    os.nice(args.nice)
    try:
        session = open_session(conf, wait_s=60.0, stop=stop)
    except ConfigError as e:
        print(f"camon record: {e}", file=sys.stderr)
        return 1
    try:
        print(f"camon record: team {args.team!r} to {args.out}", file=sys.stderr, flush=True)
        w = record(session, args.team, args.out, stop, args.linger, args.wait_sim)
    finally:
        session.close()
    kinds = ", ".join(f"{k} {n}" for k, n in sorted(w.counts.items()))
    size = os.path.getsize(args.out) / 1e6
    print(f"camon record: {sum(w.counts.values())} messages ({kinds or 'none'}) in {args.out} ({size:.1f} MB)",
          file=sys.stderr, flush=True)
    return 0


def main(argv: list[str] | None = None) -> int:
    from camon.bus.process import setup_logging

    p = argparse.ArgumentParser(prog="camon record", description=__doc__.split("\n\n")[0])
    add_record_args(p)
    p.add_argument("--log-level", default="info")
    args = p.parse_args(argv)
    setup_logging(args.log_level, "record")
    return run_record(args)


if __name__ == "__main__":
    sys.exit(main())
