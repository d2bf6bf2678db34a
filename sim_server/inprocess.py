"""Robots and the world in one process, over the simulator's Python API, no
Zenoh in between: `camon solo` (the `independent` organization and the greedy
explorer), the greedy row of `camon eval`, and the benchmarks whose limit is
the bare world (`camon bench sim`'s render loop, `bench motion`, `bench
perception`).

The `camon` command runs these as `python -m sim_server.inprocess ...`
processes, so that `camon` never imports the simulator (the simulator builds
on `camon.protocol` and `camon.bus`, and on the robot for these episodes).
"""

from __future__ import annotations

import argparse
import asyncio
import json
import sys
import time
from dataclasses import dataclass, field

from camon.planning import Planner
from camon.protocol import Camera
from camon.robot.agent import Agent, AgentObservation
from camon.robot.team_link import IndependentTeam
from camon.tools.bench import row


@dataclass
class SoloResult:
    seed: int
    explorer: str
    goals: list[str]
    found: list[str]
    metrics: dict
    steps: int
    wall_s: float
    trajectories: dict[int, list] = field(default_factory=dict)
    motion_ms: list[float] = field(default_factory=list)
    stats: dict = field(default_factory=dict)


def run_solo(seed: int, *, agents: int = 1, goals: int = 3, max_steps: int = 1000, explorer: str = "camon",
             world=None, house: str | None = None) -> SoloResult:
    from sim_server.world import World, WorldConfig

    own = world is None
    world = world or World(WorldConfig(num_robots=agents, num_goals=goals, max_steps=max_steps))
    try:
        t0 = time.perf_counter()
        # The embedded describer works from labels: no colour, half the rendering.
        obs = world.reset(seed=seed, num_robots=agents, num_goals=goals, max_steps=max_steps, house=house, rgb=False)
        cam = world.config.camera
        team = IndependentTeam()
        robots = {rid: Agent(rid, world.goals, planner=Planner(robot=rid), team=team if explorer == "camon" else None,
                             camera=cam, explorer=explorer, max_steps=max_steps, seed=seed) for rid in obs}
        asyncio.run(_episode(world, robots, obs))
        score = world.score()
        result = SoloResult(seed, explorer, list(world.goals), list(score.get("found", [])),
                            {k: v for k, v in score.items() if k != "found"},
                            max(r.steps for r in world.robots.values()), time.perf_counter() - t0,
                            {rid: a.trajectory for rid, a in robots.items()},
                            [m for a in robots.values() for m in a.stats.motion_ms],
                            {rid: vars(a.stats) | {"motion_ms": None} for rid, a in robots.items()})
        return result
    finally:
        if own:
            world.close()


async def _episode(world, robots: dict, obs: dict) -> None:
    """The robots and the world in lockstep, in this process (one loop)."""
    while not world.done:
        actions = {rid: await robots[rid].act(AgentObservation.from_world(o)) for rid, o in obs.items()
                   if not o.done}
        if not actions:
            break
        obs = {**obs, **world.step(actions).observations}


SOLO_COLUMNS = ("success", "progress", "spl", "ppl", "ppl_multion", "time_spl", "makespan")


