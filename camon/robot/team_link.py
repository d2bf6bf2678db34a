"""The team link: the robot's options and state for its proposal, the
decision its team turns it into, and the leader's interrupts."""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Protocol, cast

from camon.planning import Decision, MemberContext, Option, Progress, Proposal, RobotRecord, RoomRecord
from camon.robot.motion import (
    distance_field,
    nearest_room_point,
)
from camon.robot.perception.rooms import Room
from camon.robot.perception.sharing import HeardMap
from camon.robot.state import AgentParts
from camon.robot.tuning import POINT_STEPS

if TYPE_CHECKING:
    from camon.robot.agent import Agent
    from camon.robot.traffic import Teammate

log = logging.getLogger("camon.agent")


@dataclass
class Assignment:
    """What the team made of a proposal."""

    room: int | None
    locks: list[str]
    source: str = "self"  # self, leader, fallback
    thoughts: str = ""
    point: tuple[float, float] | None = None  # a room only teammates know: go there first


class Team(Protocol):
    """What a robot needs from its team."""

    def found(self) -> set[str]:
        """Goals found by anyone in the team."""

    def others(self) -> list[RobotRecord]:
        """The other robots as last known (positions, targets, locks)."""

    def rooms(self) -> list[RoomRecord]:
        """Rooms described by the others."""

    def unknown_rooms(self) -> list[RoomRecord]:
        """Rooms in the team's state that this robot has no id for (team
        ids; their centroids say where they are)."""

    async def decide(self, agent: Agent, ctx: MemberContext, proposal: Decision) -> Assignment:
        """Turn this robot's proposal into an assignment."""

    def report_found(self, agent: Agent, category: str) -> None: ...

    def report_sighting(self, agent: Agent, category: str, position: tuple[float, float] | None,
                        gave_up: bool = False) -> None:
        """This robot goes for a goal it saw (or gave up on it)."""

    def sightings(self) -> dict[str, int]:
        """Goals teammates saw and go for: goal -> robot."""

    def traffic(self) -> list[Teammate]:
        """Live teammates' latest poses and next steps, as their traffic said."""

    def tell_traffic(self, step: int, x: float, y: float, yaw: float, path: list[tuple[float, float]],
                     yielding: bool = False, goal: tuple[float, float] | None = None) -> None:
        """Say where this robot is and stands next (before its action goes), whether it makes way, and
        where it is heading."""

    def map_patches(self) -> list[HeardMap]:
        """Teammates' map patches (and refutations) heard since the last call."""

    def tell_map(self, step: int, row: int, col: int, rows: int, cols: int, cells: bytes) -> None:
        """Say what this robot's map newly holds (camon.robot.perception.sharing)."""

    def forged_maps(self) -> list[tuple[int, int, int, int]]:
        """Windows (row, col, rows, cols) of map patches forged in this robot's name, to refute."""

    def refute_map(self, step: int, row: int, col: int, rows: int, cols: int, cells: bytes) -> None:
        """Answer a forgery in this robot's name with its own cells in that window."""


class IndependentTeam:
    """No communication: a robot decides alone with its planner."""

    def __init__(self):
        self._found: set[str] = set()

    def found(self) -> set[str]:
        return self._found

    def others(self) -> list[RobotRecord]:
        return []

    def rooms(self) -> list[RoomRecord]:
        return []

    def unknown_rooms(self) -> list[RoomRecord]:
        return []

    async def decide(self, agent: Agent, ctx: MemberContext, proposal: Decision) -> Assignment:
        p: Proposal = proposal.value
        return Assignment(p.action, list(p.locks), "self", p.thoughts)

    def report_found(self, agent: Agent, category: str) -> None:
        self._found.add(category)

    def report_sighting(self, agent: Agent, category: str, position: tuple[float, float] | None,
                        gave_up: bool = False) -> None:
        pass

    def sightings(self) -> dict[str, int]:
        return {}

    def traffic(self) -> list[Teammate]:
        return []  # no messages: teammates are only what the robot sees

    def tell_traffic(self, step: int, x: float, y: float, yaw: float, path: list[tuple[float, float]],
                     yielding: bool = False, goal: tuple[float, float] | None = None) -> None:
        pass

    def map_patches(self) -> list[HeardMap]:
        return []  # no messages: its map is what it saw

    def tell_map(self, step: int, row: int, col: int, rows: int, cols: int, cells: bytes) -> None:
        pass

    def forged_maps(self) -> list[tuple[int, int, int, int]]:
        return []

    def refute_map(self, step: int, row: int, col: int, rows: int, cols: int, cells: bytes) -> None:
        pass


