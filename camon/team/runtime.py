"""A robot's team side over the bus: the organizations (camon, fixed-leader,
broadcast, independent), the leader role and its queryable, interrupts,
claims and telemetry. The robot's loop (camon.robot.agent) sees only the `Team`
interface; this module never touches the simulator.

Everything runs on the process's one asyncio loop: the robot's loop awaits
`decide`; the bus runs the handlers of `leader/ask/*`, `agent/<id>/ask/*` and
`agent/<id>/status/*` as tasks; claims, interrupts and teammates' liveliness
are handled as they arrive, in their order of arrival. The leadership state
machine is only ever called between awaits, so it needs no lock. Time comes
from `clock` and every timing rule is the state machine's (`Timing`,
`Consultation`): this module only moves messages.

Lockstep (the simulator's turns): `clock` counts rounds and the timing is
`Timing.lockstep()`; a robot decides only in its turn, and what its decision
makes others do (interrupts, the new leader's claim) goes out before its
turn ends, so each robot sees the same messages before its next turn on
every run.
"""

from __future__ import annotations

import asyncio
import logging
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field

from camon.bus import Bus, BusStats, Presence, Sample, Subscription
from camon.planning import Planner, Turn
from camon.protocol import (
    GlobalState,
    Interrupt,
    MalformedMessage,
    Organization,
    RobotRecord,
    RoomRecord,
    Status,
    TeamKeys,
    Telemetry,
    decode,
    encode,
    lock_violations,
)
from camon.robot.agent import Agent
from camon.robot.team_link import Assignment
from camon.team.baselines import Baselines
from camon.team.consult import Consultations
from camon.team.leadership import Leadership, Timing

log = logging.getLogger("camon.runtime")
BOOTSTRAP_WAIT_S = 30.0  # lockstep: how long the bootstrap waits for every robot's token
BOOTSTRAP_TRIES = 3  # lockstep: status requests until every live robot answered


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