def solo_command(args) -> int:
    import json

    import numpy as np

    from sim_server.world import World, WorldConfig

    explorers = [e.strip() for e in args.explorers.split(",") if e.strip()]
    bad = [e for e in explorers if e not in ("camon", "greedy")]
    if bad or not explorers:
        print(f"camon solo: unknown explorer(s) {bad or explorers}; use camon, greedy", file=sys.stderr)
        return 2
    if not 1 <= args.agents <= 16 or not 1 <= args.goals <= 8 or args.max_steps < 1:
        print("camon solo: --agents 1..16, --goals 1..8 and a positive --max-steps, please", file=sys.stderr)
        return 2
    rows, results = [], []
    total = len(explorers) * len(args.seeds)
    done = 0
    with World(WorldConfig(num_robots=args.agents, num_goals=args.goals, max_steps=args.max_steps,
                           house=args.house)) as world:
        for ex in explorers:
            per = []
            for seed in args.seeds:
                r = run_solo(seed, agents=args.agents, goals=args.goals, max_steps=args.max_steps, explorer=ex,
                             world=world, house=args.house)
                done += 1
                print(f"[{done}/{total}] {ex} seed {seed}: progress {r.metrics['progress']:.2f}, "
                      f"{r.steps} steps, {r.wall_s:.1f} s", file=sys.stderr, flush=True)
                per.append(r)
                results.append({"explorer": ex, "seed": seed, "goals": r.goals, "found": r.found,
                                "metrics": r.metrics, "steps": r.steps})
            m = {k: float(np.mean([r.metrics[k] for r in per])) for k in SOLO_COLUMNS}
            rows.append((ex, m, float(np.mean([r.steps for r in per]))))
    print(f"\n{len(args.seeds)} seeds, {args.house} house, {args.agents} robot(s), {args.goals} goals, "
          f"{args.max_steps} steps")
    print(f"{'explorer':<10}" + "".join(f"{k:>13}" for k in SOLO_COLUMNS) + f"{'steps':>8}")
    for ex, m, steps in rows:
        print(f"{ex:<10}" + "".join(f"{m[k]:>13.3f}" if k != "makespan" else f"{m[k]:>13.1f}"
                                    for k in SOLO_COLUMNS) + f"{steps:>8.0f}")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(results, f, indent=1)
    return 0


def raw_render_rate(robots: int, seed: int, rounds: int, width: int, height: int) -> float:
    """Robot-steps per second of the bare in-process render loop of the same
    scene: each round renders every robot's camera, nothing else."""
    from sim_server.world import World, WorldConfig

    with World(WorldConfig(num_robots=robots, camera=Camera(width=width, height=height))) as world:
        world.reset(seed)
        for _ in range(3):
            for rid in range(robots):
                world.render(rid)
        t0 = time.perf_counter()
        for _ in range(rounds):
            for rid in range(robots):
                world.render(rid)
        return robots * rounds / (time.perf_counter() - t0)


def bench_perception(seeds: list[int], out=sys.stderr) -> list[dict]:
    """Map update, topology update and room segmentation times at the default
    resolution, on frames recorded from the simulator's scripted tours. The
    limit of each is the time the simulator takes to render one robot's
    observation of the same scenes, measured in the same run: perception
    that keeps under it keeps up with the world."""
    import numpy as np

    from camon.robot.perception.mapping import SemanticMap
    from camon.robot.perception.rooms import RoomSegmenter
    from camon.robot.perception.topology import Topology
    from camon.robot.perception.tour import record_tour
    from sim_server.world import World, WorldConfig

    map_ms: list[float] = []
    topo_ms: list[float] = []
    rooms_ms: list[float] = []
    render_ms: list[float] = []
    with World(WorldConfig(num_robots=1)) as world:
        for seed in seeds:
            print(f"bench perception: recording the tour of seed {seed} ...", file=out, flush=True)
            t0 = time.perf_counter()
            tour = record_tour(world, seed, keep_frames=False)
            render_ms.append((time.perf_counter() - t0) * 1000 / max(1, len(tour.frames)))
            smap, topo, seg = SemanticMap(), Topology(), RoomSegmenter()
            for i, f in enumerate(tour.frames):
                t = time.perf_counter()
                smap.update(f.depth, *f.pose, f.semantic, f.instance)
                map_ms.append((time.perf_counter() - t) * 1000)
                if i % 12 == 11:  # after each panorama, as a robot does
                    t = time.perf_counter()
                    topo.update(smap, force=True)
                    topo_ms.append((time.perf_counter() - t) * 1000)
                    t = time.perf_counter()
                    seg.update(smap)
                    rooms_ms.append((time.perf_counter() - t) * 1000)
    limit = float(np.median(render_ms))
    params = {"seeds": seeds, "width": 320, "height": 240, "resolution_m": 0.05,
              "limit_is": "simulator render time of one observation, measured in the same run"}
    rows = []
    for name, values in (("map_update_ms", map_ms), ("topology_update_ms", topo_ms),
                         ("room_segmentation_ms", rooms_ms)):
        for stat, q in (("p50", 50), ("p95", 95)):
            rows.append(row(name, float(np.percentile(values, q)), "ms", limit,
                            {**params, "stat": stat, "samples": len(values)}))
    return rows


