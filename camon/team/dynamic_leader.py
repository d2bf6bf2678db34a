"""The CAMON organization on the bus, the paper's comm-triggered dynamic
leader: a member consults the leader (its proposal on `leader/ask/<me>`), the
leader coordinates and hands the lead over with its reply, the grantee claims
it on `leader/claim/<me>`; recovery through the chain of earlier leaders,
supersession of a silent holder, refutation of a forged claim, a grant taken
back. The rules are the state machine's (`camon.team.leadership`); this only
moves messages between it and the bus, for one robot's `TeamRuntime`.
"""

from __future__ import annotations

import asyncio
import logging
from typing import TYPE_CHECKING

import msgspec

from camon.bus import Handle, Sample
from camon.planning import MemberContext
from camon.protocol import (
    SEARCHED,
    AskReply,
    AskRequest,
    Claim,
    MalformedMessage,
    Organization,
    Proposal,
    TeamKeys,
    decode,
    encode,
)
from camon.robot.team_link import Assignment
from camon.team.leadership import Consultation
from camon.team.organization import TeamOrganization

if TYPE_CHECKING:
    from camon.team.runtime import TeamRuntime

log = logging.getLogger("camon.runtime")
BOOTSTRAP_WAIT_S = 30.0  # lockstep: how long the bootstrap waits for every robot's token
HOLD_S = 0.5  # realtime: an ask met while handing over waits this long at most for the handoff to end


