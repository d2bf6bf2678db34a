"""Talking to the simulator over Zenoh, for the robots, the launcher and the
benchmarks: a reset on sim/reset (the operator's key), the episode's info on
sim/episode, a robot's current observation on agent/<id>/observe (its own
key, so that access control can keep one robot from another's)."""

from __future__ import annotations

import time

import zenoh

from camon.protocol import (
    EpisodeInfo,
    EpisodeRequest,
    ErrorReply,
    Keys,
    MalformedMessage,
    Observation,
    decode,
    encode,
)


class SimError(RuntimeError):
    """The simulator answered with an error, or did not answer."""


class SimClient:
    def __init__(self, session: zenoh.Session, keys: Keys):
        self.session = session
        self.keys = keys

    def _request(self, req: EpisodeRequest, kind: type, timeout: float, key: str | None = None) -> object:
        key = key or self.keys.episode
        replies = self.session.get(key, payload=encode(req), timeout=timeout)
        for reply in replies:
            if reply.ok is not None:
                try:
                    return decode(reply.ok.payload.to_bytes(), kind)
                except MalformedMessage as e:
                    raise SimError(f"bad reply to {req.op}: {e}") from e
            try:
                err = decode(reply.err.payload.to_bytes(), ErrorReply).error
            except MalformedMessage:
                err = reply.err.payload.to_string()
            raise SimError(f"simulator refused {req.op}: {err}")
        raise SimError(f"no simulator answered {req.op} on {key} within {timeout:g} s")

    def reset(self, seed: int, agents: int, goals: int = 3, max_steps: int = 500, clock: str | None = None,
              timeout: float = 30.0, house: str = "small", token: str = "") -> EpisodeInfo:
        req = EpisodeRequest(op="reset", seed=seed, agents=agents, goals=goals, max_steps=max_steps, clock=clock,
                             house=house, token=token)
        return self._request(req, EpisodeInfo, timeout, self.keys.reset)

    def info(self, timeout: float = 5.0) -> EpisodeInfo:
        return self._request(EpisodeRequest(op="info"), EpisodeInfo, timeout)

    def observe(self, robot: int, timeout: float = 5.0) -> Observation:
        return self._request(EpisodeRequest(op="observe", robot=robot), Observation, timeout,
                             self.keys.observe(robot))

    def sim_alive(self, timeout: float = 1.0) -> bool:
        return any(r.ok is not None for r in self.session.liveliness().get(self.keys.alive_sim, timeout=timeout))

    def wait_for_sim(self, timeout: float = 60.0) -> None:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if self.sim_alive():
                return
            time.sleep(0.1)
        raise SimError(f"no simulator alive on {self.keys.alive_sim} after {timeout:g} s")

    def wait_for_episode(self, timeout: float = 60.0, stop=None) -> EpisodeInfo:
        deadline = time.monotonic() + timeout
        last: Exception | None = None
        while time.monotonic() < deadline and not (stop is not None and stop.is_set()):
            try:
                return self.info(timeout=2.0)
            except SimError as e:
                last = e
                time.sleep(0.2)
        raise SimError(f"no episode within {timeout:g} s: {last}")
