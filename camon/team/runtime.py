"""A robot's team side over the bus: what the robot knows of its team (S_g as
last seen, finds, sightings, who is alive), the leader role (its queryable,
its claims and interrupts) and telemetry. How the team decides is its
organization's (`camon.team.organization`), chosen once; the robot's loop sees
only the `Team` interface; this module never touches the simulator.

Everything runs on the process's one asyncio loop: the robot's loop awaits
`decide`; the bus runs the handlers of `leader/ask/*` and `agent/<id>/ask/*`
as tasks; claims, interrupts, traffic, map patches and liveliness are handled
as they arrive, in order. The leadership state machine is only called
between awaits, so it needs no lock. Time comes from `clock`, every timing
rule is the state machine's (`Timing`, `Consultation`): this module only
moves messages.

Lockstep (the simulator's turns): `clock` counts rounds, the timing is
`Timing.lockstep()`; a robot decides only in its turn, and what its decision
makes others do (interrupts, the new leader's claim, traffic, map patches)
goes out before its turn ends: the same messages before each turn, every run.
"""

from __future__ import annotations

import logging
import time
from collections import Counter, deque
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from typing import Any, TypeVar

import msgspec

from camon.bus import Bus, BusStats, Handle, Presence, Sample, Subscription
from camon.planning import Decision, MemberContext, Planner, Proposal, Response, Turn
from camon.protocol import (
    AskReply,
    AskRequest,
    Finding,
    GlobalState,
    Interrupt,
    MalformedMessage,
    Organization,
    RobotRecord,
    RoomRecord,
    Score,
    Status,
    TeamKeys,
    Telemetry,
    decode,
    encode,
    lock_violations,
)
from camon.robot.agent import Agent
from camon.robot.team_link import Assignment
from camon.robot.traffic import Teammate
from camon.team.checks import House, ask_problem, state_problem
from camon.team.knowledge import TeamKnowledge
from camon.team.leadership import Leadership, Timing
from camon.team.mapshare import MapView, SharesMaps
from camon.team.merge import rooms_known_to, teammates
from camon.team.organization import organization_for
from camon.team.telemetry import TelemetryReporter
from camon.team.traffic import TrafficView

log = logging.getLogger("camon.runtime")
T = TypeVar("T")


@dataclass
class RuntimeStats:
    asks: int = 0
    ask_log: list[tuple[float, float, str]] = field(default_factory=list)
    fallbacks: Counter[str] = field(default_factory=Counter)
    handoffs: int = 0
    interrupts_sent: int = 0
    recoveries: int = 0
    claims: int = 0
    # Team messages refused, by reason ("malformed_<kind>" for one that does not decode).
    dropped: Counter[str] = field(default_factory=Counter)
    refutations: int = 0
    grants_taken_back: int = 0
    supersessions: int = 0
    foregone: int = 0  # decisions the leader could not have changed: not asked