class DynamicLeader(TeamOrganization):
    """camon: the leadership migrates to whoever consults it."""

    name = Organization.CAMON
    on_the_bus = True
    shares_findings = True

    def __init__(self, rt: TeamRuntime):
        super().__init__(rt)
        self._leader_q: Handle | None = None
        self._held: list[asyncio.Future[None]] = []  # asks held while my grant is unconfirmed

    def start(self) -> None:
        rt = self.rt
        rt.listen(rt.bus.subscribe(TeamKeys.CLAIMS, "claim"), self._on_claim)
        rt.listen(rt.bus.subscribe(TeamKeys.interrupt(rt.me, "*"), "interrupt"), rt.on_interrupt)
        rt.listen(rt.bus.subscribe(TeamKeys.FINDINGS, "finding"), rt.on_finding)

    def between_steps(self) -> None:
        self.tick()

    def close(self) -> None:
        self._step_down()
        self._release_held(closing=True)

    async def bootstrap(self) -> None:
        """The lowest live robot takes the lead with its own status: S_g
        learns every other robot's from its first ask, which it sends anyway.
        (Collecting every status first cost a get and a reply per robot, 8 of
        a 6-robot episode's 39 messages, and the asks carried the same
        states a few rounds later.)"""
        rt = self.rt
        if rt.lead.epoch > 0 or not rt.lead.is_bootstrapper(rt.alive()):
            return
        if rt.lockstep:
            # Who is the lowest live robot must not depend on who was up in
            # time. A robot missing for this long is not coming.
            loop = asyncio.get_running_loop()
            until = loop.time() + BOOTSTRAP_WAIT_S
            while len(rt.alive()) < rt.agents and loop.time() < until:
                await asyncio.sleep(0.05)
        claim = rt.lead.bootstrap([rt.status()], rt.alive())
        if claim is not None:
            log.info("robot %d leads at epoch %d (bootstrap)", rt.me, claim.epoch)
            self._became_leader(claim)

    def foregone(self, ctx: MemberContext) -> bool:
        """A member's proposal the leader can only support: its one option,
        and no room of the team's state it could be sent to instead (one it
        has no id for, not yet searched), as far as the last claim says."""
        lead = self.rt.lead
        if lead.leading or lead.holder is None or len(ctx.options) != 1:
            return False
        return not any(r.explored < SEARCHED for r in self.rt.unknown_rooms())

    async def serve_direct(self, req: AskRequest) -> tuple[bool, bytes | None]:
        return await self._serve(req, recovering=True)

    async def consult(self, ctx: MemberContext, p: Proposal) -> tuple[Assignment | None, str]:
        lead = self.rt.lead
        consultation = Consultation(lead.timing, self.rt.clock())
        status = self.rt.status()
        outcome = "timeout"
        while consultation.open(self.rt.clock()):
            self.tick()
            alive = self.rt.alive()
            target, who = lead.next_target(alive)
            holder = lead.holder
            # No grace before a recovery: a grant the dead holder sent just
            # before dying may make someone else leader meanwhile, but at an
            # epoch of its own residue, so the two can never share one; the
            # newer claim wins when they meet.
            if lead.leading or target == "self":
                if not lead.leading:
                    claim = lead.take_lead_alone(status)
                    self.rt.stats.recoveries += 1
                    log.warning("robot %d leads alone at epoch %d (no earlier leader alive)", self.rt.me, claim.epoch)
                    self._became_leader(claim)
                return await self.decide_self(ctx, p, status, alive), "self"
            if target == "leader" and who is None:
                await self.bootstrap()
                if self.rt.lockstep and not lead.leading:
                    # No leader yet, and none can come within this turn: the
                    # bootstrapper takes the lead in its own turn.
                    return None, "no_leader"
                await asyncio.sleep(lead.timing.no_leader_wait_s)  # no leader claimed yet
                continue
            req = lead.make_ask(p, status, ctx.options, recover_from=holder if target == "agent" else None)
            if target == "leader":
                key = TeamKeys.leader_ask(self.rt.me)
            else:
                assert who is not None  # next_target names the robot to recover from
                key = TeamKeys.ask(who, self.rt.me)
            replies = await self.request(key, req, "ask" if target == "leader" else "recover_ask", to=who,
                                         until_grant=True)
            if replies and target == "leader":
                lead.on_answer()
            # A grant first, whatever came before it: the old holder's
            # redirect and the new holder's grant can answer one ask, and a
            # grant left unclaimed keeps its granter silent until it is taken back.
            for reply in sorted(replies, key=lambda r: r.kind != "grant"):
                if reply.kind == "grant":
                    granted = lead.on_reply(reply)
                    if granted is None:
                        continue
                    if target == "agent":
                        self.rt.stats.recoveries += 1
                    self._became_leader(granted)
                    assert reply.response is not None  # on_reply takes no grant without one
                    return self.rt.assignment(reply.response, reply.state), \
                        "leader" if target == "leader" else "recovered"
                if reply.kind == "redirect" and reply.holder is not None:
                    lead.on_redirect(reply)
                    outcome = "redirected"
                elif reply.kind == "error":
                    return None, "refused"
            if not replies:
                # Nobody answered: leadership in transit (the new holder's
                # queryable is still on its way) while the holder's token is
                # there; otherwise next_target turns to the chain. A live holder
                # that stays silent for several asks is superseded.
                outcome = "no_reply"
                if target == "leader":
                    superseding = lead.on_silence(self.rt.clock(), status)
                    if superseding is not None:
                        self.rt.stats.supersessions += 1
                        log.warning("robot %d supersedes silent robot %s at epoch %d", self.rt.me, holder,
                                    superseding.epoch)
                        self._became_leader(superseding)
                        return await self.decide_self(ctx, p, status, self.rt.alive()), "superseded"
            await asyncio.sleep(consultation.backoff())
        return None, outcome

    # ------------------------------------------------------------- leading

    def _became_leader(self, claim: Claim) -> None:
        claim = msgspec.structs.replace(claim, round=self.rt.agent.step if self.rt.agent is not None else -1)
        self.rt.state = claim.state
        if claim.state is not None:
            self.rt.know_found(claim.state.found)
        self.rt.stats.claims += 1
        # The claim and the leader queryable go out as soon as the robot's
        # task yields, not before its decision returns: the robot has its
        # answer and moves on (a put and a declare cost about 0.2 ms here),
        # as the leader's interrupts wait for its reply; the robot's loop
        # yields before it sends its action, so they still precede it. In
        # order, and on the state of then: a step-down meanwhile means no
        # queryable.
        asyncio.get_running_loop().call_soon(self._announce, claim)

    def _announce(self, claim: Claim) -> None:
        if self.rt.closed:
            return
        self.rt.bus.put(TeamKeys.claim(self.rt.me), encode(claim), "claim")
        if self.rt.lead.leading and self._leader_q is None:
            self._leader_q = self.rt.bus.serve(TeamKeys.LEADER_ASKS, self._serve_leader, "leader_ask")

    def _step_down(self) -> None:
        if self._leader_q is not None:
            self._leader_q.close()
            self._leader_q = None

    async def _serve_leader(self, key: str, payload: bytes) -> tuple[bool, bytes | None]:
        req = self.rt.decode_ask(key, payload)
        if isinstance(req, AskReply):
            return False, encode(req)
        if req.asker == self.rt.me:
            # My own ask on the leader key, met by my own queryable while I
            # hand over (a get reaches its own session's queryables too): it
            # asks the others, not me. Answered, its refusal was taken for
            # the leader's, and the grant the same ask got was lost.
            return True, None
        return await self._serve(req, recovering=False)

    async def _handoff_ended(self) -> None:
        """Until my grant is confirmed or taken back, HOLD_S at most."""
        waiter = asyncio.get_running_loop().create_future()
        self._held.append(waiter)
        try:
            await asyncio.wait([waiter], timeout=HOLD_S)
        finally:
            if waiter in self._held:
                self._held.remove(waiter)

    def _release_held(self, closing: bool = False) -> None:
        """The held asks are answered now, once the handoff has ended."""
        if self.rt.lead.handing_over and not closing:
            return
        for waiter in self._held:
            if not waiter.done():
                waiter.set_result(None)
        self._held.clear()

    async def _serve(self, req: AskRequest, recovering: bool, may_hold: bool = True) -> tuple[bool, bytes | None]:
        lead = self.rt.lead
        lctx, refusal, state = lead.serve(req, self.rt.alive(), recovering=recovering)
        if refusal is not None and refusal.kind == "redirect" and not recovering and lead.handing_over:
            # On the leader key while my grant is unconfirmed: the new holder
            # answers there once its queryable is up. In realtime the ask is
            # held until the handoff ends, then answered as of then (a
            # redirect once the grantee's claim is here, served if I took the
            # grant back): one answer when the new holder can take the next
            # ask, where silence had the asker retry blind with a doubling
            # backoff (a 32-robot team's p99). In lockstep, silence: the new
            # holder answers within the same turn.
            if self.rt.lockstep or not may_hold:
                return True, None
            await self._handoff_ended()
            return await self._serve(req, recovering, may_hold=False)
        if refusal is not None:
            return refusal.kind != "error", encode(refusal)
        assert lctx is not None and state is not None  # served: no refusal
        before = (lead.epoch, lead.leading, lead.holder)
        c = (await self.rt.planner.coordinate(lctx)).value
        if (lead.epoch, lead.leading, lead.holder) != before:
            # A language model's answer took a while and the lead moved
            # meanwhile (a claim, a take-back): this grant would be stale.
            return True, encode(AskReply(kind="redirect", epoch=lead.epoch, holder=lead.holder,
                                         reason="the lead moved while deciding"))
        reply, interrupts = lead.grant(req, lctx, state, c, now=self.rt.clock())
        self.rt.stats.handoffs += 1
        self.rt.state = reply.state
        if recovering:
            log.warning("robot %d resumed the lead for robot %d after robot %s was lost (epoch %d)", self.rt.me,
                        req.asker, req.recover_from, reply.epoch)
        # The leader queryable stays until the grantee's claim is seen
        # (answering only the grantee meanwhile), so a lost reply cannot leave
        # the team without anyone answering. In lockstep the interrupts go
        # before the reply, so they reach their robots before the asker's turn
        # ends; otherwise after it (the bus sends it when this returns): the
        # asker is not kept waiting for them.
        if self.rt.lockstep:
            self.send_interrupts(interrupts)
        else:
            asyncio.get_running_loop().call_soon(self.send_interrupts, interrupts)
        return True, encode(reply)

    # ------------------------------------------------------------- claims

    def _on_claim(self, s: Sample) -> None:
        try:
            claim = decode(s.payload, Claim)
        except MalformedMessage as e:
            self.rt.drop(f"{e.reason}_claim", "a claim on %s: %s", s.key, e)
            return
        if TeamKeys.sender(s.key) != claim.holder:
            self.rt.drop("claim_not_from_holder", "claim for robot %s on %s", claim.holder, s.key)
            return
        lead = self.rt.lead
        outcome = lead.on_claim(claim, self.rt.alive(), self.rt.clock())
        if outcome in ("adopted", "stepped_down", "confirmed") and claim.state is not None \
                and claim.epoch >= lead.epoch:
            self.rt.state = claim.state
            self.rt.know_found(claim.state.found)
        if outcome.startswith("dropped:"):
            self.rt.drop(outcome.split(":", 1)[1], "claim for robot %s at epoch %s", claim.holder, claim.epoch)
        elif outcome == "refute":
            refutation = lead.refute(claim, self.rt.status())
            self.rt.stats.refutations += 1
            log.warning("robot %d refutes a claim in its name at epoch %d: it leads at epoch %d", self.rt.me,
                        claim.epoch, refutation.epoch)
            self._became_leader(refutation)
        elif outcome == "stepped_down":
            log.warning("robot %d steps down: robot %d leads at epoch %d", self.rt.me, claim.holder, claim.epoch)
        if not lead.leading and not lead.handing_over:
            # The `leader` queryable is held while leading or handing over,
            # never after: a newer claim can also overtake a pending grant
            # (its grantee granted on before its own claim got here), and a
            # queryable kept then answered every ask with a redirect (two
            # robots of a 32-robot team answered 17,000 asks so).
            self._step_down()
        self._release_held()

    def tick(self) -> None:
        """Time-driven rules of the leadership: a grant never confirmed is taken back."""
        grantee = self.rt.lead.granted[1] if self.rt.lead.granted else None
        claim = self.rt.lead.tick(self.rt.clock())
        if claim is not None:
            self.rt.stats.grants_taken_back += 1
            log.warning("robot %d takes back its grant to robot %s: no claim came (epoch %d)", self.rt.me, grantee,
                        claim.epoch)
            self._became_leader(claim)
            self._release_held()