def bench_motion(seeds: list[int], max_steps: int = 400, out=sys.stderr) -> list[dict]:
    """Milliseconds per planning step of the robot (goal, room and frontier
    planning with FMM, not perception) on real in-process episodes. The limit
    is the simulator's time to serve one robot step (render and physics) in
    the same episodes: planning under it keeps up with the world."""
    import numpy as np

    from sim_server.world import World, WorldConfig

    motion: list[float] = []
    step_ms: list[float] = []
    with World(WorldConfig(num_robots=1, max_steps=max_steps)) as world:
        for seed in seeds:
            print(f"bench motion: episode of seed {seed} ...", file=out, flush=True)
            r = run_solo(seed, max_steps=max_steps, world=world)
            motion += r.motion_ms
            world.reset(seed=seed, max_steps=max_steps)
            t0 = time.perf_counter()
            for _ in range(20):
                world.step({0: "left"})
            step_ms.append((time.perf_counter() - t0) * 1000 / 20)
    limit = float(np.median(step_ms))
    params = {"seeds": seeds, "max_steps": max_steps, "samples": len(motion),
              "limit_is": "simulator time for one robot step, measured in the same run"}
    return [row("motion_step_ms", float(np.percentile(motion, q)), "ms", limit, {**params, "stat": stat})
            for stat, q in (("p50", 50), ("p95", 95))]


HOUSE_LIMIT_MS = 1000.0  # the houses issue's bound: one house in under a second


def bench_houses(seeds: list[int], out=sys.stderr) -> list[dict]:
    """Milliseconds to generate one house (layout, doors, furniture), per
    size, over the given seeds. The limit is a fixed bound, not a same-run
    reference: a test would break on a loaded machine, a benchmark reports."""
    import numpy as np

    from sim_server.houses import HOUSE_SIZES, generate_house

    rows = []
    for size in HOUSE_SIZES:
        print(f"bench houses: {len(seeds)} {size} houses ...", file=out, flush=True)
        ms = []
        for seed in seeds:
            t0 = time.perf_counter()
            generate_house(seed, size)
            ms.append((time.perf_counter() - t0) * 1000)
        params = {"size": size, "seeds": seeds, "samples": len(ms), "limit_is": "a fixed 1 s per house"}
        rows += [row("house_generation_ms", float(v), "ms", HOUSE_LIMIT_MS, {**params, "stat": stat})
                 for stat, v in (("p50", np.percentile(ms, 50)), ("max", max(ms)))]
    return rows


def _greedy(args) -> int:
    r = run_solo(args.seed, agents=args.agents, goals=args.goals, max_steps=args.max_steps, explorer="greedy",
                 house=args.house)
    print(json.dumps({"goals": r.goals, "found": r.found, "metrics": r.metrics, "steps": r.steps, "wall_s": r.wall_s}))
    return 0