class TeamRuntime(SharesMaps):
    """The `Team` of one robot process."""

    def __init__(self, bus: Bus, robot: int, goals: list[str], agents: int, organization: str = "camon",
                 planner: Planner | None = None, clock: Callable[[], float] = time.monotonic,
                 timing: Timing | None = None, lockstep: bool = False, wire_since: BusStats | None = None,
                 bounds: tuple[float, float, float, float] | None = None, episode: int | None = None):
        self.reporter = TelemetryReporter(wire_since)
        self.bus = bus
        self.me = robot
        self.goals = list(goals)
        self.agents = agents
        self.clock = clock
        self.lockstep = lockstep
        self.planner = planner or Planner(robot=robot)
        self.lead = Leadership(robot, goals, agents, timing or (Timing.lockstep() if lockstep else None))
        self.lead.house = House(tuple(goals), agents, bounds)
        self.lead.started_at = clock()
        self.stats = RuntimeStats()
        self._asks_served: dict[int, deque[float]] = {}  # asker -> when its last asks were taken in
        self.agent: Agent | None = None
        self.knowledge = TeamKnowledge(robot, goals, episode)  # finds and sightings, each on the word that proves it
        self._found = self.knowledge.found
        self.closed = False
        self._pending_interrupt: Interrupt | None = None
        self._watched: set[int] = set()
        self._subs: list[Subscription[Any]] = []
        self.traffic_view = TrafficView(bus, robot, lambda: self.lead.house, clock, 2.0 if lockstep else 1.0,
                                        self.drop, lossy=not lockstep)
        self.map_view = MapView(bus, robot, lambda: self.lead.house, self.drop, lossy=not lockstep)
        self._handles: list[Handle] = []
        # How this team decides: chosen here, once.
        self.organization = organization_for(organization, self)

    @property
    def state(self) -> GlobalState | None:
        """S_g as this robot last saw it (claims, answers, grants); held by
        the leadership with the S_g it leads with and hands over."""
        return self.lead.seen

    @state.setter
    def state(self, state: GlobalState | None) -> None:
        self.lead.seen = state

    @property
    def org(self) -> Organization:
        return self.organization.name

    def start(self) -> None:
        """Declare the team's keys and start listening (inside the loop)."""
        if not self.organization.on_the_bus:
            return
        bus = self.bus
        self.listen(bus.watch("alive/agent/*"), self._on_alive)
        self.listen(bus.subscribe(TeamKeys.SCORE, "score"), self._on_score)
        self.listen(bus.subscribe(TeamKeys.TRAFFIC, "traffic"), self.traffic_view.on_traffic)
        self.listen_maps()
        self._handles.append(bus.serve(TeamKeys.ask(self.me, "*"), self._serve_direct, "direct_ask"))
        self.organization.start()

    def listen(self, sub: Subscription[T], handler: Callable[[T], None]) -> None:
        def handle(item: T) -> None:
            try:
                handler(item)
            except Exception:  # one bad message must not stop the listening
                self.stats.dropped["handler_error"] += 1
                log.exception("handling %s failed", getattr(item, "key", item))

        self._subs.append(sub)
        sub.handle_with(handle)

    def attach(self, agent: Agent) -> None:
        self.agent = agent

    # ------------------------------------------------------------- Team

    def found(self) -> set[str]:
        return self._found

    def _round(self) -> int:
        return self.agent.step if self.agent is not None else -1

    def know_found(self, goals: Iterable[str], own: bool = False) -> None:
        """Goals found by the team, from whichever message told this robot
        first; a teammate's word only where the simulator's score agrees
        (`camon.team.knowledge`)."""
        self.knowledge.know_found(goals, self._round(), own=own,
                                  count=lambda reason: self.drop(reason, "a find the score does not show"))

    def _on_score(self, s: Sample) -> None:
        try:
            score = decode(s.payload, Score)
        except MalformedMessage as e:
            self.drop(f"{e.reason}_score", "a score on %s: %s", s.key, e)
            return
        self.knowledge.on_score(score, self._round())

    def sightings(self) -> dict[str, int]:
        """Goals a live teammate has seen and goes for: goal -> robot."""
        alive = self.alive()
        return {g: rid for g, (rid, _) in self.knowledge.sightings.items() if rid in alive and g not in self._found}

    def others(self) -> list[RobotRecord]:
        return teammates(self.state, self.me, self.sightings(), self.alive())

    def rooms(self) -> list[RoomRecord]:
        """The team's record of each room this robot knows, in its own ids:
        how much of it the team has seen, and what."""
        st = self.state
        if st is None:
            return []
        team = {r.id: r for r in st.rooms}
        out = []
        for key, gid in st.aliases.items():
            robot, _, local = key.partition(":")
            if robot == str(self.me) and gid in team:
                out.append(msgspec.structs.replace(team[gid], id=int(local)))
        return out

    def unknown_rooms(self) -> list[RoomRecord]:
        """The team's rooms this robot has no alias for, as S_g holds them."""
        st = self.state
        mine = rooms_known_to(st, self.me) if st is not None else set()
        return [r for r in st.rooms if r.id not in mine] if st is not None else []

    def report_found(self, agent: Agent, category: str) -> None:
        self.know_found([category], own=True)
        self._tell(Finding(robot=self.me, category=category, kind="found", round=agent.step))

    def report_sighting(self, agent: Agent, category: str, position: tuple[float, float] | None,
                        gave_up: bool = False) -> None:
        """This robot saw a remaining goal and goes for it (or gave up on it)."""
        self._tell(Finding(robot=self.me, category=category, kind="gave_up" if gave_up else "sighted",
                           round=agent.step, position=position))

    def _tell(self, finding: Finding) -> None:
        if self.organization.shares_findings and not self.closed:
            self.bus.put(TeamKeys.finding(self.me), self.knowledge.said(finding), "finding")

    def on_finding(self, s: Sample) -> None:
        try:
            f = decode(s.payload, Finding)
        except MalformedMessage as e:
            self.drop(f"{e.reason}_finding", "a finding on %s: %s", s.key, e)
            return
        if TeamKeys.sender(s.key) != f.robot:
            self.drop("finding_not_from_sender", "finding for robot %s on %s", f.robot, s.key)
            return
        if not 0 <= f.robot < self.agents or f.category not in self.goals:
            self.drop("finding_foreign", "finding of %s by robot %s", f.category, f.robot)
            return
        if f.robot == self.me:
            # Ours back from the bus, or another client's in our name: the
            # latter is answered with the truth, as a forged claim is.
            if s.payload in self.knowledge.told:
                return
            self.drop("finding_forged", "a finding of %s in this robot's name it never put", f.category)
            answer = self.knowledge.answer_to(s.payload, f, self._round())
            if answer is not None:
                self._tell(answer)
            return
        if not self.lead.house.inside(f.position):
            self.drop("finding_out_of_house", "finding of %s at %s", f.category, f.position)
            return
        k = self.knowledge
        if f.kind == "found":
            self.know_found([f.category])
        elif f.kind == "sighted":
            k.sighted(f.robot, f.category, f.position)  # type: ignore[arg-type]  # a Point, checked above
        elif f.kind == "gave_up":
            k.gave_up(f.robot, f.category)
        else:
            k.refuted(f.robot, f.category)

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

    def traffic(self) -> list[Teammate]:
        return self.traffic_view.teammates(self.alive())

    def tell_traffic(self, step: int, x: float, y: float, yaw: float, path: list[tuple[float, float]],
                     yielding: bool = False, goal: tuple[float, float] | None = None) -> None:
        if self.organization.on_the_bus and not self.closed:  # independent robots talk to nobody
            self.traffic_view.tell(step, x, y, yaw, path, yielding, goal)

    def alive(self) -> set[int]:
        """Live robots, as the liveliness watch knows them (no Zenoh call)."""
        return self._watched | {self.me}

    # ------------------------------------------------------------- bootstrap

    async def maybe_bootstrap(self) -> None:
        """The start of an episode, for an organization whose leader is
        elected (camon's bootstrap)."""
        await self.organization.bootstrap()

    # ------------------------------------------------------------- deciding

    async def decide(self, agent: Agent, ctx: MemberContext, proposal: Decision[Proposal]) -> Assignment:
        p = proposal.value
        if not self.organization.on_the_bus:
            return Assignment(p.action, list(p.locks), "self", p.thoughts)
        # The proposal is part of the conversation H_i, as the leader's answer is.
        agent.history.append(Turn(speaker=f"robot {self.me}", text=f"I propose room {p.action}, locking "
                                  f"{', '.join(p.locks) or 'nothing'}. {p.thoughts}".strip()))
        if self.organization.foregone(ctx):
            # Nothing for the leader to choose: its answer could only be the
            # proposal. Going ahead costs no message.
            self.stats.foregone += 1
            held = {g for r in self.others() for g in r.locks}
            a = Assignment(p.action, [g for g in p.locks if g not in self._found and g not in held], "self",
                           p.thoughts)
            agent.history.append(_turn(self.me, a))
            return a
        t0 = time.perf_counter()
        start = time.time()
        self.stats.asks += 1
        decided: Assignment | None
        try:
            decided, outcome = await self.organization.consult(ctx, p)
        except Exception:
            log.exception("decision failed")
            decided, outcome = None, "error"
        if decided is None:
            self.stats.fallbacks[outcome] += 1
            decided = Assignment(p.action, [g for g in p.locks if g not in self._found], "fallback", p.thoughts)
        self.stats.ask_log.append((start, (time.perf_counter() - t0) * 1000, outcome))
        agent.history.append(_turn(self.me, decided))
        return decided

    def assignment(self, response: Response, state: GlobalState | None) -> Assignment:
        house = self.lead.house
        if state is not None and (problem := state_problem(state, house)) is not None:
            self.drop(f"reply_{problem}", "an answer whose S_g is not believable: %s", problem)
            state = None
        point = response.point
        if not house.inside(point):
            self.drop("reply_out_of_house", "an answer that points at %s", point)
            point = None
        if state is not None:
            self.state = state
            self.know_found(state.found)
        return Assignment(response.action, [g for g in response.locks if g not in self._found and g in self.goals],
                          "leader", response.thoughts, point=point)  # type: ignore[arg-type]  # optional there too

    # ------------------------------------------------------------- listening

    def decode_ask(self, key: str, payload: bytes) -> AskRequest | AskReply:
        """The ask, or the error to answer with. The asker is the one the key
        names (under access control, the only one who may ask on it)."""
        try:
            req = decode(payload, AskRequest)
        except MalformedMessage as e:
            self.drop(f"{e.reason}_ask", "an ask on %s: %s", key, e)
            return AskReply(kind="error", reason=f"malformed request: {e}")
        if TeamKeys.sender(key) != req.asker:
            self.drop("ask_not_from_asker", "ask for robot %s on %s", req.asker, key)
            return AskReply(kind="error", reason=f"an ask on {key} must come from the robot it names")
        problem = ask_problem(req, self.lead.house)
        if problem is not None:
            self.drop(problem, "ask from robot %s", req.asker)
            return AskReply(kind="error", reason=f"an ask the team cannot take in: {problem}")
        recent = self._asks_served.setdefault(req.asker, deque(maxlen=self.lead.timing.ask_burst))
        now = self.clock()
        if len(recent) == recent.maxlen and now - recent[0] < 1.0:
            self.drop("ask_rate", "an ask from robot %s beyond %d in a unit of the clock", req.asker, recent.maxlen)
            return AskReply(kind="error", reason=f"more than {recent.maxlen} asks from robot {req.asker} at once")
        recent.append(now)
        shown = self.knowledge.score_found
        if shown is not None and not shown.issuperset(req.status.found):
            # S_g takes in no find the simulator's score does not show; the
            # rest of the ask stands.
            self.drop("ask_found_unconfirmed", "an ask from robot %s with finds %s the score does not show",
                      req.asker, sorted(set(req.status.found) - shown))
            req.status.found = sorted(set(req.status.found) & shown)
        return req

    async def _serve_direct(self, key: str, payload: bytes) -> tuple[bool, bytes | None]:
        req = self.decode_ask(key, payload)
        if isinstance(req, AskReply):
            return False, encode(req)
        return await self.organization.serve_direct(req)

    def on_interrupt(self, s: Sample) -> None:
        try:
            it = decode(s.payload, Interrupt)
        except MalformedMessage as e:
            self.drop(f"{e.reason}_interrupt", "an interrupt on %s: %s", s.key, e)
            return
        if TeamKeys.sender(s.key) != it.by:
            self.drop("interrupt_not_from_sender", "interrupt by robot %s on %s", it.by, s.key)
            return
        house = self.lead.house
        if not house.robot(it.by) or not house.inside(it.point) or not house.all_goals(it.locks):
            self.drop("interrupt_out_of_house", "interrupt by robot %s to %s", it.by, it.point)
            return
        if self.lead.on_interrupt(it):
            self._pending_interrupt = it  # applied by the robot's loop, between steps

    def answer_forgeries(self) -> None:
        """The refutations owed for findings forged in this robot's name."""
        for answer in self.knowledge.owed_answers(self._round()):
            self._tell(answer)

    def drop(self, reason: str, what: str, *args: object) -> None:
        self.stats.dropped[reason] += 1
        n = self.stats.dropped[reason]
        if n <= 3 or n % 100 == 0:  # logged, but a flood does not flood the log
            log.warning("dropped (%s, %d so far): " + what, reason, n, *args)

    def apply_pending(self, agent: Agent) -> None:
        self.answer_forgeries()
        self.organization.between_steps()
        it, self._pending_interrupt = self._pending_interrupt, None
        if it is None:
            return
        agent.assign(it.local_room, it.point, [g for g in it.locks if g not in self._found])
        agent.history.append(Turn(speaker="leader", text=f"Robot {self.me}: {it.thoughts or 'new target'}"))

    # ------------------------------------------------------------- telemetry

    def telemetry(self, agent: Agent, done: bool = False) -> Telemetry:
        return self.reporter.report(self, agent, done)

    def violations(self) -> tuple[int, int]:
        return lock_violations(self.state) if self.state is not None else (0, 0)

    def close(self) -> None:
        self.closed = True
        for sub in self._subs:
            sub.close()
        for h in self._handles:
            h.close()
        self.organization.close()


def _turn(me: int, a: Assignment) -> Turn:
    return Turn(speaker="leader" if a.source == "leader" else f"robot {me}",
                text=f"Robot {me} goes to room {a.room}, locks {', '.join(a.locks) or 'nothing'}.")
