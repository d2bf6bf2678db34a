"""Episodes in one process over the simulator's Python API: robots with no
Zenoh in between (the `independent` organization and the greedy explorer),
for evaluation and the motion benchmark."""

from __future__ import annotations

import time
from dataclasses import dataclass, field

from camon.agent import Agent, AgentObservation, IndependentTeam
from camon.perception.mapping import CameraModel
from camon.planning import Planner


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
        obs = world.reset(seed=seed, num_robots=agents, num_goals=goals, max_steps=max_steps, house=house)
        cam = CameraModel.like(world.config)
        team = IndependentTeam()
        robots = {rid: Agent(rid, world.goals, planner=Planner(robot=rid), team=team if explorer == "camon" else None,
                             camera=cam, explorer=explorer, max_steps=max_steps, seed=seed) for rid in obs}
        while not world.done:
            actions = {rid: robots[rid].act(AgentObservation.from_world(o)) for rid, o in obs.items()
                       if not o.done}
            if not actions:
                break
            obs = {**obs, **world.step(actions).observations}
        score = world.score()
        result = SoloResult(seed, explorer, list(world.goals), list(score.get("found", [])),
                            {k: v for k, v in score.items() if k != "found"},
                            max(r.steps for r in world.robots.values()), time.perf_counter() - t0,
                            {rid: a.trajectory for rid, a in robots.items()},
                            [m for a in robots.values() for m in a.stats.motion_ms],
                            {rid: vars(a.stats) | {"motion_ms": None} for rid, a in robots.items()})
        for a in robots.values():
            a.close()
        return result
    finally:
        if own:
            world.close()
