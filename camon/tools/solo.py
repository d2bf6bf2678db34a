"""Robots and the world in one process, over the simulator's Python API, no
Zenoh in between: `camon solo` (the `independent` organization and the greedy
explorer) and the greedy row of `camon eval`, as plain function calls."""

from __future__ import annotations

import asyncio
import sys
import time
from dataclasses import dataclass, field

from camon.planning import Planner
from camon.robot.agent import Agent, AgentObservation
from camon.robot.team_link import IndependentTeam
from camon.tools.result import Comm, EpisodeResult
from camon.tools.steps import ordered_causes, team_causes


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
    steps_by_cause: dict[int, dict[str, int]] = field(default_factory=dict)  # robot -> cause -> steps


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
                            {rid: vars(a.stats) | {"motion_ms": None} for rid, a in robots.items()},
                            {rid: ordered_causes(r.by_cause) for rid, r in world.robots.items()})
        return result
    finally:
        if own:
            world.close()


def greedy_row(seed: int, agents: int, goals: int, max_steps: int, house: str) -> dict:
    """The greedy-explorer row of `camon eval`, as a result JSON of its own
    (no team, so no messages)."""
    r = run_solo(seed, agents=agents, goals=goals, max_steps=max_steps, explorer="greedy", house=house)
    return EpisodeResult(config={"organization": "greedy", "agents": agents, "seed": seed, "goals": goals,
                                 "house": house, "max_steps": max_steps, "explorer": "greedy", "in_process": True},
                         goals=r.goals, found=r.found, metrics={**r.metrics, "steps": r.steps}, comm=Comm(),
                         steps_by_cause=team_causes(list(r.steps_by_cause.values())),
                         wall_s=round(r.wall_s, 2)).to_dict()


async def _episode(world, robots: dict, obs: dict) -> None:
    """The robots and the world in lockstep, in this process (one loop)."""
    while not world.done:
        actions = {rid: await robots[rid].act(AgentObservation.from_world(o)) for rid, o in obs.items()
                   if not o.done}
        if not actions:
            break
        causes = {rid: robots[rid].cause() for rid in actions}
        obs = {**obs, **world.step(actions, causes=causes).observations}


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
