"""`camon-sim`: the simulator server, or `--render-house` to draw a house."""

from __future__ import annotations

import argparse
import asyncio
import logging
import os
import sys

from camon.bus.process import LOG_LEVELS, setup_logging, signal_event, stop_on_signals
from camon.bus.zconf import ConfigError, add_zenoh_args, config_from_args, open_session
from camon.protocol import HOUSE_SIZES, EpisodeRequest, Keys
from sim_server.config import CLOCKS, SimConfig

log = logging.getLogger("camon.sim")


def build_parser() -> argparse.ArgumentParser:
    d = SimConfig()
    p = argparse.ArgumentParser(prog="camon-sim", description="The CAMON MuJoCo simulator server (Zenoh).")
    p.add_argument("--team", default=d.team, help="team name: keys live under camon/<team>/ (default: default)")
    # Default router: robots in client mode can connect straight to the simulator.
    add_zenoh_args(p, modes=("router", "peer", "client"), default_mode="router", what="a router")
    p.add_argument("--clock", default=d.clock, choices=CLOCKS)
    p.add_argument("--width", type=int, default=d.width, help="camera width in pixels (default 320)")
    p.add_argument("--height", type=int, default=d.height, help="camera height in pixels (default 240)")
    p.add_argument("--frame-hz", type=float, default=d.frame_hz, help="rate of the top-down sim/frame stream (0: off)")
    p.add_argument("--join-timeout", type=float, default=d.join_timeout_s,
                   help="seconds after a reset before robots that never joined are retired (default 60)")
    p.add_argument("--rejoin-grace", type=float, default=d.rejoin_grace_s, metavar="S",
                   help="when every robot is gone at once (this server's link, a router restart), wait this long "
                        "for them to come back before the episode ends (default 20)")
    p.add_argument("--seed", type=int, help="start an episode at once with this seed (else wait for a reset query)")
    p.add_argument("--agents", type=int, default=d.agents, help="robots in the episode started by --seed (default 3)")
    p.add_argument("--goals", type=int, default=d.goals, help="goal categories (default 4)")
    p.add_argument("--house", default=d.house, choices=HOUSE_SIZES,
                   help="house size for --seed and --render-house: small, medium (default) or large")
    p.add_argument("--max-steps", type=int, default=d.max_steps, help="step budget of each robot (default 500)")
    p.add_argument("--render-house", metavar="FILE.png", help="draw the house of --seed to a PNG and exit")
    p.add_argument("--log-level", default="info", choices=LOG_LEVELS)
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    setup_logging(args.log_level, "sim")
    if args.render_house:
        from sim_server.houses import generate_house
        from sim_server.plan import render_house_png

        if args.seed is None:
            print("camon-sim: --render-house needs --seed S", file=sys.stderr)
            return 2
        house = generate_house(args.seed, args.house)
        try:
            render_house_png(house, args.render_house)
        except OSError as e:
            print(f"camon-sim: {e}", file=sys.stderr)
            return 1
        print(f"wrote {args.render_house}: seed {args.seed}, {len(house.rooms)} rooms, "
              f"{len(house.doors)} doors, {len(house.objects)} objects")
        return 0

    try:
        cfg = SimConfig.from_args(args)
        cfg.validate()
        keys = Keys(cfg.team)
        conf = config_from_args(args)
    except (ConfigError, ValueError) as e:
        print(f"camon-sim: {e}", file=sys.stderr)
        return 2
    stop = stop_on_signals()
    try:
        session = open_session(conf, wait_s=60.0, stop=stop)
    except ConfigError as e:
        print(f"camon-sim: {e}", file=sys.stderr)
        return 1
    try:
        return asyncio.run(_serve(session, keys, cfg, stop, str(session.info.zid()) if args.mode == "router" else ""))
    finally:
        session.close()
        log.info("simulator stopped")


async def _serve(session, keys: Keys, cfg: SimConfig, thread_stop, router_id: str = "") -> int:
    from camon.bus import ZenohBus
    from sim_server.server import SimServer

    stop = signal_event(thread_stop)
    bus = ZenohBus(session, keys.root)
    server = None
    try:
        server = SimServer.from_config(bus, cfg, operator_token=os.environ.get("CAMON_OPERATOR_TOKEN"))
        server.router_id = router_id
        server.start()
        if cfg.seed is not None:
            server.reset(EpisodeRequest(op="reset", seed=cfg.seed, agents=cfg.agents, goals=cfg.goals,
                                        max_steps=cfg.max_steps, house=cfg.house))  # type: ignore[arg-type]
        await server.run(stop)
    except ValueError as e:
        print(f"camon-sim: {e}", file=sys.stderr)
        return 2
    finally:
        if server is not None:
            server.close()
        bus.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
