"""A whole `camon run` episode in one process: the simulator server, every
robot's loop and the launcher's driver, each an asyncio task, over the
in-process bus instead of Zenoh.

The parts are the ones `camon run` starts as processes (`SimServer`,
`RobotLoop` with `CamonPolicy`, `launcher.drive`), given the same arguments
their command lines parse to, so in the simulator's turns the episode and
its result JSON are the real run's (tests/test_local_team.py checks one
against `camon run`): only the transport differs. It is a little faster
than real runs (twenty 3-robot episodes, two at once on 2 cores: 205 s
against 248 s), and it needs no ports and no Zenoh. What it cannot do is
what needs processes: chaos (kill -9, SIGSTOP, a cut link), a dashboard,
a realtime clock whose outcome depends on speed.
"""

from __future__ import annotations

import asyncio
import secrets
import tempfile
import threading
import time
from dataclasses import replace

from agent_process import main as agent_main
from agent_process.camon_policy import CamonPolicy
from agent_process.robot import RobotLoop
from camon.bus.local import LocalBus
from camon.protocol import Keys
from camon.tools.launcher import RunConfig, RunError, agent_args, drive, in_process_check, sim_args
from sim_server import cli as sim_cli
from sim_server.server import SimServer


class TaskGroup:
    """The launcher's view of its processes (`alive`, `returncode`), for
    tasks: a task that raised or was cancelled exited 1."""

    def __init__(self):
        self.tasks: dict[str, asyncio.Task] = {}

    def start(self, name: str, coro) -> None:
        self.tasks[name] = asyncio.get_running_loop().create_task(coro, name=name)

    def alive(self, name: str) -> bool:
        t = self.tasks.get(name)
        return t is not None and not t.done()

    def returncode(self, name: str) -> int | None:
        t = self.tasks.get(name)
        if t is None or not t.done():
            return None
        if t.cancelled() or t.exception() is not None:
            return 1
        return t.result() or 0


def run_team(cfg: RunConfig, progress: bool = False, stop: threading.Event | None = None) -> dict:
    """One episode, all in this process; the result JSON of `camon run`."""
    in_process_check(cfg)
    return asyncio.run(_episode(cfg, progress, stop or threading.Event()))


async def _episode(cfg: RunConfig, progress: bool, stop: threading.Event) -> dict:
    log_dir = cfg.log_dir or tempfile.mkdtemp(prefix="camon-local-")
    t0 = time.monotonic()
    root = Keys(cfg.team).root
    net = LocalBus.Net()
    token = secrets.token_hex(16)
    group = TaskGroup()
    done = asyncio.Event()
    sa = sim_cli.build_parser().parse_args(sim_args(cfg))
    server = SimServer(LocalBus(net, root), cfg.team, sim_cli.world_config(sa), clock=sa.clock,
                       frame_hz=sa.frame_hz, join_timeout_s=sa.join_timeout, rejoin_grace_s=sa.rejoin_grace,
                       operator_token=token)
    server.start()
    buses = []
    try:
        group.start("sim", server.run(done))
        for i in range(cfg.agents):
            args = agent_main.build_parser().parse_args(agent_args(cfg, i, log_dir))
            bus = LocalBus(net, root)
            buses.append(bus)
            group.start(f"agent{i}", RobotLoop(bus, i, CamonPolicy(bus, i, args), wait_s=args.wait,
                                               obs_timeout_s=args.obs_timeout).run(done))
        driver = LocalBus(net, root)
        buses.append(driver)
        result = await drive(replace(cfg, log_dir=log_dir), group, driver, log_dir, t0, progress, stop, token)
    finally:
        done.set()  # the simulator's loop ends; robots still in their episode see it too
        tasks = list(group.tasks.values())
        if tasks:
            _, late = await asyncio.wait(tasks, timeout=10.0)
            for t in late:
                t.cancel()
            await asyncio.gather(*late, return_exceptions=True)
        server.close()
        for b in buses:
            b.close()
    for name in group.tasks:
        if group.returncode(name) not in (0, None):
            raise RunError(f"{name} ended with an error in the in-process episode: see the log above")
    result["config"]["in_process"] = True
    return result