def _team(args) -> int:
    import logging
    import os
    import tempfile

    from camon.tools.launcher import RunConfig, RunError
    from camon.tools.proc import stop_on_signals
    from sim_server.local_team import run_team

    try:
        cfg = RunConfig(**json.loads(args.config))
    except (TypeError, ValueError) as e:
        print(f"sim_server.inprocess team: a bad --config: {e}", file=sys.stderr)
        return 2
    # The parts' logs go to a file, as each process's does under `camon run`.
    cfg.log_dir = cfg.log_dir or tempfile.mkdtemp(prefix="camon-local-")
    os.makedirs(cfg.log_dir, exist_ok=True)
    logging.basicConfig(level=logging.INFO, filename=os.path.join(cfg.log_dir, "team.log"),
                        format="%(asctime)s %(levelname)s [%(name)s] %(message)s")
    stop = stop_on_signals()
    try:
        result = run_team(cfg, progress=args.progress, stop=stop)
    except ValueError as e:
        print(f"camon run: {e}", file=sys.stderr)
        return 2
    except RunError as e:
        print(f"camon run: {e} (log: {cfg.log_dir}/team.log)", file=sys.stderr)
        return 130 if stop.is_set() else 1
    print(json.dumps(result))
    return 0


def build_parser() -> argparse.ArgumentParser:
    from camon.protocol import HOUSE_SIZES
    from camon.tools.cli import _seed_range

    p = argparse.ArgumentParser(prog="python -m sim_server.inprocess", description=__doc__.split("\n\n")[0])
    sub = p.add_subparsers(dest="cmd", required=True)
    solo = sub.add_parser("solo", help="in-process episodes of robots without communication (camon solo)")
    solo.add_argument("--seeds", type=_seed_range, default=list(range(20)))
    solo.add_argument("--agents", type=int, default=1)
    solo.add_argument("--goals", type=int, default=4)
    solo.add_argument("--house", default="medium", choices=HOUSE_SIZES)
    solo.add_argument("--max-steps", type=int, default=1000)
    solo.add_argument("--explorers", default="camon,greedy")
    solo.add_argument("--json", metavar="FILE")
    g = sub.add_parser("greedy", help="one greedy-explorer episode; its result as JSON")
    g.add_argument("--seed", type=int, required=True)
    g.add_argument("--agents", type=int, default=1)
    g.add_argument("--goals", type=int, default=4)
    g.add_argument("--house", default="medium", choices=HOUSE_SIZES)
    g.add_argument("--max-steps", type=int, default=500)
    r = sub.add_parser("raw-render", help="robot-steps/s of the bare render loop (a number)")
    for name, default in (("--robots", 1), ("--seed", 0), ("--rounds", 100), ("--width", 320), ("--height", 240)):
        r.add_argument(name, type=int, default=default)
    m = sub.add_parser("bench-motion", help="camon bench motion's rows as JSON")
    m.add_argument("--seeds", type=_seed_range, default=[0, 1, 2])
    m.add_argument("--max-steps", type=int, default=400)
    pe = sub.add_parser("bench-perception", help="camon bench perception's rows as JSON")
    pe.add_argument("--seeds", type=_seed_range, default=[0, 1, 2])
    te = sub.add_parser("team", help="one `camon run` episode with every part a task of this process "
                                     "(sim_server.local_team); its result JSON on the last line")
    te.add_argument("--config", required=True, help="the RunConfig as a JSON object")
    te.add_argument("--progress", action="store_true", help="the progress line on stderr")
    ho = sub.add_parser("bench-houses", help="camon bench houses' rows as JSON")
    ho.add_argument("--seeds", type=_seed_range, default=list(range(20)))
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if args.cmd == "solo":
        return solo_command(args)
    if args.cmd == "greedy":
        return _greedy(args)
    if args.cmd == "team":
        return _team(args)
    if args.cmd == "raw-render":
        print(raw_render_rate(args.robots, args.seed, args.rounds, args.width, args.height))
        return 0
    benches = {"bench-motion": lambda: bench_motion(args.seeds, args.max_steps),
               "bench-perception": lambda: bench_perception(args.seeds),
               "bench-houses": lambda: bench_houses(args.seeds)}
    rows = benches[args.cmd]()
    print(json.dumps(rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
