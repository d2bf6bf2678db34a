"""Room search: segmenting the map into rooms, the panorama in a new room,
its description, and searching a target room's own frontiers."""

from __future__ import annotations

import logging
import math
from typing import TYPE_CHECKING

import numpy as np

from camon.planning import RoomRecord
from camon.planning.priors import prior
from camon.robot.describe import semantic_description
from camon.robot.motion import (
    midterm_goal,
    nearest_room_point,
)
from camon.robot.perception.rooms import Room
from camon.robot.state import AgentParts
from camon.robot.tuning import (
    DECISION_BACKOFF_STEPS,
    PANORAMA_RANGE_M,
    PANORAMA_TURNS,
    PANORAMA_UNKNOWN_CELLS,
    ROOM_DONE,
    ROOM_WORTH_MIN,
)

if TYPE_CHECKING:
    from camon.robot.agent import AgentObservation

log = logging.getLogger("camon.agent")


class RoomSearch:
    """Searching rooms: segmentation, the panorama, descriptions, a target
    room. A part of `Agent`, over the state it declares (`AgentParts`)."""

    def __init__(self, agent: AgentParts):
        self.agent = agent

    def _update_rooms(self) -> None:
        self.agent.rooms.update(self.agent.map)
        self.agent._labels = self.agent.rooms.labels(self.agent.map)
        self.agent._last_rooms = self.agent.step

    async def _describe_here(self, obs: AgentObservation) -> None:
        room = self._room_here()
        if room is None or room.id in self.agent.room_notes:
            return
        note, source = await (
            self.agent.describer.describe(obs.rgb, obs.semantic, list(room.categories), room.explored))
        if source != "semantic":
            self.agent.room_notes[room.id] = note

    def _room_type(self, room: Room) -> str:
        note = self.agent.room_notes.get(room.id)
        return note.room_type if note is not None and note.room_type != "unknown" else room.type

    def _room_here(self) -> Room | None:
        return self.agent.rooms.room_at(self.agent.map, self.agent.pose[0], self.agent.pose[1])

    def _new_room_here(self) -> bool:
        room = self._room_here()
        if room is None or room.id in self.agent.panorama_rooms:
            return False
        self.agent.panorama_rooms.add(room.id)
        # A room first entered gets a look around, unless mostly seen already.
        return room.explored < 0.7

    def _panorama_turns(self) -> list[str]:
        """The turns of a look around that see something new: a ray every
        30 degrees, out to the camera's range or the first obstacle, and the
        directions whose rays cross enough unknown floor; then the shorter
        way round that brings each of them into view (the view spans the
        ray ahead and one either side)."""
        x, y, yaw = self.agent.pose
        m = self.agent.map
        known = m.explored | m.obstacle
        rng = min(PANORAMA_RANGE_M, m.camera.depth_max)
        steps = np.arange(m.res, rng, m.res)
        need = []
        for s in range(PANORAMA_TURNS):
            a = yaw + s * 2 * math.pi / PANORAMA_TURNS
            r, c = m.world_to_cell(x + steps * math.cos(a), y + steps * math.sin(a))
            inside = (r >= 0) & (r < m.shape[0]) & (c >= 0) & (c < m.shape[1])
            r, c = r[inside], c[inside]
            hit = np.flatnonzero(m.obstacle[r, c])
            end = hit[0] if hit.size else r.size
            if int((~known[r[:end], c[:end]]).sum()) + (len(steps) - r.size) >= PANORAMA_UNKNOWN_CELLS:
                need.append(s)
        need = [s for s in need if s not in (0, 1, PANORAMA_TURNS - 1)]  # in view already
        if not need:
            return []
        left = max(s - 1 for s in need)
        right = max(PANORAMA_TURNS - s - 1 for s in need)
        return ["left"] * left if left <= right else ["right"] * right

    def _room_done(self, room: Room | None) -> bool:
        if room is None or room.id in self.agent.done_rooms or room.explored >= ROOM_DONE:
            return True
        return self._room_worthless(room)

    def _room_worthless(self, room: Room) -> bool:
        """Searched enough for what is still sought: each goal left is this
        unlikely in what is unseen of a room of its type (a bedroom seen half
        when only an oven is left). A room of unknown type, or with a goal
        left seen in it, is never."""
        kind = self._room_type(room)
        if kind == "unknown":
            return False
        left = [g for g in self.agent.goals if g not in self.agent.my_found and g not in self.agent.team.found()]
        if any(g in room.categories for g in left):
            return False
        return all(prior(g, kind) * (1.0 - room.explored) < ROOM_WORTH_MIN for g in left)

    async def _room_action(self) -> tuple[str, str] | None:
        rooms = self.agent.rooms.rooms
        target = rooms.get(self.agent.target_room) if self.agent.target_room is not None else None
        if target is None or self._room_done(target):
            if target is not None:
                self.agent.done_rooms.add(target.id)
            if self.agent.step < self.agent._no_decision_until:
                return None  # explore the frontiers for a while before asking again
            target = await self.agent.team_link._decide_room()
            if target is None:
                # Nothing to go for: asking again at once would ask every step.
                self.agent._no_decision_until = max(self.agent._no_decision_until,
                                                    self.agent.step + DECISION_BACKOFF_STEPS)
                return None
        here = self._room_here()
        x, y, yaw = self.agent.pose
        if here is not None and here.id == target.id:
            # Search the room itself: its own frontiers.
            act = self.agent.exploration._frontier_action(within=target.id)
            if act[0] == "noop":
                self.agent.done_rooms.add(target.id)
                self.agent.target_room = None
                return None
            return act[0], "explore_room"
        point = self._entry_point(target.id)
        if point is None:
            self.agent.done_rooms.add(target.id)
            self.agent.target_room = None
            return None
        mid = self.agent._midterm
        if (mid is None or self.agent.step - self.agent._midterm_since > 30 or math.dist(mid, (x, y)) < 0.4
                or self.agent._midterm_for != point):
            mid = midterm_goal(self.agent.topology.graph, x, y, point)
            self.agent._midterm, self.agent._midterm_since, self.agent._midterm_for = mid, self.agent.step, point
        grid = self.agent.exploration._grid([point])
        step = self.agent.exploration._go(grid, mid)
        if step.reached and mid != point:
            step = self.agent.exploration._go(grid, point)
        if not step.reachable or step.reached:
            if not step.reachable:
                if self.agent.exploration._coarse_failed():
                    return await self._room_action()
                self.agent.done_rooms.add(target.id)
                self.agent.target_room = None
                return None
            act = self.agent.exploration._frontier_action(within=target.id)
            return act if act[0] != "noop" else None
        return step.action, "goto_room"

    def _entry_point(self, room_id: int) -> tuple[float, float] | None:
        """Where to enter the target room: its waypoint nearest the robot,
        chosen once per target and kept while the room's map still holds it.
        (Chosen afresh every step, the nearest waypoint flips between two as
        the robot moves, and so does the way there: seed 27 at 6 robots, one
        robot paced a metre back and forth for 100 steps.)"""
        kept = self.agent._entry
        if kept is not None and kept[0] == room_id:
            r, c = self.agent.map.world_to_cell(*kept[1])
            lab = self.agent._labels
            if 0 <= r < lab.shape[0] and 0 <= c < lab.shape[1] and lab[int(r), int(c)] == room_id + 1:
                return kept[1]
        point = nearest_room_point(self.agent.topology.graph, self.agent._labels, room_id, self.agent.map,
                                   *self.agent.pose[:2])
        self.agent._entry = None if point is None else (room_id, point)
        return point

    def describe(self, room: Room) -> str:
        note = self.agent.room_notes.get(room.id)
        if note is not None and note.description:
            return note.description
        return semantic_description(None, room.categories, room.explored).description

    def room_records(self) -> list[RoomRecord]:
        return [RoomRecord(id=r.id, type=self._room_type(r), description=self.describe(r), explored=r.explored,
                           objects=list(r.categories), centroid=r.centroid,
                           explored_by=[self.agent.id] if r.id in self.agent.panorama_rooms else [])
                for r in self.agent.rooms.rooms.values()]
