"""Talking to the simulator over the bus, for the robots, the launcher and
the benchmarks: a reset on sim/reset (the operator's key), the episode's
info on sim/episode, a robot's current observation on agent/<id>/observe
(its own key, so that access control can keep one robot from another's)."""

from __future__ import annotations

import asyncio
from typing import TypeVar

from camon.bus import Bus, Sample, Subscription
from camon.protocol import (
    EpisodeInfo,
    EpisodeRequest,
    ErrorReply,
    MalformedMessage,
    Message,
    Observation,
    Score,
    TeamKeys,
    decode,
    encode,
)

M = TypeVar("M", bound=Message)


class SimError(RuntimeError):
    """The simulator answered with an error, or did not answer."""


class SimClient:
    def __init__(self, bus: Bus):
        self.bus = bus

    async def _request(self, req: EpisodeRequest, kind: type[M], timeout: float, key: str = TeamKeys.EPISODE) -> M:
        for reply in await self.bus.request(key, encode(req), "sim_" + req.op, timeout=timeout):
            if reply.ok:
                try:
                    return decode(reply.payload, kind)
                except MalformedMessage as e:
                    raise SimError(f"bad reply to {req.op}: {e}") from e
            try:
                err = decode(reply.payload, ErrorReply).error
            except MalformedMessage:
                err = reply.payload.decode(errors="replace")
            raise SimError(f"simulator refused {req.op}: {err}")
        raise SimError(f"no simulator answered {req.op} on {key} within {timeout:g} s")

    async def reset(self, seed: int, agents: int, goals: int = 3, max_steps: int = 500, clock: str | None = None,
                    timeout: float = 120.0, house: str = "small", token: str = "",
                    turns: bool | None = None, rgb: bool = True,
                    starts: list[tuple[float, float, float]] | None = None) -> EpisodeInfo:
        # The simulator checks the clock and the house against their choices; a bad one is its error reply.
        req = EpisodeRequest(op="reset", seed=seed, agents=agents, goals=goals, max_steps=max_steps,
                             clock=clock, house=house, token=token, turns=turns, rgb=rgb,  # type: ignore[arg-type]
                             starts=starts)
        return await self._request(req, EpisodeInfo, timeout, TeamKeys.RESET)

    async def info(self, timeout: float = 5.0) -> EpisodeInfo:
        return await self._request(EpisodeRequest(op="info"), EpisodeInfo, timeout)

    async def observe(self, robot: int, timeout: float = 5.0) -> Observation:
        return await self._request(EpisodeRequest(op="observe", robot=robot), Observation, timeout,
                                   TeamKeys.observe(robot))

    async def sim_alive(self, timeout: float = 1.0) -> bool:
        return bool(await self.bus.alive(TeamKeys.ALIVE_SIM, timeout=timeout))

    async def wait_for_sim(self, timeout: float = 60.0) -> None:
        loop = asyncio.get_running_loop()
        deadline = loop.time() + timeout
        while loop.time() < deadline:
            if await self.sim_alive():
                return
            await asyncio.sleep(0.1)
        raise SimError(f"no simulator alive on {TeamKeys.ALIVE_SIM} after {timeout:g} s")

    async def wait_for_episode(self, timeout: float = 60.0, stop: asyncio.Event | None = None,
                               newer_than: int = 0) -> EpisodeInfo:
        """The simulator's episode, once there is one numbered above `newer_than`
        (the one a robot that stays has just finished)."""
        loop = asyncio.get_running_loop()
        deadline = loop.time() + timeout
        last: Exception | None = None
        while loop.time() < deadline and not (stop is not None and stop.is_set()):
            try:
                info = await self.info(timeout=2.0)
                if info.episode > newer_than:
                    return info
                last = SimError(f"still episode {info.episode}")
            except SimError as e:
                last = e
            await asyncio.sleep(0.2)
        raise SimError(f"no episode within {timeout:g} s: {last}")


async def next_score(scores: Subscription[Sample], episode: int, timeout: float) -> Score | None:
    """The next well-formed score of `episode` on a sim/score subscription, or
    None when none comes within `timeout` seconds."""
    loop = asyncio.get_running_loop()
    deadline = loop.time() + timeout
    while (left := deadline - loop.time()) > 0:
        sample = await scores.get(left)
        if sample is None:
            return None
        try:
            score = decode(sample.payload, Score)
        except MalformedMessage:
            continue
        if score.episode == episode:
            return score
    return None