class TeamLink:
    """The link to the team: options, proposals, decisions, interrupts. A part of `Agent`, over the state it declares
    (`AgentParts`)."""

    def __init__(self, agent: AgentParts):
        self.agent = agent

    def options(self) -> list[Option]:
        """A_i: the rooms not yet searched, with geodesic distances."""
        x, y, _ = self.agent.pose
        grid = self.agent.exploration._grid()
        dist = distance_field(grid.traversable, self.agent.exploration._here(grid), grid.res)
        out = []
        for room in self.agent.rooms.rooms.values():
            if self.agent.room_search._room_done(room):
                continue
            point = nearest_room_point(self.agent.topology.graph, self.agent._labels, room.id, self.agent.map, x, y)
            if point is None:
                continue
            pr, pc = grid.cell(*point)
            d = float(dist[pr, pc]) if grid.inside(pr, pc) else math.inf
            if not math.isfinite(d):
                d = 2.0 * math.dist(point, (x, y))  # through unknown space, roughly
            search = self.agent.room_search
            out.append(Option(room=room.id, type=search._room_type(room), description=search.describe(room),
                              distance=round(d, 2)))
        return sorted(out, key=lambda o: o.distance)

    def record(self) -> RobotRecord:
        here = self.agent.room_search._room_here()
        return RobotRecord(id=self.agent.id, position=(round(self.agent.pose[0], 3), round(self.agent.pose[1], 3)),
                           room=here.id if here else None, target=self.agent.target_room, locks=list(self.agent.locks))

    def member_context(self, options: list[Option]) -> MemberContext:
        found = sorted(self.agent.my_found | self.agent.team.found())
        here = self.agent.room_search._room_here()
        return MemberContext(agent=self.agent.id, goals=self.agent.goals,
                             progress=Progress(found=found, steps=self.agent.step, max_steps=self.agent.max_steps),
                             rooms=self._rooms_with_team(), robots=[self.record(), *self.agent.team.others()],
                             options=options, history=self.agent.history[-6:],
                             current_room=here.id if here else None)

    def _rooms_with_team(self) -> list[RoomRecord]:
        """S_i: this robot's rooms with what the team knows of them (the
        larger explored share, every object seen)."""
        team = {r.id: r for r in self.agent.team.rooms()}
        out = []
        for r in self.agent.room_search.room_records():
            t = team.get(r.id)
            if t is not None:
                r = RoomRecord(id=r.id, type=r.type, description=r.description,
                               explored=round(max(r.explored, t.explored), 3),
                               objects=sorted(set(r.objects) | set(t.objects)), centroid=r.centroid,
                               explored_by=sorted(set(r.explored_by) | set(t.explored_by)))
            out.append(r)
        return out

    async def _decide_room(self) -> Room | None:
        options = self.options()
        if not options:
            self.agent.target_room = None
            return None
        ctx = self.member_context(options)
        proposal = await self.agent.planner.propose(ctx)
        assignment = await self.agent.team.decide(cast("Agent", self.agent), ctx, proposal)
        self.agent.stats.decisions += 1
        room = assignment.room
        offered = {o.room for o in options}
        if room not in offered and assignment.point is not None:
            # A room only teammates have seen: walk to it and map it, then ask again.
            self.agent.target_room = None
            self.agent.locks = list(assignment.locks)
            self.agent._frontier, self.agent._frontier_since = assignment.point, self.agent.step
            self.agent._no_decision_until = self.agent.step + POINT_STEPS
            return None
        if room not in offered:
            # A room this robot has searched, cannot reach, or does not know
            # (a team id without a local alias): it would drop it at once and
            # ask again. It follows its own proposal instead, and counts it.
            self.agent.stats.unusable_assignments += 1
            own = proposal.value.action
            room = own if own in offered else None
        self.agent.target_room = room
        self.agent.locks = list(assignment.locks)
        log.debug("robot %d: room %s, locks %s (%s)", self.agent.id, assignment.room, assignment.locks,
                  assignment.source)
        return self.agent.rooms.rooms.get(room) if room is not None else None

    def assign(self, room: int | None, point: tuple[float, float] | None, locks: list[str]) -> None:
        """An interrupt from the leader: a new target (the robot's own room
        id, or a point it has not mapped as a room yet) and new locks."""
        if room is None and point is not None:
            here = self.agent.rooms.room_at(self.agent.map, *point)
            room = here.id if here is not None else None
        known = self.agent.rooms.rooms.get(room) if room is not None else None
        if known is not None and self.agent.room_search._room_done(known):
            # Searched already, by this robot's own map: following it would
            # drop it at once and ask again, and the leader would answer with
            # more interrupts. Kept to its target; counted.
            self.agent.stats.ignored_interrupts += 1
            return
        self.agent.target_room = room
        self.agent.locks = list(locks)
        self.agent._midterm = None
        if room is None and point is not None:
            self.agent._frontier, self.agent._frontier_since = point, self.agent.step
