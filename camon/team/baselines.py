"""The paper's baseline organizations on the bus: fixed-leader (robot 0
decides for everyone, keeps the lead, sends no interrupts) and broadcast
(every robot asks every other one for its state and decides over what it
heard)."""

from __future__ import annotations

from typing import TYPE_CHECKING

from camon.planning import MemberContext
from camon.protocol import AskReply, AskRequest, GlobalState, Organization, Proposal, TeamKeys, encode
from camon.robot.team_link import Assignment
from camon.team.leadership import Leadership
from camon.team.merge import merge_status
from camon.team.organization import TeamOrganization

if TYPE_CHECKING:
    from camon.team.runtime import TeamRuntime


class FixedLeader(TeamOrganization):
    """fixed-leader: robot 0 leads from the start and never hands over."""

    name = Organization.FIXED_LEADER
    on_the_bus = True

    def __init__(self, rt: TeamRuntime):
        super().__init__(rt)
        if rt.me == 0:
            rt.lead.lead_at(1, GlobalState())

    async def consult(self, ctx: MemberContext, p: Proposal) -> tuple[Assignment | None, str]:
        rt = self.rt
        status = rt.status()
        if rt.me == 0:
            return await self.decide_self(ctx, p, status, rt.alive()), "self"
        req = rt.lead.make_ask(p, status, ctx.options)
        for reply in await self.request(TeamKeys.ask(0, rt.me), req, "ask"):
            if reply.kind == "answer" and reply.response is not None:
                rt.state = reply.state
                return rt.assignment(reply.response, reply.state), "leader"
            return None, "refused"
        return None, "no_leader"

    async def serve_direct(self, req: AskRequest) -> tuple[bool, bytes]:
        rt = self.rt
        lead, alive = rt.lead, rt.alive()
        if not lead.leading:
            return False, encode(AskReply(kind="error", reason="not the fixed leader"))
        refusal = lead.check(req, alive)
        if refusal is not None:
            return False, encode(refusal)
        lctx, state = lead.own_context(req, alive)
        if lctx is None:
            return False, encode(AskReply(kind="error", reason="none of the options is a known room"))
        c = (await rt.planner.coordinate(lctx)).value
        # The fixed leader answers the asker only; it sends no interrupts. The
        # state is taken again: another answer may have changed it meanwhile.
        lctx, state = lead.own_context(req, alive)
        if lctx is None or state is None:  # its rooms changed meanwhile
            return False, encode(AskReply(kind="error", reason="none of the options is a known room"))
        response, _ = lead.decide_as_leader(lctx, state, c)
        rt.state = lead.state
        return True, encode(AskReply(kind="answer", epoch=lead.epoch, holder=rt.me, response=response,
                                     state=lead.state))


class Broadcast(TeamOrganization):
    """broadcast: each robot asks every other one for its state, then
    decides as a leader would, over what it heard."""

    name = Organization.BROADCAST
    on_the_bus = True

    async def consult(self, ctx: MemberContext, p: Proposal) -> tuple[Assignment | None, str]:
        rt = self.rt
        status = rt.status()
        alive = rt.alive()
        state = merge_status(GlobalState(), status, rt.goals)
        req = rt.lead.make_ask(p, status, ctx.options)
        for rid in sorted(alive - {rt.me}):
            for reply in await self.request(TeamKeys.ask(rid, rt.me), req, "broadcast_ask"):
                if reply.kind == "status" and reply.status is not None:
                    state = merge_status(state, reply.status, rt.goals)
        rt.know_found(state.found)
        # This round's leader, for this one decision: the asker itself.
        deciding = Leadership(rt.me, rt.goals, rt.agents)
        deciding.lead_at(1, state)
        lctx, st = deciding.own_context(req, alive)
        if lctx is None or st is None:
            return None, "no_rooms"
        c = (await rt.planner.coordinate(lctx, kind="broadcast")).value
        response, _ = deciding.decide_as_leader(lctx, st, c)
        rt.state = deciding.state
        return rt.assignment(response, deciding.state), "broadcast"

    async def serve_direct(self, req: AskRequest) -> tuple[bool, bytes]:
        rt = self.rt
        if req.asker not in rt.alive() or req.asker == rt.me:
            return False, encode(AskReply(kind="error", reason="not a live robot of this team"))
        if rt.agent is not None:
            rt.know_found(req.status.found)
        return True, encode(AskReply(kind="status", status=rt.status()))
