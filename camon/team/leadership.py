"""Comm-triggered dynamic leadership as a pure state
machine: events in, messages and state out. No Zenoh, no threads, no clocks:
the process code (camon/team/runtime.py) feeds it and sends what it returns.

- Bootstrap: the robot with the lowest id becomes leader at its first epoch
  with its own status (the runtime passes no other: S_g learns each robot's
  from its first ask).
- Ask: a member sends its proposal and its own state to the holder; the
  holder merges the state into the global state S_g, coordinates (the planner
  runs outside, between `serve` and `grant`), and replies with the response,
  S_g and leadership at epoch + 1. It sends the interrupts it decided. The
  asker takes the lead and publishes a claim.
- Fencing: everything carries an epoch; anything older than the highest
  epoch seen is refused or ignored. Epoch e can only ever be held by robot
  e mod N (N the team size): every grant and every takeover picks the next
  epoch of its new holder's residue, so two robots never lead the same epoch,
  even when two take over at once.
- Crash: when the holder is gone, the asker turns to the previous holders in
  the chain, newest first; one of them resumes from the state it handed over,
  merged with the asker's, and hands leadership on at a higher epoch. With
  nobody alive in the chain the asker takes the lead with its own state.
- Handoff confirmation: a grant is only a promise until the grantee's claim
  is seen. Until then the grantor keeps answering (redirecting others to the
  grantee); the grantee asking again means it never got the grant, and is
  granted again at a higher epoch; a grant not confirmed within
  `Timing.confirm_s` is taken back at a higher epoch. A reply that reaches an
  asker after it gave up is never delivered (the get has ended), so a robot
  never leads on a grant it did not take.
- Validation: a claim changes nothing unless its epoch is within
  `epoch_allowance` of the highest seen (what a legitimate history could
  have reached since this robot last accepted a claim), its holder is a live
  robot of the team and its state keeps the invariants (one lock per goal,
  no lock on a found goal, goals of this episode only). A claim in this
  robot's own name that it did not make is refuted: the robot takes the lead
  above it. Whatever a robot accepts lies far enough below the codec's
  ceiling (EPOCH_MAX) that every legitimate step above it, a refutation
  included, is accepted in turn by the robots that took it.

Time enters only as `now` arguments (seconds on any monotonic clock), so
every timing rule is tested without sleeping.
"""

from __future__ import annotations

import msgspec

from camon.planning.state import Coordination, Directive, LeaderContext
from camon.protocol import (
    EPOCH_MAX,
    AskReply,
    AskRequest,
    Claim,
    GlobalState,
    Interrupt,
    Option,
    Proposal,
    Response,
    Status,
    epoch_for,
)
from camon.team.checks import House, state_problem
from camon.team.merge import (
    apply_coordination,
    leader_context,
    mark_alive,
    merge_status,
    to_local_room,
)
from camon.team.timing import Consultation, Timing

CHAIN_MAX = 8
# What a robot that cannot judge the jump (no claim and no start time) takes
# at most: half the codec's ceiling, so that all the team's steps above any
# epoch it took still fit under EPOCH_MAX.
FRESH_EPOCH_MAX = EPOCH_MAX // 2

# The timing rules live in camon.team.timing; they are the leadership's, so importable from here too.
__all__ = ["CHAIN_MAX", "Consultation", "Leadership", "Timing"]


