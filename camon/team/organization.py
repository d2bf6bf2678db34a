"""How a team decides, one class per organization of the paper, chosen once
per robot (`organization_for`): camon (the comm-triggered dynamic leader,
`dynamic_leader`), fixed-leader and broadcast (`baselines`), and independent
robots (here). The runtime (`camon.team.runtime`) holds what the robot knows
of its team and asks its organization only these questions:

- `on_the_bus`: does the robot talk to its team at all;
- `shares_findings`: does it announce its finds and sightings;
- `start()`: what it listens to beyond liveliness, status and direct asks;
- `bootstrap()`: the start of an episode;
- `foregone(ctx)`: could a consultation change nothing (so none is sent);
- `consult(ctx, proposal)`: the proposal in, an assignment and its outcome out;
- `serve_direct(req)`: an ask addressed to this robot;
- `between_steps()`: time-driven rules, between the robot's steps;
- `close()`: what it declared goes.
"""

from __future__ import annotations

import logging
from typing import TYPE_CHECKING

from camon.bus import Reply
from camon.planning import MemberContext
from camon.protocol import (
    AskReply,
    AskRequest,
    Interrupt,
    MalformedMessage,
    Organization,
    Proposal,
    Status,
    TeamKeys,
    decode,
    encode,
)
from camon.robot.team_link import Assignment

if TYPE_CHECKING:
    from camon.team.runtime import TeamRuntime

log = logging.getLogger("camon.runtime")


class TeamOrganization:
    """The questions above, answered for independent robots: nothing on the
    bus, each proposal taken as it is. The other organizations build on it."""

    name = Organization.INDEPENDENT
    on_the_bus = False
    shares_findings = False

    def __init__(self, rt: TeamRuntime):
        self.rt = rt

    def start(self) -> None:
        pass

    async def bootstrap(self) -> None:
        pass

    def foregone(self, ctx: MemberContext) -> bool:
        return False

    async def consult(self, ctx: MemberContext, p: Proposal) -> tuple[Assignment | None, str]:
        return Assignment(p.action, list(p.locks), "self", p.thoughts), "self"

    async def serve_direct(self, req: AskRequest) -> tuple[bool, bytes | None]:
        return False, encode(AskReply(kind="error", reason="independent robots take no asks"))

    def between_steps(self) -> None:
        pass

    def close(self) -> None:
        pass

    # ------------------------------------------------- for the organizations that talk

    async def request(self, key: str, req: AskRequest, kind: str, to: int | None = None,
                      until_grant: bool = False) -> list[AskReply]:
        """An ask on `key`; the answers that are a robot's answers. With
        `until_grant`, it ends at a grant: nothing after one matters, and a
        robot that stepped down as the ask went out (a slow process, on a
        loaded machine) can leave it unfinished until its timeout."""
        rt = self.rt
        answers: dict[int, AskReply | None] = {}  # by reply: each is decoded once, for `enough` and here

        def answer(r: Reply) -> AskReply | None:
            if id(r) not in answers:
                try:
                    answers[id(r)] = decode(r.payload, AskReply)
                except MalformedMessage:
                    answers[id(r)] = None
            return answers[id(r)]

        def a_grant(r: Reply) -> bool:
            a = answer(r)
            return r.ok and a is not None and a.kind == "grant"

        # A get to a robot whose token goes (SIGKILL, or a hung robot past its
        # lease) ends then, not at its timeout.
        abandon = (lambda: to not in rt.alive()) if to is not None else None
        out = []
        for r in await rt.bus.request(key, encode(req), kind, timeout=rt.lead.timing.ask_timeout_s,
                                      abandon=abandon, enough=a_grant if until_grant else None):
            a = answer(r)
            if a is None:
                # Not a robot's answer: Zenoh's own error reply (a replier that
                # timed out: hung, not gone) or garbage. Either way no answer.
                rt.drop("reply_not_an_answer" if not r.ok else "malformed_reply", "reply on %s", key)
            else:
                out.append(a)
        return out

    async def decide_self(self, ctx: MemberContext, p: Proposal, status: Status, alive: set[int]) -> Assignment:
        """The leader asks itself: it decides and sends interrupts, keeps the lead."""
        rt = self.rt
        req = rt.lead.make_ask(p, status, ctx.options)
        lctx, state = rt.lead.own_context(req, alive)
        if lctx is None or state is None:
            return Assignment(p.action, list(p.locks), "self", p.thoughts)
        c = (await rt.planner.coordinate(lctx)).value
        if not rt.lead.leading:  # the lead moved on while the planner ran
            return Assignment(p.action, list(p.locks), "self", p.thoughts)
        response, interrupts = rt.lead.decide_as_leader(lctx, state, c)
        rt.state = rt.lead.state
        self.send_interrupts(interrupts)
        return rt.assignment(response, rt.lead.state)

    def send_interrupts(self, interrupts: list[Interrupt]) -> None:
        rt = self.rt
        for it in interrupts:
            rt.stats.interrupts_sent += 1
            rt.bus.put(TeamKeys.interrupt(it.robot, rt.me), encode(it), "interrupt")


def organization_for(name: str | Organization, rt: TeamRuntime) -> TeamOrganization:
    """The organization `name` for the robot of runtime `rt` (a ValueError
    that names the choices for an unknown one)."""
    from camon.team.baselines import Broadcast, FixedLeader
    from camon.team.dynamic_leader import DynamicLeader

    kinds: dict[Organization, type[TeamOrganization]] = {
        o.name: o for o in (DynamicLeader, FixedLeader, Broadcast, TeamOrganization)}
    return kinds[Organization.parse(name)](rt)

