"""The CAMON organization on the bus: a member consults the leader (its
proposal on `leader/ask/<me>`), the leader coordinates and hands the lead
over with its reply, the grantee claims it on `leader/claim/<me>`; recovery
through the chain of earlier leaders, supersession of a silent holder,
refutation of a forged claim, a grant taken back. A mixin of `TeamRuntime`:
the rules are the state machine's (`camon.team.leadership`), this only moves
messages between it and the bus.
"""

from __future__ import annotations

import asyncio
import logging

import msgspec

from camon.protocol import (
    AskReply,
    AskRequest,
    Claim,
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
from camon.team.leadership import Consultation

log = logging.getLogger("camon.runtime")


class Consultations:
    """Asking, leading and serving, for `TeamRuntime`."""

    async def _request(self, key: str, req: AskRequest, kind: str, to: int | None = None) -> list[AskReply]:
        out = []
        # A get to a robot whose token goes (SIGKILL, or a hung robot past its
        # lease) ends then, not at its timeout.
        abandon = (lambda: to not in self.alive()) if to is not None else None
        for r in await self.bus.request(key, encode(req), kind, timeout=self.lead.timing.ask_timeout_s,
                                        abandon=abandon):
            try:
                out.append(decode(r.payload, AskReply))
            except MalformedMessage:
                # Not a robot's answer: Zenoh's own error reply (a replier that
                # timed out: hung, not gone) or garbage. Either way no answer.
                self._drop("reply_not_an_answer" if not r.ok else "malformed_reply", "reply on %s", key)
        return out

    async def _decide_camon(self, ctx, p: Proposal) -> tuple[Assignment | None, str]:
        lead = self.lead
        consultation = Consultation(lead.timing, self.clock())
        status = self.status()
        outcome = "timeout"
        while consultation.open(self.clock()):
            self.tick()
            alive = self.alive()
            target, who = lead.next_target(alive)
            holder = lead.holder
            # No grace before a recovery: a grant the dead holder sent just
            # before dying may make someone else leader meanwhile, but at an
            # epoch of its own residue, so the two can never share one; the
            # newer claim wins when they meet.
            if lead.leading or target == "self":
                if not lead.leading:
                    claim = lead.take_lead_alone(status)
                    self.stats.recoveries += 1
                    log.warning("robot %d leads alone at epoch %d (no earlier leader alive)", self.me, claim.epoch)
                    self._became_leader(claim)
                return await self._decide_self(ctx, p, status, alive), "self"
            if target == "leader" and who is None:
                await self.maybe_bootstrap()
                if self.lockstep and not lead.leading:
                    # No leader yet, and none can come within this turn: the
                    # bootstrapper takes the lead in its own turn.
                    return None, "no_leader"
                await asyncio.sleep(lead.timing.no_leader_wait_s)  # no leader claimed yet
                continue
            req = lead.make_ask(p, status, ctx.options, recover_from=holder if target == "agent" else None)
            key = TeamKeys.leader_ask(self.me) if target == "leader" else TeamKeys.ask(who, self.me)
            replies = await self._request(key, req, "ask" if target == "leader" else "recover_ask", to=who)
            if replies and target == "leader":
                lead.on_answer()
            for reply in replies:
                if reply.kind == "grant":
                    claim = lead.on_reply(reply)
                    if claim is None:
                        continue
                    if target == "agent":
                        self.stats.recoveries += 1
                    self._became_leader(claim)
                    return self._assignment(reply.response, reply.state), \
                        "leader" if target == "leader" else "recovered"
                if reply.kind == "redirect" and reply.holder is not None:
                    lead.on_redirect(reply)
                    outcome = "redirected"
                elif reply.kind == "error":
                    self.stats.refused[reply.reason[:40]] += 1
                    return None, "refused"
            if not replies:
                # Nobody answered: leadership in transit (the new holder's
                # queryable is still on its way) while the holder's token is
                # there; otherwise next_target turns to the chain. A live holder
                # that stays silent for several asks is superseded.
                outcome = "no_reply"
                if target == "leader":
                    claim = lead.on_silence(self.clock(), status)
                    if claim is not None:
                        self.stats.supersessions += 1
                        log.warning("robot %d supersedes silent robot %s at epoch %d", self.me, holder, claim.epoch)
                        self._became_leader(claim)
                        return await self._decide_self(ctx, p, status, self.alive()), "superseded"
            await asyncio.sleep(consultation.backoff())
        return None, outcome

    async def _decide_self(self, ctx, p: Proposal, status: Status, alive: set[int]) -> Assignment:
        """The leader asks itself: it decides and sends interrupts, keeps the lead."""
        req = self.lead.make_ask(p, status, ctx.options)
        lctx, state = self.lead.own_context(req, alive)
        if lctx is None:
            return Assignment(p.action, list(p.locks), "self", p.thoughts)
        c = (await self.planner.coordinate(lctx)).value
        if not self.lead.leading:  # the lead moved on while the planner ran
            return Assignment(p.action, list(p.locks), "self", p.thoughts)
        response, interrupts = self.lead.decide_as_leader(lctx, state, c)
        self._state = self.lead.state
        self._send_interrupts(interrupts)
        return self._assignment(response, self.lead.state)

    # ------------------------------------------------------------- leading

    def _became_leader(self, claim: Claim) -> None:
        claim = msgspec.structs.replace(claim, round=self.agent.step if self.agent is not None else -1)
        self._state = claim.state
        if claim.state is not None:
            self._know_found(claim.state.found)
        self.stats.claims += 1
        # The claim and the leader queryable go out as soon as the robot's
        # task yields, not before its decision returns: the robot has its
        # answer and moves on (a put and a declare cost about 0.2 ms here),
        # as the leader's interrupts wait for its reply; the robot's loop
        # yields before it sends its action, so they still precede it. In
        # order, and on the state of then: a step-down meanwhile means no
        # queryable.
        asyncio.get_running_loop().call_soon(self._announce, claim)

    def _announce(self, claim: Claim) -> None:
        if self._closed:
            return
        self.bus.put(TeamKeys.claim(self.me), encode(claim), "claim")
        if self.lead.leading and self._leader_q is None:
            self._leader_q = self.bus.serve(TeamKeys.LEADER_ASKS, self._serve_leader, "leader_ask")

    def _step_down(self) -> None:
        if self._leader_q is not None:
            self._leader_q.close()
            self._leader_q = None

    def _decode_ask(self, key: str, payload: bytes) -> AskRequest | AskReply:
        """The ask, or the error to answer with. The asker is the one the key
        names (under access control, the only one who may ask on it)."""
        try:
            req = decode(payload, AskRequest)
        except MalformedMessage as e:
            self.stats.malformed["ask"] += 1
            return AskReply(kind="error", reason=f"malformed request: {e}")
        if TeamKeys.sender(key) != req.asker:
            self._drop("ask_not_from_asker", "ask for robot %s on %s", req.asker, key)
            return AskReply(kind="error", reason=f"an ask on {key} must come from the robot it names")
        return req

    async def _serve_leader(self, key: str, payload: bytes) -> tuple[bool, bytes | None]:
        return await self._serve_ask(key, payload, recovering=False)

    async def _serve_direct(self, key: str, payload: bytes) -> tuple[bool, bytes | None]:
        req = self._decode_ask(key, payload)
        if isinstance(req, AskReply):
            return False, encode(req)
        if self.org == Organization.BROADCAST:
            return self._serve_broadcast(req)
        if self.org == Organization.FIXED_LEADER:
            return await self._serve_fixed(req)
        return await self._serve_ask(key, payload, recovering=True)

    async def _serve_ask(self, key: str, payload: bytes, recovering: bool) -> tuple[bool, bytes | None]:
        req = self._decode_ask(key, payload)
        if isinstance(req, AskReply):
            return False, encode(req)
        lead = self.lead
        lctx, refusal, state = lead.serve(req, self.alive(), recovering=recovering)
        if refusal is not None and refusal.kind == "redirect" and not recovering and lead.handing_over:
            # On the leader key while my grant is unconfirmed: the new holder
            # answers there; a redirect from me too would only double the
            # messages of every ask in the handoff.
            return True, None
        if refusal is not None:
            self.stats.refused[refusal.reason[:40]] += 1
            return refusal.kind != "error", encode(refusal)
        before = (lead.epoch, lead.leading, lead.holder)
        c = (await self.planner.coordinate(lctx)).value
        if (lead.epoch, lead.leading, lead.holder) != before:
            # A language model's answer took a while and the lead moved
            # meanwhile (a claim, a take-back): this grant would be stale.
            return True, encode(AskReply(kind="redirect", epoch=lead.epoch, holder=lead.holder,
                                         reason="the lead moved while deciding"))
        reply, interrupts = lead.grant(req, lctx, state, c, now=self.clock())
        self.stats.handoffs += 1
        self._state = reply.state
        if recovering:
            log.warning("robot %d resumed the lead for robot %d after robot %s was lost (epoch %d)", self.me,
                        req.asker, req.recover_from, reply.epoch)
        # The leader queryable stays until the grantee's claim is seen
        # (answering only the grantee meanwhile), so a lost reply cannot leave
        # the team without anyone answering. In lockstep the interrupts go
        # before the reply, so they reach their robots before the asker's turn
        # ends; otherwise after it (the bus sends it when this returns): the
        # asker is not kept waiting for them.
        if self.lockstep:
            self._send_interrupts(interrupts)
        else:
            asyncio.get_running_loop().call_soon(self._send_interrupts, interrupts)
        return True, encode(reply)

    def _send_interrupts(self, interrupts: list[Interrupt]) -> None:
        for it in interrupts:
            self.stats.interrupts_sent += 1
            self.bus.put(TeamKeys.interrupt(it.robot, self.me), encode(it), "interrupt")

    # ------------------------------------------------------------- claims

    def _on_claim(self, s) -> None:
        try:
            claim = decode(s.payload, Claim)
        except MalformedMessage:
            self.stats.malformed["claim"] += 1
            return
        if TeamKeys.sender(s.key) != claim.holder:
            self._drop("claim_not_from_holder", "claim for robot %s on %s", claim.holder, s.key)
            return
        lead = self.lead
        outcome = lead.on_claim(claim, self.alive(), self.clock())
        if outcome in ("adopted", "stepped_down", "confirmed") and claim.state is not None \
                and claim.epoch >= lead.epoch:
            self._state = claim.state
            self._know_found(claim.state.found)
        if outcome.startswith("dropped:"):
            self._drop(outcome.split(":", 1)[1], "claim for robot %s at epoch %s", claim.holder, claim.epoch)
        elif outcome == "refute":
            refutation = lead.refute(claim, self.status())
            self.stats.refutations += 1
            log.warning("robot %d refutes a claim in its name at epoch %d: it leads at epoch %d", self.me,
                        claim.epoch, refutation.epoch)
            self._became_leader(refutation)
        elif outcome in ("stepped_down", "confirmed"):
            if outcome == "stepped_down":
                log.warning("robot %d steps down: robot %d leads at epoch %d", self.me, claim.holder, claim.epoch)
            self._step_down()

    def tick(self) -> None:
        """Time-driven rules of the leadership: a grant never confirmed is taken back."""
        grantee = self.lead.granted[1] if self.lead.granted else None
        claim = self.lead.tick(self.clock())
        if claim is not None:
            self.stats.grants_taken_back += 1
            log.warning("robot %d takes back its grant to robot %s: no claim came (epoch %d)", self.me, grantee,
                        claim.epoch)
            self._became_leader(claim)
