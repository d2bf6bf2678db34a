"""Planners: the member's proposal and the leader's coordination behind one
interface, with the embedded `commonsense` backend (no network) and an
`openai` backend for any OpenAI-compatible endpoint that falls back to
`commonsense` on any failure. Every call is counted and logged.

    planner = Planner.from_name("commonsense", robot=0)
    decision = await planner.propose(member_context)   # Decision[Proposal]
"""

from __future__ import annotations

import time
from collections import Counter
from dataclasses import dataclass, field
from typing import Generic, TypeVar

from camon.planning.chat import ChatClient, ChatError
from camon.planning.commonsense import CommonsensePlanner
from camon.planning.log import ConversationLog
from camon.planning.openai import OpenAIBackend
from camon.planning.prompts import InvalidAnswer, leader_prompt, member_prompt
from camon.planning.state import (
    Coordination,
    Directive,
    LeaderContext,
    MemberContext,
    Option,
    Progress,
    Proposal,
    Response,
    RobotRecord,
    RoomRecord,
    Turn,
    to_builtins,
)

__all__ = [
    "BACKENDS", "Coordination", "Decision", "Directive", "InvalidAnswer", "LeaderContext", "MemberContext",
    "Option", "Planner", "PlannerStats", "Progress", "Proposal", "Response", "RobotRecord", "RoomRecord", "Turn",
]

BACKENDS = ("commonsense", "openai")
T = TypeVar("T")


@dataclass
class Decision(Generic[T]):
    """A validated answer and how it came about."""

    value: T
    source: str  # the backend that produced it: "openai" or "commonsense"
    fallback: str | None = None  # why the configured backend's answer was not used
    retries: int = 0
    latency_ms: float = 0.0
    prompt_tokens: int = 0
    completion_tokens: int = 0


@dataclass
class PlannerStats:
    calls: Counter = field(default_factory=Counter)  # by kind: proposal, coordination
    fallbacks: Counter = field(default_factory=Counter)  # by reason
    retries: int = 0
    prompt_tokens: int = 0
    completion_tokens: int = 0
    latencies_ms: list[float] = field(default_factory=list)

    def as_dict(self) -> dict:
        return {"calls": dict(self.calls), "fallbacks": dict(self.fallbacks), "retries": self.retries,
                "prompt_tokens": self.prompt_tokens, "completion_tokens": self.completion_tokens}


class Planner:
    """One robot's planner: a backend, the commonsense fallback, counters and the log."""

    def __init__(self, backend: CommonsensePlanner | OpenAIBackend | None = None, *, robot: int = 0,
                 log: ConversationLog | None = None):
        self.backend = backend or CommonsensePlanner()
        self.fallback = CommonsensePlanner()
        self.robot = robot
        self.log = log or ConversationLog()
        self.stats = PlannerStats()

    @classmethod
    def from_name(cls, name: str, *, robot: int = 0, log: ConversationLog | None = None,
                  chat: ChatClient | None = None) -> Planner:
        if name == "commonsense":
            return cls(CommonsensePlanner(), robot=robot, log=log)
        if name == "openai":
            if chat is None:
                raise ValueError("the openai planner needs a ChatClient (base URL and model)")
            return cls(OpenAIBackend(chat), robot=robot, log=log)
        raise ValueError(f"unknown planner {name!r}; expected one of {', '.join(BACKENDS)}")

    @property
    def name(self) -> str:
        return self.backend.name

    async def propose(self, ctx: MemberContext) -> Decision[Proposal]:
        return await self._call("proposal", ctx, member_prompt)

    async def coordinate(self, ctx: LeaderContext) -> Decision[Coordination]:
        return await self._call("coordination", ctx, leader_prompt)

    async def _call(self, kind: str, ctx, prompt) -> Decision:
        self.stats.calls[kind] += 1
        t0 = time.perf_counter()
        raw: str | None = None
        fallback: str | None = None
        error: str | None = None
        retries = pt = ct = 0
        messages = None
        value = None
        if isinstance(self.backend, OpenAIBackend):
            call = self.backend.propose_raw if kind == "proposal" else self.backend.coordinate_raw
            try:
                messages, reply, value = await call(ctx)
                raw, retries, pt, ct = reply.content, reply.retries, reply.prompt_tokens, reply.completion_tokens
            except ChatError as e:
                fallback, error, retries = e.reason, str(e), e.retries
            except InvalidAnswer as e:
                fallback, error = e.reason, str(e)
                raw = getattr(e, "raw", None)
        source = self.backend.name
        if value is None:
            source = self.fallback.name
            value = await (self.fallback.propose(ctx) if kind == "proposal" else self.fallback.coordinate(ctx))
        ms = (time.perf_counter() - t0) * 1000.0
        st = self.stats
        st.retries += retries
        st.prompt_tokens += pt
        st.completion_tokens += ct
        st.latencies_ms.append(ms)
        if fallback:
            st.fallbacks[fallback] += 1
        if not self.log.enabled:  # the record (its prompt text above all) is built only to be written
            return Decision(value, source, fallback, retries, ms, pt, ct)
        if messages is None:
            messages = prompt(ctx)
        self.log.write({
            "robot": self.robot, "kind": kind, "backend": self.backend.name, "source": source,
            "fallback": fallback, "error": error, "retries": retries, "latency_ms": round(ms, 2),
            "prompt_tokens": pt, "completion_tokens": ct, "messages": messages, "raw_answer": raw,
            "decision": to_builtins(value),
        })
        return Decision(value, source, fallback, retries, ms, pt, ct)