class Leadership:
    """One robot's view of the leadership."""

    def __init__(self, me: int, goals: list[str], team_size: int, timing: Timing | None = None):
        self.me = me
        self.goals = list(goals)
        self.team_size = team_size
        # What a claim's or a grant's S_g is checked against (the runtime adds the house's bounds).
        self.house = House(tuple(goals), team_size)
        self.timing = timing or Timing()
        self.epoch = 0  # the highest epoch seen
        self.holder: int | None = None
        self.chain: list[int] = []  # previous holders, oldest first
        self.leading = False
        self.why = ""  # how this robot came to lead, while it does
        self.state: GlobalState | None = None  # S_g while leading
        self.handed: GlobalState | None = None  # S_g as last handed over (for recovery)
        # A grant not yet confirmed by its grantee's claim: (epoch, grantee, when).
        self.granted: tuple[int, int, float] | None = None
        self.known: GlobalState | None = None  # the newest S_g seen in a claim or grant
        # S_g as this robot's own decisions see it: the last claim, answer or
        # grant it took in (what `TeamRuntime.state` reads and writes).
        self.seen: GlobalState | None = None
        self.silence: tuple[int, float] | None = None  # (unanswered asks in a row, since when)
        self.claim_at: float | None = None  # when the last claim was accepted (`now` of on_claim)
        self.started_at: float | None = None  # `now` when this robot joined the episode (before any claim)

    # ------------------------------------------------------------- bootstrap

    def is_bootstrapper(self, alive: set[int]) -> bool:
        return self.me == min(alive | {self.me})

    def bootstrap(self, statuses: list[Status], alive: set[int]) -> Claim | None:
        """The lowest-id live robot takes the lead at its first epoch from the
        statuses it has. Nothing happens once any leadership was seen."""
        if self.epoch > 0 or not self.is_bootstrapper(alive):
            return None
        state = GlobalState()
        for st in sorted(statuses, key=lambda s: s.robot):
            state = merge_status(state, st, self.goals)
        return self._lead(self._mine_above(0), state, [], "bootstrap")

    def _mine_above(self, epoch: int) -> int:
        return epoch_for(self.me, epoch, self.team_size)

    def _lead(self, epoch: int, state: GlobalState, chain: list[int], why: str = "grant") -> Claim:
        self.why = why
        self.epoch = epoch
        self.holder = self.me
        self.chain = list(chain)[-CHAIN_MAX:]
        self.leading = True
        self.state = state
        self.known = state
        self.granted = None
        self.silence = None
        claim = self.current_claim()
        assert claim is not None  # this robot leads now
        return claim

    def lead_at(self, epoch: int, state: GlobalState) -> Claim:
        """Lead from the start (the fixed leader)."""
        return self._lead(epoch, state, [], "fixed")

    # ------------------------------------------------------------- claims

    def current_claim(self) -> Claim | None:
        """This robot's claim as it stands, while it leads (else None): sent
        again when a robot rejoins that may have missed the newer claims."""
        if not (self.leading and self.holder == self.me):
            return None
        return Claim(holder=self.me, epoch=self.epoch, chain=list(self.chain), state=self.state,
                     why=self.why)  # type: ignore[arg-type]  # one of Claim's reasons, set by _lead

    def epoch_allowance(self, now: float | None) -> int | None:
        """How far above the highest epoch it knows this robot takes a claim
        (None: anything below FRESH_EPOCH_MAX, for a robot that cannot judge):
        `Timing.max_epoch_jump`, plus what the team could legitimately have
        advanced since this robot last accepted a claim (or joined), at
        `Timing.epoch_rate` per unit of `now` per robot squared. A silence
        does not open the range: it widens it as fast as real handoffs could."""
        since = self.claim_at if self.claim_at is not None else self.started_at
        if now is None or since is None:
            return self.timing.max_epoch_jump if self.epoch > 0 else None
        return self.timing.max_epoch_jump + int(self.timing.epoch_rate * self.team_size ** 2 * max(0.0, now - since))

    def claim_problem(self, claim: Claim, alive: set[int], now: float | None = None) -> str | None:
        """Why a claim must change nothing (None: it may). Reasons are short
        words, counted by the runtime."""
        allowance = self.epoch_allowance(now)
        top = FRESH_EPOCH_MAX if allowance is None else min(EPOCH_MAX - 1, self.epoch + allowance)
        if not 0 < claim.epoch <= top:
            return "epoch_range"
        if claim.holder not in alive:
            return "holder_not_live"
        if claim.epoch % max(1, self.team_size) != claim.holder % max(1, self.team_size):
            return "epoch_not_holders"
        if any(not isinstance(r, int) or r < 0 for r in claim.chain) or len(claim.chain) > CHAIN_MAX:
            return "chain"
        if claim.state is not None and state_problem(claim.state, self.house) is not None:
            return "state_invariants"
        return None

    def on_claim(self, claim: Claim, alive: set[int] | None = None, now: float | None = None) -> str:
        """What a claim does here, one word:

        - "dropped:<reason>": invalid (see claim_problem); nothing changed;
        - "refute": a claim in my name that I did not make: call `refute`;
        - "stale": not above what I know; ignored;
        - "confirmed": the grantee of my pending grant took the lead;
        - "stepped_down": I led and a newer claim wins;
        - "adopted": a newer holder, noted.
        """
        alive = alive if alive is not None else {claim.holder, self.me}
        problem = self.claim_problem(claim, alive, now)
        if problem is not None:
            return f"dropped:{problem}"
        if now is not None:
            self.claim_at = now
        if claim.holder == self.me:
            mine = self.leading and claim.epoch == self.epoch
            return "stale" if mine or claim.epoch < self.epoch else "refute"
        # Claims are ordered by (epoch, holder), like ballots: two robots that
        # took the lead alone at the same epoch (the second after the first
        # died, before its claim arrived) resolve to one.
        if (claim.epoch, claim.holder) <= (self.epoch, self.holder if self.holder is not None else -1):
            if self.granted and claim.holder == self.granted[1]:
                # The grantee leads (on this grant, or an earlier one of mine
                # it took while I granted again): nothing to take back.
                self.granted = None
                return "confirmed"
            return "stale"
        outcome = "adopted"
        if self.granted is not None:
            outcome = "confirmed" if claim.holder == self.granted[1] else "adopted"
            self.granted = None
        if self.leading:
            self.handed = self.state
            self.leading = False
            self.state = None
            outcome = "stepped_down"
        self.epoch = claim.epoch
        self.holder = claim.holder
        self.chain = list(claim.chain)
        if claim.state is not None:
            self.known = claim.state
        return outcome

    def refute(self, claim: Claim, status: Status, why: str = "refute") -> Claim:
        """A claim in my name that I did not make: lead above it, so the team
        is never left with a holder that does not serve."""
        self.epoch = max(self.epoch, claim.epoch)
        base = (self.state if self.leading else None) or self.known or self.handed or GlobalState()
        state = merge_status(base, status, self.goals)
        chain = [*self.chain, self.holder] if self.holder not in (None, self.me) else list(self.chain)
        return self._lead(self._mine_above(self.epoch), state, chain, why)

    def on_silence(self, now: float, status: Status) -> Claim | None:
        """An ask to the live holder got no answer at all. After
        `supersede_after` in a row over `supersede_window_s`, the holder is
        superseded: this robot leads above it (the claim to publish)."""
        count, since = self.silence or (0, now)
        self.silence = (count + 1, since)
        t = self.timing
        if count + 1 < t.supersede_after or now - since < t.supersede_window_s or self.leading:
            return None
        return self.refute(Claim(holder=self.me, epoch=self.epoch), status, "supersede")

    def on_answer(self) -> None:
        """Any reply from the team's leader key ends a silence."""
        self.silence = None

    def on_redirect(self, reply: AskReply) -> None:
        """A robot that does not lead names the holder it knows."""
        if reply.holder is not None and reply.holder != self.me and reply.epoch >= self.epoch:
            self.holder = reply.holder

    def tick(self, now: float) -> Claim | None:
        """Time passes: a grant its grantee never confirmed is taken back at a
        higher epoch (the claim to publish), else None."""
        if self.granted is None or now - self.granted[2] < self.timing.confirm_s or self.leading:
            return None
        epoch, grantee, _ = self.granted
        if self.epoch > epoch or self.holder != grantee:
            self.granted = None  # leadership moved on meanwhile
            return None
        # The grantee stays out of the chain: it may never have led, and a
        # recovery must not wait on a robot with nothing to resume from.
        return self._lead(self._mine_above(self.epoch), self.handed or GlobalState(), list(self.chain), "take_back")

    @property
    def handing_over(self) -> bool:
        """A grant is out and not yet confirmed: keep the `leader` queryable."""
        return self.granted is not None

    # ------------------------------------------------------------- asking

    def make_ask(self, proposal: Proposal, status: Status, options: list[Option],
                 recover_from: int | None = None) -> AskRequest:
        return AskRequest(asker=self.me, epoch_seen=self.epoch, proposal=proposal, status=status, options=options,
                          recover_from=recover_from)

    def next_target(self, alive: set[int]) -> tuple[str, int | None]:
        """Whom to ask: ("leader", holder) while the holder lives (or is not
        known yet), ("agent", r) for the newest live previous holder when it is
        gone, ("self", None) when nobody in the chain is left."""
        if self.holder is None or self.holder in alive or self.holder == self.me:
            return "leader", self.holder
        for r in reversed(self.chain):
            if r in alive and r != self.me:
                return "agent", r
        # Nobody who led is left. The lowest live id takes the lead, as at the
        # bootstrap, so that two askers cannot both lead alone.
        lowest = min(alive | {self.me})
        if lowest == self.me:
            return "self", None
        return "agent", lowest

    def take_lead_alone(self, status: Status) -> Claim:
        """Nobody who led is left: lead with what this robot knows."""
        base = self.handed if self.handed is not None else GlobalState()
        state = merge_status(base, status, self.goals)
        chain = [*self.chain, self.holder] if self.holder is not None else list(self.chain)
        return self._lead(self._mine_above(self.epoch), state, chain, "alone")

    def on_reply(self, reply: AskReply) -> Claim | None:
        """The asker takes the lead granted by a reply (unless a newer epoch
        was seen meanwhile, then the grant is stale and ignored, or its state
        breaks the invariants, or it holds no response)."""
        if reply.kind != "grant" or reply.state is None or reply.response is None or reply.epoch <= self.epoch:
            return None
        if reply.epoch % max(1, self.team_size) != self.me % max(1, self.team_size):
            return None
        if reply.epoch >= EPOCH_MAX or state_problem(reply.state, self.house):
            return None
        return self._lead(reply.epoch, reply.state, reply.chain)

    # ------------------------------------------------------------- serving

    def check(self, req: AskRequest, alive: set[int], recovering: bool = False) -> AskReply | None:
        """An error or redirect reply for a request that must not be served
        (None: serve it). Leadership never passes to something that is not a
        live robot of the team with a valid request."""
        if req.asker == self.me:
            return AskReply(kind="error", reason="a robot does not ask itself over the network")
        if req.asker not in alive:
            return AskReply(kind="error", reason=f"robot {req.asker} is not a live robot of this team")
        if not 0 <= req.asker < 10_000 or req.status.robot != req.asker or req.status.record.id != req.asker:
            return AskReply(kind="error", reason="the status is not the asker's own")
        bad = [g for g in req.proposal.locks if g not in self.goals]
        if bad:
            return AskReply(kind="error", reason=f"locks on goals {bad} that the team does not have")
        if not req.options or req.proposal.action not in {o.room for o in req.options}:
            return AskReply(kind="error", reason="the proposal's room is not among its options")
        if req.epoch_seen > self.epoch:
            if self.leading and req.epoch_seen <= self.epoch + self.timing.max_epoch_jump:
                # I lead, yet the asker saw a newer claim: one I never made (a
                # forged one, or one I missed while cut off). Serving above it
                # is safe (the grant's epoch outranks it) and keeps the team
                # moving; redirecting would send the asker to nobody.
                self.epoch = req.epoch_seen
                return None
            if recovering and req.recover_from is not None and req.recover_from not in alive \
                    and req.epoch_seen <= self.epoch + self.timing.max_epoch_jump:
                # The asker's holder is gone and it knows more than I do: my
                # redirect would be older than what it has. Resume for it (the
                # grant goes above the epoch it saw).
                return None
            return AskReply(kind="redirect", epoch=self.epoch, holder=self.holder,
                            reason=f"epoch {req.epoch_seen} is newer than mine ({self.epoch})")
        if self.granted is not None and req.asker == self.granted[1] and not recovering:
            # The grantee asks the leader: it never took my grant (a lost or
            # late reply, or a grant won by a forged ask). Grant again, higher.
            return None
        if recovering and not self.leading:
            if req.recover_from is None or req.recover_from in alive:
                return AskReply(kind="redirect", epoch=self.epoch, holder=self.holder,
                                reason="the holder is alive: ask it")
            if self.holder not in (None, req.recover_from, req.asker, self.me) and self.holder in alive:
                # Leadership has moved on since the asker's last claim (I
                # handed it to a live robot, perhaps in a recovery just now).
                return AskReply(kind="redirect", epoch=self.epoch, holder=self.holder,
                                reason=f"robot {self.holder} leads now")
            chain_alive = [r for r in self.chain if r in alive and r not in (self.me, req.asker)]
            if self.handed is None and not self.leading and (chain_alive or self.me != min(alive)):
                return AskReply(kind="redirect", epoch=self.epoch, holder=self.holder,
                                reason="I never led: nothing to resume from")
            return None
        if not self.leading:
            return AskReply(kind="redirect", epoch=self.epoch, holder=self.holder, reason="not the leader")
        return None

    def serve(self, req: AskRequest, alive: set[int], recovering: bool = False
              ) -> tuple[LeaderContext | None, AskReply | None, GlobalState | None]:
        """(context for the planner, None, merged state) or (None, refusal, None)."""
        refusal = self.check(req, alive, recovering)
        if refusal is not None:
            return None, refusal, None
        base = self.state if self.leading else self.handed
        state = merge_status(base or GlobalState(), req.status, self.goals)
        state = mark_alive(state, alive)
        ctx = leader_context(state, req, self.goals)
        if not ctx.asker_options:
            return None, AskReply(kind="error", reason="none of the options is a known room"), None
        return ctx, None, state

    def grant(self, req: AskRequest, ctx: LeaderContext, state: GlobalState, c: Coordination,
              now: float = 0.0) -> tuple[AskReply, list[Interrupt]]:
        """Hand leadership to the asker at a higher epoch, with S_g, and the
        interrupts for the others. This robot stops leading, and holds the
        grant as pending until the grantee's claim is seen (see `tick`)."""
        new_state = apply_coordination(state, ctx, c)
        epoch = epoch_for(req.asker, max(self.epoch, req.epoch_seen), self.team_size)
        chain = ([*self.chain, self.me] if self.me not in self.chain[-1:] else list(self.chain))[-CHAIN_MAX:]
        response = _for_asker(new_state, req.asker, c.response)
        interrupts = self._interrupts(new_state, c.others, epoch)
        self.handed = new_state
        self.leading = False
        self.state = None
        self.epoch = epoch
        self.holder = req.asker
        self.chain = chain
        self.granted = (epoch, req.asker, now)
        return AskReply(kind="grant", epoch=epoch, holder=req.asker, chain=chain, response=response,
                        state=new_state), interrupts

    def decide_as_leader(self, ctx: LeaderContext, state: GlobalState, c: Coordination
                         ) -> tuple[Response, list[Interrupt]]:
        """A decision that keeps the lead: the leader asking itself, or the
        fixed leader answering a member. The response is in the asker's own
        room ids; the interrupts are for the others."""
        new_state = apply_coordination(state, ctx, c)
        self.state = new_state
        return _for_asker(new_state, ctx.asker, c.response), self._interrupts(new_state, c.others, self.epoch)

    def own_context(self, req: AskRequest, alive: set[int]) -> tuple[LeaderContext | None, GlobalState | None]:
        state = merge_status(self.state or GlobalState(), req.status, self.goals)
        state = mark_alive(state, alive)
        ctx = leader_context(state, req, self.goals)
        return (ctx, state) if ctx.asker_options else (None, None)

    def _interrupts(self, state: GlobalState, directives: list[Directive], epoch: int) -> list[Interrupt]:
        out = []
        rooms = {r.id: r for r in state.rooms}
        for d in directives:
            if not d.interrupt:
                continue
            room = rooms.get(d.action) if d.action is not None else None
            out.append(Interrupt(epoch=epoch, by=self.me, robot=d.robot, room=d.action,
                                 local_room=to_local_room(state, d.robot, d.action),
                                 point=room.centroid if room else None, locks=list(d.locks), thoughts=d.thoughts))
        return out

    def on_interrupt(self, msg: Interrupt) -> bool:
        """Accept an interrupt for me that is not older than what I have seen."""
        if msg.robot != self.me or msg.epoch < self.epoch:
            return False
        return True


def _for_asker(state: GlobalState, asker: int, response: Response) -> Response:
    """The response in the asker's own room ids; a room it has no id for goes
    with its centroid."""
    local = to_local_room(state, asker, response.action)
    if local is not None:
        return msgspec.structs.replace(response, action=local, point=None)
    room = next((r for r in state.rooms if r.id == response.action), None)
    return msgspec.structs.replace(response, point=room.centroid if room is not None else None)
