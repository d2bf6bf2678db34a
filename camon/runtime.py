"""A robot's team side over the bus: the organizations (camon, fixed-leader,
broadcast, independent), the leader role and its queryable, interrupts,
claims and telemetry. The robot's loop (camon.agent) sees only the `Team`
interface; this module never touches the simulator.

Threads: the robot's loop calls `decide` (which may send requests and wait
for replies); the bus's server thread answers `leader`, `agent/<id>/ask` and
`agent/<id>/status` queries; subscriber threads deliver claims and
interrupts. One lock guards the leadership state machine.
"""

from __future__ import annotations

import asyncio
import logging
import threading
import time
from collections import Counter
from dataclasses import dataclass, field

from camon.agent import Agent, Assignment
from camon.bus import Bus
from camon.leadership import Leadership, lock_violations, merge_status
from camon.planning import Decision, MemberContext, Planner, Turn
from camon.protocol import (
    AskReply,
    AskRequest,
    Claim,
    GlobalState,
    Interrupt,
    MalformedMessage,
    Proposal,
    RobotRecord,
    RoomRecord,
    Status,
    TeamKeys,
    Telemetry,
    decode,
    encode,
)

log = logging.getLogger("camon.runtime")

ORGANIZATIONS = ("camon", "fixed-leader", "broadcast", "independent")
ASK_TIMEOUT_S = 1.5  # one get; a busy leader on a loaded machine still answers within it
DECIDE_DEADLINE_S = 4.0  # after this, the robot acts on its own proposal


@dataclass
class RuntimeStats:
    asks: int = 0
    ask_log: list[tuple[float, float, str]] = field(default_factory=list)
    fallbacks: Counter = field(default_factory=Counter)
    malformed: Counter = field(default_factory=Counter)
    refused: Counter = field(default_factory=Counter)
    handoffs: int = 0
    interrupts_sent: int = 0
    interrupts_applied: int = 0
    recoveries: int = 0
    claims: int = 0
    dropped: Counter = field(default_factory=Counter)  # team messages refused, by reason
    refutations: int = 0
    grants_taken_back: int = 0
    supersessions: int = 0


