"""A whole `camon run` episode in one process: the simulator server, every
robot's loop and the launcher's driver, each an asyncio task, over the
in-process bus instead of Zenoh.

The parts are the ones `camon run` starts as processes (`SimServer`,
`RobotLoop` with `CamonPolicy`, `launcher.drive`), given the same
configurations their command lines parse to (`SimConfig`, `RobotConfig`),
so in the simulator's turns the episode and its result JSON are the real
run's (tests/test_local_team.py checks one against `camon run`): only the
transport differs. It needs no ports and no Zenoh. What it cannot do is
what needs processes: chaos (kill -9, SIGSTOP, a cut link), a dashboard,
a realtime clock whose outcome depends on speed.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import os
import secrets
import tempfile
import threading
import time
from collections.abc import Iterator
from dataclasses import replace

from agent_process.camon_policy import CamonPolicy
from agent_process.robot import RobotLoop
from camon.bus.local import LocalBus
from camon.protocol import Keys
from camon.tools.launcher import RunConfig, RunError, drive, in_process_check
from sim_server.server import SimServer

log = logging.getLogger("camon.local")


class Parts:
    """The episode's parts as tasks of one `asyncio.TaskGroup`, seen the way
    the launcher sees its processes (`alive`, `returncode`): a part that
    raised exited 1, and its error ends only itself, as a process's would."""

    def __init__(self, tg: asyncio.TaskGroup):
        self.tg = tg
        self.tasks: dict[str, asyncio.Task] = {}
        self.codes: dict[str, int] = {}

    def start(self, name: str, coro) -> None:
        async def part() -> None:
            try:
                self.codes[name] = (await coro) or 0
            except asyncio.CancelledError:
                self.codes[name] = 1
                raise
            except Exception:
                log.exception("%s failed", name)
                self.codes[name] = 1

        self.tasks[name] = self.tg.create_task(part(), name=name)

    def alive(self, name: str) -> bool:
        t = self.tasks.get(name)
        return t is not None and not t.done()

    def returncode(self, name: str) -> int | None:
        return self.codes.get(name)


def run_team(cfg: RunConfig, progress: bool = False, stop: threading.Event | None = None) -> dict:
    """One episode, all in this process; the result JSON of `camon run`. The
    parts' logs go to LOG_DIR/team.log, as each process's does under `camon run`."""
    in_process_check(cfg)
    cfg = replace(cfg, log_dir=cfg.log_dir or tempfile.mkdtemp(prefix="camon-local-"))
    os.makedirs(cfg.log_dir, exist_ok=True)
    with _logging_to(os.path.join(cfg.log_dir, "team.log")):
        return asyncio.run(_episode(cfg, progress, stop or threading.Event()))


@contextlib.contextmanager
def _logging_to(path: str) -> Iterator[None]:
    root = logging.getLogger()
    handler = logging.FileHandler(path)
    handler.setFormatter(logging.Formatter("%(asctime)s %(levelname)s [%(name)s] %(message)s"))
    level = root.level
    root.addHandler(handler)
    root.setLevel(min(level, logging.INFO))
    try:
        yield
    finally:
        root.removeHandler(handler)
        root.setLevel(level)
        handler.close()


async def _episode(cfg: RunConfig, progress: bool, stop: threading.Event) -> dict:
    log_dir = cfg.log_dir or tempfile.mkdtemp(prefix="camon-local-")
    t0 = time.monotonic()
    root = Keys(cfg.team).root
    net = LocalBus.Net()
    token = secrets.token_hex(16)
    done = asyncio.Event()
    server = SimServer.from_config(LocalBus(net, root), cfg.sim(), operator_token=token)
    server.start()
    buses = []
    error: Exception | None = None
    try:
        async with asyncio.TaskGroup() as tg:
            group = Parts(tg)
            try:
                group.start("sim", server.run(done))
                for i in range(cfg.agents):
                    robot = cfg.robot(i, log_dir)
                    bus = LocalBus(net, root)
                    buses.append(bus)
                    group.start(f"agent{i}", RobotLoop(bus, i, CamonPolicy(bus, robot), wait_s=robot.wait_s,
                                                       obs_timeout_s=robot.obs_timeout_s).run(done))
                driver = LocalBus(net, root)
                buses.append(driver)
                result = await drive(replace(cfg, log_dir=log_dir), group, driver, log_dir, t0, progress, stop,
                                     token)
            except Exception as e:  # raised as itself once the parts are down, not in a group
                error = e
            finally:
                done.set()  # the simulator's loop ends; robots still in their episode see it too
                _, late = await asyncio.wait(list(group.tasks.values()), timeout=10.0) if group.tasks \
                    else (set(), set())
                for t in late:
                    t.cancel()
    finally:
        server.close()
        for b in buses:
            b.close()
    if error is not None:
        raise error
    for name in group.tasks:
        if group.returncode(name) not in (0, None):
            raise RunError(f"{name} ended with an error in the in-process episode: see the log above")
    result["config"]["in_process"] = True
    return result
