"""Where an in-process lockstep episode's wall time goes, by team size:
`python docs/bench/parts.py 1,3,8 [STEPS] [SEED]` (from the repository
root, in its virtual environment) prints the table in README.md.

Timers round each part's entry point, plain calls that do not overlap in
the one asyncio loop: the robots' mapping (`SemanticMap.update`), the rest
of a robot's step (`Agent.act` while it runs, not while it awaits its
team), the simulator's rendering (`CameraRenderer.render`), its other work
in a step (`World.step` less rendering), its reset (the house and the
oracle's T*) and the token counter's load. What is left is the loop, the
in-process bus, encoding and decoding, and waits."""

from __future__ import annotations

import functools
import subprocess
import sys
import time

import camon.planning.tokens as tokens
import camon.robot.agent as agent
import sim_server.server as server
import sim_server.world as world
from camon.robot.perception.mapping import SemanticMap
from camon.tools.launcher import RunConfig
from camon.tools.local_team import run_team

T: dict[str, float] = {}


def timed(owner, name: str, key: str) -> None:
    f = getattr(owner, name)

    @functools.wraps(f)
    def g(*a, **k):
        t = time.perf_counter()
        try:
            return f(*a, **k)
        finally:
            T[key] = T.get(key, 0.0) + time.perf_counter() - t

    setattr(owner, name, g)


def timed_act() -> None:
    """Agent.act's own time: the coroutine is driven by hand, the clock
    running only between its resumptions and its suspensions."""
    act = agent.Agent.act

    async def g(self, obs):
        coro = act(self, obs)
        busy, value, error = 0.0, None, None
        while True:
            t = time.perf_counter()
            try:
                fut = coro.throw(error) if error is not None else coro.send(value)
            except StopIteration as e:
                T["act"] = T.get("act", 0.0) + busy + time.perf_counter() - t
                return e.value
            busy += time.perf_counter() - t
            value, error = None, None
            try:
                value = await fut
            except BaseException as e:  # handed back to the coroutine, as await would
                error = e

    agent.Agent.act = g


def timed_observe() -> None:
    """World.step, and the observations it renders (not those of a reset)."""
    step, observe = world.World.step, world.World._observe
    inside = [False]

    def s(self, *a, **k):
        t, inside[0] = time.perf_counter(), True
        try:
            return step(self, *a, **k)
        finally:
            inside[0] = False
            T["step"] = T.get("step", 0.0) + time.perf_counter() - t

    def o(self, *a, **k):
        t = time.perf_counter()
        try:
            return observe(self, *a, **k)
        finally:
            if inside[0]:
                T["observe"] = T.get("observe", 0.0) + time.perf_counter() - t

    world.World.step, world.World._observe = s, o


def _instrument() -> None:
    timed(SemanticMap, "update", "mapping")
    timed_observe()
    timed(server.SimServer, "reset", "reset")
    timed(tokens, "warm", "tokens")
    timed_act()


def one(n: int, steps: int, seed: int) -> str:
    T.clear()
    t0 = time.perf_counter()
    res = run_team(RunConfig(agents=n, seed=seed, goals=4, max_steps=steps, house="medium"))
    wall = time.perf_counter() - t0
    parts = [T.get("mapping", 0.0), T.get("act", 0.0) - T.get("mapping", 0.0), T.get("observe", 0.0),
             T.get("step", 0.0) - T.get("observe", 0.0), T.get("reset", 0.0), T.get("tokens", 0.0)]
    parts.append(wall - sum(parts))
    robot_steps = sum(a["steps"] for a in res["agents"])
    return (f"| {n} | {robot_steps} | {wall:.1f} | {1000 * wall / robot_steps:.1f} | "
            + " | ".join(f"{100 * p / wall:.0f}%" for p in parts) + " |")


def main(argv: list[str]) -> int:
    if argv and argv[0] == "--one":
        _instrument()
        print(one(int(argv[1]), int(argv[2]), int(argv[3])))
        return 0
    sizes = [int(x) for x in (argv[0] if argv else "1,3,8").split(",")]
    steps = int(argv[1]) if len(argv) > 1 else 200
    seed = int(argv[2]) if len(argv) > 2 else 401
    print(f"medium house, seed {seed}, {steps} steps, in process, lockstep")
    print("| robots | robot-steps | wall (s) | ms a robot-step | robots: mapping | robots: the rest of a step | "
          "simulator: observations | simulator: the rest of a step | reset (house, T*) | token counter's load | "
          "loop, bus, waits |")
    print("|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    for n in sizes:  # each in a process of its own, as `camon eval` runs an episode: its start-up counts
        r = subprocess.run([sys.executable, __file__, "--one", str(n), str(steps), str(seed)], capture_output=True,
                           text=True, check=True)
        print(r.stdout.strip().splitlines()[-1], flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
