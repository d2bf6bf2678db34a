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

from camon.planning.budget import ContextBudget
from camon.planning.chat import ChatClient, ChatError
from camon.planning.commonsense import CommonsensePlanner
from camon.planning.log import ConversationLog
from camon.planning.openai import OpenAIBackend
from camon.planning.prompts import InvalidAnswer, answer_json, leader_prompt, member_prompt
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
from camon.planning.tokens import TokenLedger, count_messages, count_text
from camon.protocol import PlannerName

__all__ = [
    "ContextBudget", "Coordination", "Decision", "Directive", "InvalidAnswer", "LeaderContext",
    "MemberContext", "Option", "Planner", "PlannerStats", "Progress", "Proposal", "Response", "RobotRecord",
    "RoomRecord", "TokenLedger", "Turn",
]

T = TypeVar("T")


@dataclass
class Decision(Generic[T]):
    """A validated answer and how it came about."""

    value: T
    source: str  # the backend that produced it: "openai" or "commonsense"
    fallback: str | None = None  # why the configured backend's answer was not used
    retries: int = 0
    latency_ms: float = 0.0
    prompt_tokens: int = 0  # counted with camon.planning.tokens
    completion_tokens: int = 0
    usage: tuple[int, int] | None = None  # (prompt, completion) tokens as the server reported them


@dataclass
class PlannerStats:
    calls: Counter = field(default_factory=Counter)  # by kind: proposal, coordination, broadcast
    fallbacks: Counter = field(default_factory=Counter)  # by reason
    retries: int = 0
    latencies_ms: list[float] = field(default_factory=list)

    def as_dict(self) -> dict:
        return {"calls": dict(self.calls), "fallbacks": dict(self.fallbacks), "retries": self.retries}


class Planner:
    """One robot's planner: a backend, the commonsense fallback, counters and the log."""

    def __init__(self, backend: CommonsensePlanner | OpenAIBackend | None = None, *, robot: int = 0,
                 log: ConversationLog | None = None, budget: ContextBudget | None = None,
                 tokens: TokenLedger | None = None):
        self.backend = backend or CommonsensePlanner()
        self.fallback = CommonsensePlanner()
        self.robot = robot
        self.log = log or ConversationLog()
        self.stats = PlannerStats()
        self.budget = budget
        # Every call's tokens, by kind; the room describer writes here too.
        self.tokens = tokens or TokenLedger()

    @classmethod
    def from_name(cls, name: str, *, robot: int = 0, log: ConversationLog | None = None,
                  chat: ChatClient | None = None, budget: ContextBudget | None = None) -> Planner:
        choice = PlannerName.parse(name)  # a ValueError that names the choices
        if choice == PlannerName.COMMONSENSE:
            return cls(CommonsensePlanner(), robot=robot, log=log, budget=budget)
        if choice == PlannerName.OPENAI:
            if chat is None:
                raise ValueError("the openai planner needs a ChatClient (base URL and model)")
            return cls(OpenAIBackend(chat), robot=robot, log=log, budget=budget)
        raise AssertionError(f"no backend for planner {choice}")

    @property
    def name(self) -> str:
        return self.backend.name

    async def propose(self, ctx: MemberContext) -> Decision[Proposal]:
        return await self._call("proposal", ctx, member_prompt)

    async def coordinate(self, ctx: LeaderContext, kind: str = "coordination") -> Decision[Coordination]:
        """The leader's answer; `kind` names the call in the token counts
        ("broadcast" for the broadcast asker deciding over what it heard)."""
        return await self._call(kind, ctx, leader_prompt)

    async def _call(self, kind: str, ctx, prompt) -> Decision:
        self.stats.calls[kind] += 1
        t0 = time.perf_counter()
        raw: str | None = None
        fallback: str | None = None
        error: str | None = None
        retries = 0
        usage: tuple[int, int] | None = None
        value = None
        # The prompt every backend is asked, shortened to the budget if there is one.
        if self.budget is not None:
            _, messages, fit = self.budget.fit(ctx, prompt)
            pt = fit.tokens
        else:
            messages, fit = prompt(ctx), None
            pt = count_messages(messages)
        if isinstance(self.backend, OpenAIBackend):
            call = self.backend.propose_raw if kind == "proposal" else self.backend.coordinate_raw
            try:
                _, reply, value = await call(ctx, messages)
                raw, retries = reply.content, reply.retries
                usage = reply.usage
            except ChatError as e:
                fallback, error, retries = e.reason, str(e), e.retries
            except InvalidAnswer as e:
                fallback, error = e.reason, str(e)
                raw = getattr(e, "raw", None)
                usage = getattr(e, "usage", None)
        source = self.backend.name
        if value is None:
            source = self.fallback.name
            value = await (self.fallback.propose(ctx) if kind == "proposal" else self.fallback.coordinate(ctx))
        # What a model wrote: its own text; for the embedded backend, the
        # answer as a model would write it; nothing when a request failed.
        if raw is not None:
            ct = count_text(raw)
        elif not isinstance(self.backend, OpenAIBackend):
            ct = count_text(answer_json(value))
        else:
            ct = 0
        self.tokens.record(kind, pt, ct, usage=usage, shortened=bool(fit and fit.shortened),
                           over_budget=bool(fit and fit.over_budget))
        ms = (time.perf_counter() - t0) * 1000.0
        st = self.stats
        st.retries += retries
        st.latencies_ms.append(ms)
        if fallback:
            st.fallbacks[fallback] += 1
        if self.log.enabled:
            self.log.write({
                "robot": self.robot, "kind": kind, "backend": self.backend.name, "source": source,
                "fallback": fallback, "error": error, "retries": retries, "latency_ms": round(ms, 2),
                "prompt_tokens": pt, "completion_tokens": ct, "usage": list(usage) if usage else None,
                "shortened": {"turns": fit.dropped_turns, "rooms": fit.dropped_rooms} if fit and fit.shortened
                else None,
                "messages": messages, "raw_answer": raw, "decision": to_builtins(value),
            })
        return Decision(value, source, fallback, retries, ms, pt, ct, usage)
