"""A test hook, kept out of the robot's loop: `CAMON_FAULT=task[:ROBOT]@STEP`
makes an internal task of the robot die at that step, so a test can see the
robot say so and exit non-zero rather than go on half alive. `camon-agent`
wraps its policy in `FaultAt` only when the variable names this robot."""

from __future__ import annotations

import asyncio
import os
from typing import Any

from camon.protocol import Observation

FAULT_ENV = "CAMON_FAULT"  # test hook: "task[:ROBOT]@STEP" makes an internal task of a robot die at that step


class InjectedFault(RuntimeError):
    """Raised on purpose by CAMON_FAULT."""


def fault_step(robot: int) -> int | None:
    """The step of a CAMON_FAULT=task[:ROBOT]@STEP meant for this robot."""
    what, _, at = os.environ.get(FAULT_ENV, "").partition("@")
    name, _, rid = what.partition(":")
    if name != "task" or not at.isdigit() or (rid and rid != str(robot)):
        return None
    return int(at)


class FaultAt:
    """The robot's policy, with a task of the robot's that dies at `step`."""

    def __init__(self, inner: Any, supervise: Any, step: int):
        self._inner = inner
        self._supervise = supervise
        self.step = step

    async def act(self, obs: Observation) -> str:
        if obs.step == self.step:
            self._supervise(asyncio.get_running_loop().create_task(_die(), name="injected-fault"))
        return await self._inner.act(obs)

    def __getattr__(self, name: str) -> Any:
        return getattr(self._inner, name)


async def _die() -> None:
    raise InjectedFault(f"{FAULT_ENV} asked for it")
