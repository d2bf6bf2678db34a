"""The benchmarks whose limit is the bare world, in this process: `camon
bench sim`'s render loop, `bench motion`, `bench perception` and `bench
houses`. Each returns `bench.row`s."""

from __future__ import annotations

import sys
import time

from camon.protocol import Camera
from camon.tools.bench import row
from camon.tools.solo import run_solo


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
                    topo.build()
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
