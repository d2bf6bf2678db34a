"""`camon-agent --id N`: one robot as one OS process.

It declares its liveliness token, receives its observations on
agent/<id>/obs, and answers each with an action on agent/<id>/act; the
episode's goals, budget, seed and team size come from the simulator. With
`--policy camon` (the default) it is the full robot: map, rooms, planner,
and its team through the leadership runtime; `random-walk` and `scripted`
are map-less policies for smoke tests and benchmarks.
"""

from __future__ import annotations

import argparse
import asyncio
import logging
import sys

from agent_process.config import RobotConfig, add_team_args, point
from agent_process.faults import FaultAt, fault_step
from camon.bus.process import LOG_LEVELS, setup_logging, signal_event, stop_on_signals
from camon.bus.zconf import ConfigError, add_zenoh_args, config_from_args, open_session, refused, tcp_endpoints
from camon.protocol import EpisodeInfo, Keys
from camon.robot.policies import RandomWalk, Scripted

log = logging.getLogger("camon.agent")
MAPLESS = {"random-walk": RandomWalk, "scripted": Scripted}


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="camon-agent", description="One CAMON robot as one process.")
    p.add_argument("--id", type=int, required=True, help="robot id, 0..N-1")
    p.add_argument("--team", default="default", help="team name (default: default)")
    add_zenoh_args(p)
    p.add_argument("--policy", default="camon", choices=["camon", *sorted(MAPLESS)],
                   help="camon: the full robot (default); random-walk, scripted: map-less test policies")
    add_team_args(p)
    p.add_argument("--conversation", metavar="FILE", help="append this robot's prompts and answers (JSON lines)")
    p.add_argument("--seed", type=int, help="seed of the robot's own random choices (default: the episode's)")
    p.add_argument("--wait", type=float, default=120.0, help="seconds to wait for the simulator's episode")
    p.add_argument("--obs-timeout", type=float, default=120.0, metavar="S",
                   help="mid-episode, give up (exit 1) after this many seconds without an observation: the "
                        "simulator or the router is gone for good (default 120)")
    p.add_argument("--stay", action="store_true", help="keep serving episode after episode (default: exit)")
    p.add_argument("--goto", type=point, metavar="X,Y",
                   help="a scenario: walk to this point (metres) and hold there, in place of the search")
    p.add_argument("--log-level", default="info", choices=LOG_LEVELS)
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    setup_logging(args.log_level, f"agent {args.id}")
    try:
        cfg = RobotConfig.from_args(args)
        cfg.validate()
        keys = Keys(cfg.team)
        conf = config_from_args(args)
    except (ConfigError, ValueError) as e:
        print(f"camon-agent: {e}", file=sys.stderr)
        return 2
    stop = stop_on_signals()
    try:
        session = open_session(conf, wait_s=cfg.wait_s, stop=stop)
    except ConfigError as e:
        print(f"camon-agent: {e}", file=sys.stderr)
        return 1
    try:
        return asyncio.run(_run(session, keys, cfg, stop, conf))
    finally:
        session.close()
        log.info("stopped")


def _router_dead(session, endpoints: list[tuple[str, int]]):
    """The check RobotLoop runs every second: the router this robot lost was
    the simulator itself (EpisodeInfo.router) and its endpoint refuses
    connections, so the process is dead. A separate router that goes may be
    started again (the team waits for it), a cut link gives no answer and a
    hung simulator still accepts: those are waited out (--obs-timeout)."""
    # Seeded now: the simulator may go before the first check, a second in.
    seen: set[str] = {str(z) for z in session.info.routers_zid()}

    async def dead(info: EpisodeInfo) -> str | None:
        routers = {str(z) for z in session.info.routers_zid()}
        if routers:
            seen.clear()
            seen.update(routers)
            return None
        if not info.router or info.router not in seen or not endpoints:
            return None
        for host, port in endpoints:
            if not await refused(host, port):
                return None
        return ("the simulator was this robot's router and " + ", ".join(f"{h}:{p}" for h, p in endpoints)
                + " refuses connections")

    return dead


async def _run(session, keys: Keys, cfg: RobotConfig, thread_stop, conf) -> int:
    from agent_process.robot import MaplessPolicy, RobotLoop
    from camon.bus import ZenohBus

    stop = signal_event(thread_stop)
    bus = ZenohBus(session, keys.root)
    try:
        loop = RobotLoop(bus, cfg.id, None, wait_s=cfg.wait_s, obs_timeout_s=cfg.obs_timeout_s, stay=cfg.stay,
                         router_dead=_router_dead(session, tcp_endpoints(conf)))
        if cfg.policy == "camon":
            from agent_process.camon_policy import CamonPolicy

            loop.policy = CamonPolicy(bus, cfg)
        else:
            loop.policy = MaplessPolicy(MAPLESS[cfg.policy], cfg.id, cfg.seed)
        if (at := fault_step(cfg.id)) is not None:
            loop.policy = FaultAt(loop.policy, loop.supervise, at)
        rc = await loop.run(stop)
        await asyncio.sleep(0.2)  # let the last report leave before the session closes
        return rc
    finally:
        bus.close()


if __name__ == "__main__":
    sys.exit(main())
