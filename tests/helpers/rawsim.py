"""The simulator's queries from a plain Zenoh session, no bus and no loop:
what an independent client (a test, another tool) sends."""

from __future__ import annotations

import time

from camon.protocol import EpisodeInfo, EpisodeRequest, ErrorReply, Keys, MalformedMessage, Observation, decode, encode


class RawSim:
    def __init__(self, session, keys: Keys):
        self.session = session
        self.keys = keys

    def _get(self, key: str, req: EpisodeRequest, kind: type, timeout: float):
        for r in self.session.get(key, payload=encode(req), timeout=timeout):
            if r.ok is not None:
                return decode(r.ok.payload.to_bytes(), kind)
            try:
                raise RuntimeError(decode(r.err.payload.to_bytes(), ErrorReply).error)
            except MalformedMessage:
                raise RuntimeError(r.err.payload.to_string()) from None
        raise RuntimeError(f"no reply on {key}")

    def wait_for_sim(self, timeout: float = 60.0) -> None:
        deadline = time.monotonic() + timeout
        while not [r for r in self.session.liveliness().get(self.keys.alive_sim, timeout=1.0) if r.ok]:
            if time.monotonic() > deadline:
                raise RuntimeError("no simulator")
            time.sleep(0.1)

    def reset(self, seed: int, agents: int, goals: int = 3, max_steps: int = 500, clock: str | None = None,
              house: str = "small", turns: bool | None = None) -> EpisodeInfo:
        req = EpisodeRequest(op="reset", seed=seed, agents=agents, goals=goals, max_steps=max_steps, clock=clock,
                             house=house, turns=turns)
        return self._get(self.keys.reset, req, EpisodeInfo, 30.0)

    def info(self) -> EpisodeInfo:
        return self._get(self.keys.episode, EpisodeRequest(op="info"), EpisodeInfo, 5.0)

    def observe(self, robot: int) -> Observation:
        return self._get(self.keys.observe(robot), EpisodeRequest(op="observe", robot=robot), Observation, 5.0)