class TeamRuntime(Consultations, Baselines):
    """The `Team` of one robot process."""

    def __init__(self, bus: Bus, robot: int, goals: list[str], agents: int, organization: str = "camon",
                 planner: Planner | None = None, clock: Callable[[], float] = time.monotonic,
                 timing: Timing | None = None, lockstep: bool = False, wire_since: BusStats | None = None):
        self.org = Organization.parse(organization)
        # The bus's counts at the start of this episode: telemetry reports the
        # episode's own traffic, in a robot that serves episode after episode.
        self._wire_since = wire_since
        self.bus = bus
        self.me = robot
        self.goals = list(goals)
        self.agents = agents
        self.clock = clock
        self.lockstep = lockstep
        self.planner = planner or Planner(robot=robot)
        self.lead = Leadership(robot, goals, agents, timing or (Timing.lockstep() if lockstep else None))
        self.stats = RuntimeStats()
        self.agent: Agent | None = None
        self._found: set[str] = set()
        self._state: GlobalState | None = None  # the last S_g seen (claims, grants)
        self._leader_q = None
        self._closed = False
        self._pending_interrupt: Interrupt | None = None
        self._reported = 0
        self._llm_reported = 0
        self._turns_reported = 0
        self._watched: set[int] = set()
        self._subs: list[Subscription] = []
        self._handles: list = []
        if self.org == Organization.FIXED_LEADER and robot == 0:
            self.lead.lead_at(1, GlobalState())

    def start(self) -> None:
        """Declare the team's keys and start listening (inside the loop)."""
        if self.org == Organization.INDEPENDENT:
            return
        bus = self.bus
        self._listen(bus.watch("alive/agent/*"), self._on_alive)
        self._handles += [bus.serve(TeamKeys.status(self.me, "*"), self._serve_status, "status"),
                          bus.serve(TeamKeys.ask(self.me, "*"), self._serve_direct, "direct_ask")]
        if self.org == Organization.CAMON:
            self._listen(bus.subscribe(TeamKeys.CLAIMS, "claim"), self._on_claim)
            self._listen(bus.subscribe(TeamKeys.interrupt(self.me, "*"), "interrupt"), self._on_interrupt)

    def _listen(self, sub: Subscription, handler: Callable) -> None:
        def handle(item) -> None:
            try:
                handler(item)
            except Exception:  # one bad message must not stop the listening
                self.stats.dropped["handler_error"] += 1
                log.exception("handling %s failed", item[0])

        self._subs.append(sub)
        sub.handle_with(handle)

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

    def _on_alive(self, p: Presence) -> None:
        rid = TeamKeys.sender(p.key)
        if rid is None or not 0 <= rid < self.agents:
            # A token for no robot of this team (another client's) changes nothing.
            self.stats.dropped["alive_foreign"] += 1
            return
        if p.present:
            back = rid not in self._watched
            self._watched.add(rid)
            if back and rid != self.me and self.lead.leading:
                # A robot (re)joins: it may have missed the claims made while
                # its link was down, and may still think it leads at an older
                # epoch. Our claim tells it who leads now; the ballot order
                # makes whichever of us is behind step down.
                claim = self.lead.current_claim()
                if claim is not None:
                    self.stats.claims += 1
                    self.bus.put(TeamKeys.claim(self.me), encode(claim), "claim")
        else:
            self._watched.discard(rid)

    def alive(self) -> set[int]:
        """Live robots, as the liveliness watch knows them (no Zenoh call)."""
        return self._watched | {self.me}

    # ------------------------------------------------------------- bootstrap

    async def maybe_bootstrap(self) -> None:
        """The lowest live robot collects everyone's first status and leads."""
        if self.org != Organization.CAMON or self.lead.epoch > 0:
            return
        alive = self.alive()
        if not self.lead.is_bootstrapper(alive):
            return
        if self.lockstep:
            # From every robot of the team, or the first S_g would depend on
            # who was up in time. A robot missing for this long is not coming.
            loop = asyncio.get_running_loop()
            until = loop.time() + BOOTSTRAP_WAIT_S
            while len(self.alive()) < self.agents and loop.time() < until:
                await asyncio.sleep(0.05)
        statuses = await self._statuses()
        for _ in range(BOOTSTRAP_TRIES - 1):
            if not self.lockstep or {s.robot for s in statuses} >= self.alive():
                break
            statuses = await self._statuses()
        claim = self.lead.bootstrap(statuses, self.alive())
        if claim is not None:
            log.info("robot %d leads at epoch %d (bootstrap from %d statuses)", self.me, claim.epoch, len(statuses))
            self._became_leader(claim)

    async def _statuses(self) -> list[Status]:
        """This robot's status and every teammate's that answers."""
        statuses = [self.status()]
        # In lockstep as long as an ask may take: a reply late on a loaded
        # machine must not change the first S_g (the get ends as soon as
        # every robot has answered).
        timeout = self.lead.timing.ask_timeout_s if self.lockstep else 1.0
        for r in await self.bus.request(TeamKeys.status("*", self.me), b"", "status_get", timeout=timeout):
            if r.ok:
                try:
                    st = decode(r.payload, Status)
                except MalformedMessage:
                    self.stats.malformed["status"] += 1
                    continue
                if st.robot != self.me and st.robot not in {s.robot for s in statuses}:
                    statuses.append(st)
        return statuses

    # ------------------------------------------------------------- deciding

    async def decide(self, agent: Agent, ctx, proposal) -> Assignment:
        p = proposal.value
        if self.org == Organization.INDEPENDENT:
            return Assignment(p.action, list(p.locks), "self", p.thoughts)
        # The proposal is part of the conversation H_i, as the leader's answer is.
        agent.history.append(Turn(speaker=f"robot {self.me}", text=f"I propose room {p.action}, locking "
                                  f"{', '.join(p.locks) or 'nothing'}. {p.thoughts}".strip()))
        t0 = time.perf_counter()
        start = time.time()
        self.stats.asks += 1
        try:
            if self.org == Organization.CAMON:
                a, outcome = await self._decide_camon(ctx, p)
            elif self.org == Organization.FIXED_LEADER:
                a, outcome = await self._decide_fixed(ctx, p)
            else:
                a, outcome = await self._decide_broadcast(ctx, p)
        except Exception:
            log.exception("decision failed")
            a, outcome = None, "error"
        if a is None:
            self.stats.fallbacks[outcome] += 1
            a = Assignment(p.action, [g for g in p.locks if g not in self._found], "fallback", p.thoughts)
        self.stats.ask_log.append((start, (time.perf_counter() - t0) * 1000, outcome))
        agent.history.append(_turn(self.me, a))
        return a

    def _assignment(self, response, state: GlobalState | None) -> Assignment:
        if state is not None:
            self._state = state
            self._found |= set(state.found)
        return Assignment(response.action, [g for g in response.locks if g not in self._found], "leader",
                          response.thoughts)

    # ------------------------------------------------------------- listening

    async def _serve_status(self, key: str, payload: bytes) -> tuple[bool, bytes]:
        return True, encode(self.status())

    def _on_interrupt(self, s: Sample) -> None:
        try:
            it = decode(s.payload, Interrupt)
        except MalformedMessage:
            self.stats.malformed["interrupt"] += 1
            return
        if TeamKeys.sender(s.key) != it.by:
            self._drop("interrupt_not_from_sender", "interrupt by robot %s on %s", it.by, s.key)
            return
        if self.lead.on_interrupt(it):
            self._pending_interrupt = it  # applied by the robot's loop, between steps

    def _drop(self, reason: str, what: str, *args) -> None:
        self.stats.dropped[reason] += 1
        n = self.stats.dropped[reason]
        if n <= 3 or n % 100 == 0:  # logged, but a flood does not flood the log
            log.warning("dropped (%s, %d so far): " + what, reason, n, *args)

    def apply_pending(self, agent: Agent) -> None:
        if self.org == Organization.CAMON:
            self.tick()
        it, self._pending_interrupt = self._pending_interrupt, None
        if it is None:
            return
        self.stats.interrupts_applied += 1
        agent.assign(it.local_room, it.point, [g for g in it.locks if g not in self._found])
        agent.history.append(Turn(speaker="leader", text=f"Robot {self.me}: {it.thoughts or 'new target'}"))

    # ------------------------------------------------------------- telemetry

    def telemetry(self, agent: Agent, done: bool = False) -> Telemetry:
        st = self.bus.stats if self._wire_since is None else self.bus.stats.since(self._wire_since)
        new = self.stats.ask_log[self._reported:]
        self._reported = len(self.stats.ask_log)
        llm = self.planner.stats.latencies_ms[self._llm_reported:]
        self._llm_reported += len(llm)
        turns = [(t.speaker, t.text) for t in agent.history[self._turns_reported:]]
        self._turns_reported = len(agent.history)
        s = self.stats
        return Telemetry(robot=self.me, t=time.time(), step=agent.step, x=agent.pose[0], y=agent.pose[1],
                         organization=self.org.value, holder=self.lead.holder, epoch=self.lead.epoch,
                         leading=self.lead.leading, locks=list(agent.locks),
                         found=sorted(self._found | agent.my_found), target=agent.target_room, asks=s.asks,
                         asks_new=new, fallbacks=dict(s.fallbacks), sent=dict(st.sent),
                         sent_bytes=dict(st.sent_bytes), received=dict(st.received),
                         received_bytes=dict(st.received_bytes), done=done, llm_ms_new=[round(x, 3) for x in llm],
                         turns_new=turns, handoffs=s.handoffs, recoveries=s.recoveries,
                         interrupts_sent=s.interrupts_sent, supersessions=s.supersessions,
                         refutations=s.refutations, grants_taken_back=s.grants_taken_back,
                         dropped=dict(s.dropped) | {f"malformed_{k}": n for k, n in s.malformed.items()})

    def violations(self) -> tuple[int, int]:
        return lock_violations(self._state) if self._state is not None else (0, 0)

    def close(self) -> None:
        self._closed = True
        for sub in self._subs:
            sub.close()
        for h in self._handles:
            h.close()
        self._step_down()


def _turn(me: int, a: Assignment) -> Turn:
    return Turn(speaker="leader" if a.source == "leader" else f"robot {me}",
                text=f"Robot {me} goes to room {a.room}, locks {', '.join(a.locks) or 'nothing'}.")