class TeamRuntime:
    """The `Team` of one robot process."""

    def __init__(self, bus: Bus, robot: int, goals: list[str], agents: int, organization: str = "camon",
                 planner: Planner | None = None):
        if organization not in ORGANIZATIONS:
            raise ValueError(f"unknown organization {organization!r}; expected one of {', '.join(ORGANIZATIONS)}")
        self.bus = bus
        self.me = robot
        self.goals = list(goals)
        self.agents = agents
        self.org = organization
        self.planner = planner or Planner(robot=robot)
        self.lead = Leadership(robot, goals, agents)
        self.lock = threading.RLock()
        self.stats = RuntimeStats()
        self.agent: Agent | None = None
        self._found: set[str] = set()
        self._state: GlobalState | None = None  # the last S_g seen (claims, grants)
        self._alive: set[int] = {robot}
        self._alive_at = 0.0
        self._leader_q = None
        self._loop = asyncio.new_event_loop()  # the server thread's, for the planner
        self._pending_interrupt: Interrupt | None = None
        self._reported = 0
        self._llm_reported = 0
        self._turns_reported = 0
        self._watched: set[int] = set()
        self._watch = None
        if organization == "independent":
            return
        self._watch = bus.watch_alive("alive/agent/*", self._on_alive)
        bus.serve(TeamKeys.status(robot, "*"), self._serve_status, "status")
        bus.serve(TeamKeys.ask(robot, "*"), self._serve_direct, "direct_ask")
        if organization == "camon":
            bus.subscribe(TeamKeys.CLAIMS, self._on_claim, "claim")
            bus.subscribe(TeamKeys.interrupt(robot, "*"), self._on_interrupt, "interrupt")
        if organization == "fixed-leader" and robot == 0:
            with self.lock:
                self.lead.lead_at(1, GlobalState())

    def attach(self, agent: Agent) -> None:
        self.agent = agent

    # ------------------------------------------------------------- Team

    def found(self) -> set[str]:
        return self._found

    def others(self) -> list[RobotRecord]:
        st = self._state
        if st is None:
            return []
        held: dict[int, list[str]] = {}
        for g, rid in st.locks:
            held.setdefault(rid, []).append(g)
        # Only locks and positions: room ids in S_g are the team's, not ours.
        return [RobotRecord(id=r.id, position=r.position, locks=sorted(held.get(r.id, [])), alive=r.alive)
                for r in st.robots if r.id != self.me]

    def rooms(self) -> list[RoomRecord]:
        return []

    def report_found(self, agent: Agent, category: str) -> None:
        self._found.add(category)

    def status(self) -> Status:
        a = self.agent
        if a is None:
            return Status(robot=self.me, record=RobotRecord(id=self.me), found=sorted(self._found))
        return Status(robot=self.me, record=a.record(), rooms=a.room_records(), found=sorted(self._found),
                      steps=a.step, max_steps=a.max_steps)

    # ------------------------------------------------------------- liveness

    def _on_alive(self, key: str, present: bool) -> None:  # Zenoh's thread
        try:
            rid = int(key.rsplit("/", 1)[1])
        except ValueError:
            rid = -1
        if not 0 <= rid < self.agents:
            # A token for no robot of this team (another client's) changes nothing.
            self.stats.dropped["alive_foreign"] += 1
            return
        if present:
            back = rid not in self._watched
            self._watched.add(rid)
            if back and rid != self.me and self.lead.leading:
                # A robot (re)joins: it may have missed the claims made while
                # its link was down, and may still think it leads at an older
                # epoch. Our claim tells it who leads now; the ballot order
                # makes whichever of us is behind step down.
                self.bus.later(self._reclaim)
        else:
            self._watched.discard(rid)

    def _reclaim(self) -> None:
        with self.lock:
            claim = self.lead.current_claim()
        if claim is None:
            return
        self.stats.claims += 1
        self.bus.publish(TeamKeys.claim(self.me), encode(claim), "claim")

    def alive(self, fresh: bool = False) -> set[int]:
        """Live robots: as the liveliness subscriber knows them (instantly,
        no Zenoh call), else by a liveliness query."""
        if self._watch is not None:
            return set(self._watched) | {self.me}
        if fresh or time.monotonic() - self._alive_at > 0.3:
            ids = set()
            for key in self.bus.alive("alive/agent/*", timeout=0.5):
                try:
                    rid = int(key.rsplit("/", 1)[1])
                except ValueError:
                    continue
                if 0 <= rid < self.agents:
                    ids.add(rid)
            self._alive = ids | {self.me}
            self._alive_at = time.monotonic()
        return set(self._alive)

    # ------------------------------------------------------------- bootstrap

    def maybe_bootstrap(self) -> None:
        """The lowest live robot collects everyone's first status and leads."""
        if self.org != "camon" or self.lead.epoch > 0:
            return
        alive = self.alive(fresh=True)
        if not self.lead.is_bootstrapper(alive):
            return
        statuses = [self.status()]
        for r in self.bus.request(TeamKeys.status("*", self.me), b"", "status_get", timeout=1.0):
            if r.ok:
                try:
                    st = decode(r.payload, Status)
                except MalformedMessage:
                    self.stats.malformed["status"] += 1
                    continue
                if st.robot != self.me:
                    statuses.append(st)
        with self.lock:
            claim = self.lead.bootstrap(statuses, alive)
        if claim is not None:
            log.info("robot %d leads at epoch 1 (bootstrap from %d statuses)", self.me, len(statuses))
            self._became_leader(claim)

    # ------------------------------------------------------------- deciding

    def decide(self, agent: Agent, ctx: MemberContext, proposal: Decision) -> Assignment:
        p: Proposal = proposal.value
        if self.org == "independent":
            return Assignment(p.action, list(p.locks), "self", p.thoughts)
        # The proposal is part of the conversation H_i, as the leader's answer is.
        agent.history.append(_turn_text(f"robot {self.me}", f"I propose room {p.action}, locking "
                                        f"{', '.join(p.locks) or 'nothing'}. {p.thoughts}".strip()))
        t0 = time.perf_counter()
        start = time.time()
        self.stats.asks += 1
        try:
            if self.org == "camon":
                a, outcome = self._decide_camon(ctx, p)
            elif self.org == "fixed-leader":
                a, outcome = self._decide_fixed(ctx, p)
            else:
                a, outcome = self._decide_broadcast(ctx, p)
        except Exception:
            log.exception("decision failed")
            a, outcome = None, "error"
        if a is None:
            self.stats.fallbacks[outcome] += 1
            a = Assignment(p.action, [g for g in p.locks if g not in self._found], "fallback", p.thoughts)
        self.stats.ask_log.append((start, (time.perf_counter() - t0) * 1000, outcome))
        agent.history.append(_turn(self.me, a))
        return a

    def _request(self, key: str, req: AskRequest, kind: str, to: int | None = None) -> list[AskReply]:
        out = []
        # A get to a robot whose token goes (SIGKILL, or a hung robot past its
        # lease) ends then, not at its timeout.
        abandon = (lambda: to not in self.alive()) if to is not None and self._watch is not None else None
        for r in self.bus.request(key, encode(req), kind, timeout=ASK_TIMEOUT_S, abandon=abandon):
            try:
                out.append(decode(r.payload, AskReply))
            except MalformedMessage:
                # Not a robot's answer: Zenoh's own error reply (a replier that
                # timed out: hung, not gone) or garbage. Either way no answer.
                self._drop("reply_not_an_answer" if not r.ok else "malformed_reply", "reply on %s", key)
        return out

    def _decide_camon(self, ctx: MemberContext, p: Proposal) -> tuple[Assignment | None, str]:
        deadline = time.monotonic() + DECIDE_DEADLINE_S
        status = self.status()
        outcome = "timeout"
        backoff = 0.001
        while time.monotonic() < deadline:
            self.tick()
            alive = self.alive()
            with self.lock:
                target, who = self.lead.next_target(alive)
                holder = self.lead.holder
                # No grace before a recovery: a grant the dead holder sent just
                # before dying may make someone else leader meanwhile, but at
                # an epoch of its own residue, so the two can never share one;
                # the newer claim wins when they meet.
                if self.lead.leading or target == "self":
                    if not self.lead.leading:
                        claim = self.lead.take_lead_alone(status)
                        self.stats.recoveries += 1
                        log.warning("robot %d leads alone at epoch %d (no earlier leader alive)", self.me,
                                    claim.epoch)
                        self._became_leader(claim)
                    return self._decide_self(ctx, p, status, alive), "self"
                req = self.lead.make_ask(p, status, ctx.options, recover_from=holder if target == "agent"
                                         else None)
            if target == "leader" and who is None:
                self.maybe_bootstrap()
                time.sleep(0.05)  # no leader claimed yet
                continue
            key = TeamKeys.leader_ask(self.me) if target == "leader" else TeamKeys.ask(who, self.me)
            replies = self._request(key, req, "ask" if target == "leader" else "recover_ask", to=who)
            if replies and target == "leader":
                with self.lock:
                    self.lead.on_answer()
            for reply in replies:
                if reply.kind == "grant":
                    with self.lock:
                        claim = self.lead.on_reply(reply)
                    if claim is None:
                        continue
                    if target == "agent":
                        self.stats.recoveries += 1
                    self._became_leader(claim)
                    return self._assignment(reply.response, reply.state), "leader" if target == "leader" \
                        else "recovered"
                if reply.kind == "redirect" and reply.holder is not None:
                    with self.lock:
                        self.lead.on_redirect(reply)
                    outcome = "redirected"
                elif reply.kind == "error":
                    self.stats.refused[reply.reason[:40]] += 1
                    return None, "refused"
            if not replies:
                # Nobody answered: leadership in transit (the new holder's
                # queryable is still on its way) while the holder's token is
                # there; otherwise next_target turns to the chain. A live holder
                # that stays silent for several asks is superseded.
                self.alive(fresh=True)
                outcome = "no_reply"
                if target == "leader":
                    with self.lock:
                        claim = self.lead.on_silence(time.monotonic(), status)
                    if claim is not None:
                        self.stats.supersessions += 1
                        log.warning("robot %d supersedes silent robot %s at epoch %d", self.me, holder, claim.epoch)
                        self._became_leader(claim)
                        return self._decide_self(ctx, p, status, self.alive()), "superseded"
            time.sleep(backoff)
            backoff = min(0.2, backoff * 2)
        return None, outcome

    def _decide_self(self, ctx: MemberContext, p: Proposal, status: Status, alive: set[int]) -> Assignment:
        """The leader asks itself: it decides and sends interrupts, keeps the lead."""
        req = self.lead.make_ask(p, status, ctx.options)
        lctx, state = self.lead.own_context(req, alive)
        if lctx is None:
            return Assignment(p.action, list(p.locks), "self", p.thoughts)
        c = self.planner.run(self.planner.coordinate(lctx), self._loop).value
        response, interrupts = self.lead.decide_as_leader(lctx, state, c)
        self._state = self.lead.state
        self._send_interrupts(interrupts)
        return self._assignment(response, self.lead.state)

    def _decide_fixed(self, ctx: MemberContext, p: Proposal) -> tuple[Assignment | None, str]:
        status = self.status()
        with self.lock:
            if self.me == 0:
                return self._decide_self(ctx, p, status, self.alive()), "self"
            req = self.lead.make_ask(p, status, ctx.options)
        for reply in self._request(TeamKeys.ask(0, self.me), req, "ask"):
            if reply.kind == "answer":
                self._state = reply.state
                return self._assignment(reply.response, reply.state), "leader"
            return None, "refused"
        return None, "no_leader"

    def _decide_broadcast(self, ctx: MemberContext, p: Proposal) -> tuple[Assignment | None, str]:
        """Everyone is asked, everyone answers with its state; the asker then
        decides as a leader would, over what it heard."""
        status = self.status()
        alive = self.alive()
        state = merge_status(GlobalState(), status, self.goals)
        req = self.lead.make_ask(p, status, ctx.options)
        for rid in sorted(alive - {self.me}):
            for reply in self._request(TeamKeys.ask(rid, self.me), req, "broadcast_ask"):
                if reply.kind == "status" and reply.status is not None:
                    state = merge_status(state, reply.status, self.goals)
        self._found |= set(state.found)
        scratch = Leadership(self.me, self.goals, self.agents)
        scratch._lead(1, state, [])
        lctx, st = scratch.own_context(req, alive)
        if lctx is None:
            return None, "no_rooms"
        c = self.planner.run(self.planner.coordinate(lctx), self._loop).value
        response, _ = scratch.decide_as_leader(lctx, st, c)
        self._state = scratch.state
        return self._assignment(response, scratch.state), "broadcast"

    def _assignment(self, response, state: GlobalState | None) -> Assignment:
        if state is not None:
            self._state = state
            self._found |= set(state.found)
        return Assignment(response.action, [g for g in response.locks if g not in self._found], "leader",
                          response.thoughts)

    # ------------------------------------------------------------- leading

    def _became_leader(self, claim: Claim) -> None:
        self._state = claim.state
        if claim.state is not None:
            self._found |= set(claim.state.found)
        self.stats.claims += 1
        # The claim and the `leader` queryable go out from the bus's thread:
        # the robot has its answer and moves on meanwhile (an ask that comes
        # in the gap finds no queryable and is retried, as during any
        # handoff). One thread for declaring and undeclaring keeps them in order.
        self.bus.later(lambda: self._announce(claim))

    def _announce(self, claim: Claim) -> None:
        self.bus.publish(TeamKeys.claim(self.me), encode(claim), "claim")
        with self.lock:
            leading = self.lead.leading and self.lead.epoch == claim.epoch
        if leading and self._leader_q is None:
            self._leader_q = self.bus.serve(TeamKeys.LEADER_ASKS, self._serve_leader, "leader_ask")

    def _step_down(self) -> None:
        if self._leader_q is not None:
            self.bus.undeclare(self._leader_q)
            self._leader_q = None

    def _serve_leader(self, key: str, payload: bytes) -> tuple[bool, bytes]:
        return self._serve_ask(key, payload, recovering=False)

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

    def _serve_direct(self, key: str, payload: bytes) -> tuple[bool, bytes]:
        req = self._decode_ask(key, payload)
        if isinstance(req, AskReply):
            return False, encode(req)
        if self.org == "broadcast":
            if req.asker not in self.alive() or req.asker == self.me:
                return False, encode(AskReply(kind="error", reason="not a live robot of this team"))
            if self.agent is not None:
                self._found |= set(req.status.found)
            return True, encode(AskReply(kind="status", status=self.status()))
        if self.org == "fixed-leader":
            return self._serve_fixed(req)
        return self._serve_ask(key, payload, recovering=True)

    def _serve_fixed(self, req: AskRequest) -> tuple[bool, bytes]:
        alive = self.alive()
        with self.lock:
            if not self.lead.leading:
                return False, encode(AskReply(kind="error", reason="not the fixed leader"))
            refusal = self.lead.check(req, alive)
            if refusal is not None:
                self.stats.refused[refusal.reason[:40]] += 1
                return False, encode(refusal)
            lctx, state = self.lead.own_context(req, alive)
            if lctx is None:
                return False, encode(AskReply(kind="error", reason="none of the options is a known room"))
            c = self.planner.run(self.planner.coordinate(lctx), self._loop).value
            # The fixed leader answers the asker only; it sends no interrupts.
            response, _ = self.lead.decide_as_leader(lctx, state, c)
            self._state = self.lead.state
        return True, encode(AskReply(kind="answer", epoch=self.lead.epoch, holder=self.me, response=response,
                                  state=self.lead.state))

    def _serve_ask(self, key: str, payload: bytes, recovering: bool) -> tuple[bool, bytes]:
        req = self._decode_ask(key, payload)
        if isinstance(req, AskReply):
            return False, encode(req)
        alive = self.alive(fresh=recovering)
        with self.lock:
            lctx, refusal, state = self.lead.serve(req, alive, recovering=recovering)
            if refusal is not None and refusal.kind == "redirect" and not recovering and self.lead.handing_over:
                # On the leader key while my grant is unconfirmed: the new
                # holder answers there; a redirect from me too would only
                # double the messages of every ask in the handoff.
                return True, None
            if refusal is not None:
                self.stats.refused[refusal.reason[:40]] += 1
                return refusal.kind != "error", encode(refusal)
            c = self.planner.run(self.planner.coordinate(lctx), self._loop).value
            reply, interrupts = self.lead.grant(req, lctx, state, c, recovering=recovering, now=time.monotonic())
            self.stats.handoffs += 1
            self._state = reply.state
        if recovering:
            log.warning("robot %d resumed the lead for robot %d after robot %s was lost (epoch %d)", self.me,
                        req.asker, req.recover_from, reply.epoch)

        def then() -> None:  # after the reply: the asker is not kept waiting for these
            # The `leader` queryable stays until the grantee's claim is seen
            # (it answers only the grantee meanwhile), so a lost reply cannot leave the team
            # without anyone answering.
            self._send_interrupts(interrupts)

        return True, encode(reply), then

    def _send_interrupts(self, interrupts: list[Interrupt]) -> None:
        for it in interrupts:
            self.stats.interrupts_sent += 1
            self.bus.publish(TeamKeys.interrupt(it.robot, self.me), encode(it), "interrupt")

    # ------------------------------------------------------------- listening

    def _serve_status(self, key: str, payload: bytes) -> tuple[bool, bytes]:
        return True, encode(self.status())

    def _on_claim(self, key: str, payload: bytes) -> None:
        try:
            claim = decode(payload, Claim)
        except MalformedMessage:
            self.stats.malformed["claim"] += 1
            return
        if TeamKeys.sender(key) != claim.holder:
            self._drop("claim_not_from_holder", "claim for robot %s on %s", claim.holder, key)
            return
        alive = self.alive()
        with self.lock:
            outcome = self.lead.on_claim(claim, alive, time.monotonic())
            if outcome in ("adopted", "stepped_down", "confirmed") and claim.state is not None \
                    and claim.epoch >= self.lead.epoch:
                self._state = claim.state
                self._found |= set(claim.state.found)
            refutation = self.lead.refute(claim, self.status()) if outcome == "refute" else None
        if outcome.startswith("dropped:"):
            self._drop(outcome.split(":", 1)[1], "claim for robot %s at epoch %s", claim.holder, claim.epoch)
        elif refutation is not None:
            self.stats.refutations += 1
            log.warning("robot %d refutes a claim in its name at epoch %d: it leads at epoch %d", self.me,
                        claim.epoch, refutation.epoch)
            self._became_leader(refutation)
        elif outcome in ("stepped_down", "confirmed"):
            if outcome == "stepped_down":
                log.warning("robot %d steps down: robot %d leads at epoch %d", self.me, claim.holder, claim.epoch)
            self.bus.later(self._step_down)

    def _drop(self, reason: str, what: str, *args) -> None:
        self.stats.dropped[reason] += 1
        n = self.stats.dropped[reason]
        if n <= 3 or n % 100 == 0:  # logged, but a flood does not flood the log
            log.warning("dropped (%s, %d so far): " + what, reason, n, *args)

    def tick(self) -> None:
        """Time-driven rules of the leadership: a grant never confirmed is taken back."""
        with self.lock:
            grantee = self.lead.granted[1] if self.lead.granted else None
            claim = self.lead.tick(time.monotonic())
        if claim is not None:
            self.stats.grants_taken_back += 1
            log.warning("robot %d takes back its grant to robot %s: no claim came (epoch %d)", self.me, grantee,
                        claim.epoch)
            self._became_leader(claim)

    def _on_interrupt(self, key: str, payload: bytes) -> None:
        try:
            it = decode(payload, Interrupt)
        except MalformedMessage:
            self.stats.malformed["interrupt"] += 1
            return
        if TeamKeys.sender(key) != it.by:
            self._drop("interrupt_not_from_sender", "interrupt by robot %s on %s", it.by, key)
            return
        with self.lock:
            ok = self.lead.on_interrupt(it)
        if ok:
            self._pending_interrupt = it  # applied by the robot's loop, between steps

    def apply_pending(self, agent: Agent) -> None:
        if self.org == "camon":
            self.tick()
        it, self._pending_interrupt = self._pending_interrupt, None
        if it is None:
            return
        self.stats.interrupts_applied += 1
        agent.assign(it.local_room, it.point, [g for g in it.locks if g not in self._found])
        agent.history.append(_turn_text("leader", f"Robot {self.me}: {it.thoughts or 'new target'}"))

    # ------------------------------------------------------------- telemetry

    def telemetry(self, agent: Agent, done: bool = False) -> Telemetry:
        st = self.bus.stats
        new = self.stats.ask_log[self._reported:]
        self._reported = len(self.stats.ask_log)
        llm = self.planner.stats.latencies_ms[self._llm_reported:]
        self._llm_reported += len(llm)
        turns = [(t.speaker, t.text) for t in agent.history[self._turns_reported:]]
        self._turns_reported = len(agent.history)
        with self.lock:
            holder, epoch, leading = self.lead.holder, self.lead.epoch, self.lead.leading
        return Telemetry(robot=self.me, t=time.time(), step=agent.step, x=agent.pose[0], y=agent.pose[1],
                         organization=self.org, holder=holder, epoch=epoch, leading=leading,
                         locks=list(agent.locks), found=sorted(self._found | agent.my_found),
                         target=agent.target_room, asks=self.stats.asks, asks_new=new,
                         fallbacks=dict(self.stats.fallbacks), sent=dict(st.sent), sent_bytes=dict(st.sent_bytes),
                         received=dict(st.received), received_bytes=dict(st.received_bytes), done=done,
                         llm_ms_new=[round(x, 3) for x in llm], turns_new=turns, handoffs=self.stats.handoffs,
                         recoveries=self.stats.recoveries, interrupts_sent=self.stats.interrupts_sent,
                         supersessions=self.stats.supersessions, refutations=self.stats.refutations,
                         grants_taken_back=self.stats.grants_taken_back,
                         dropped=dict(self.stats.dropped)
                         | {f"malformed_{k}": n for k, n in self.stats.malformed.items()})

    def violations(self) -> tuple[int, int]:
        return lock_violations(self._state) if self._state is not None else (0, 0)

    def close(self) -> None:
        self._loop.close()


def _turn(me: int, a: Assignment) -> Turn:
    return Turn(speaker="leader" if a.source == "leader" else f"robot {me}",
                text=f"Robot {me} goes to room {a.room}, locks {', '.join(a.locks) or 'nothing'}.")


def _turn_text(speaker: str, text: str) -> Turn:
    return Turn(speaker=speaker, text=text)
