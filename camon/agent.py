"""One robot's loop (DESIGN section 3): observe, map, topology, rooms, act in
the room, decide, move.

The loop never imports zenoh: it sees observations and answers actions, and
talks to its team through the narrow `Team` interface, so it runs in-process
over the simulator's Python API (here, with `IndependentTeam`) and over Zenoh
in the distributed runtime. Decisions come from a `Planner` (proposal), and
the team turns a proposal into an assignment (alone: as proposed; with a
leader: as the leader says).
"""

from __future__ import annotations

import asyncio
import logging
import math
import time
from collections import deque
from dataclasses import dataclass, field
from typing import Protocol

import cv2
import numpy as np

from camon.describe import Describer, RoomDescription, semantic_description
from camon.motion import (
    PlanGrid,
    Step,
    StuckDetector,
    build_grid,
    cost_field,
    distance_field,
    escape_plan,
    frontier_targets,
    midterm_goal,
    nearest_room_point,
    next_action,
    turn_towards,
)
from camon.perception.mapping import CameraModel, SemanticMap
from camon.perception.rooms import Room, RoomSegmenter
from camon.perception.topology import Topology
from camon.planning import Decision, MemberContext, Option, Planner, Progress, Proposal, RobotRecord, RoomRecord

log = logging.getLogger("camon.agent")

REACH_M = 0.95  # call `found` this near to the mapped surface (the simulator allows 1 m to the footprint)
VISIBLE_PX = 20
ROOM_DONE = 0.9
ROOMS_EVERY = 10  # steps between room segmentations
DECISION_BACKOFF_STEPS = 8  # after a decision with nothing to go for, explore this long before the next
PANORAMA_TURNS = 12


@dataclass
class AgentObservation:
    step: int
    x: float
    y: float
    yaw: float
    rgb: np.ndarray | None
    depth: np.ndarray
    semantic: np.ndarray
    instance: np.ndarray
    collided: bool = False
    found: bool | None = None
    found_category: str | None = None
    done: bool = False

    @classmethod
    def from_world(cls, o) -> AgentObservation:
        f = o.found
        return cls(o.step, o.pose.x, o.pose.y, o.pose.yaw, o.rgb, o.depth, o.semantic, o.instance, o.collided,
                   None if f is None else f.success, None if f is None else f.category, o.done)

    @classmethod
    def from_wire(cls, o) -> AgentObservation:
        rgb, depth, sem, inst = o.arrays()
        return cls(o.step, o.x, o.y, o.yaw, rgb, depth, sem, inst, o.collided, o.found, o.found_category, o.done)


@dataclass
class Assignment:
    """What the team made of a proposal."""

    room: int | None
    locks: list[str]
    source: str = "self"  # self, leader, fallback
    thoughts: str = ""


class Team(Protocol):
    """What a robot needs from its team."""

    def found(self) -> set[str]:
        """Goals found by anyone in the team."""

    def others(self) -> list[RobotRecord]:
        """The other robots as last known (positions, targets, locks)."""

    def rooms(self) -> list[RoomRecord]:
        """Rooms described by the others."""

    def decide(self, agent: Agent, ctx: MemberContext, proposal: Decision) -> Assignment:
        """Turn this robot's proposal into an assignment."""

    def report_found(self, agent: Agent, category: str) -> None: ...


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

    def decide(self, agent: Agent, ctx: MemberContext, proposal: Decision) -> Assignment:
        p: Proposal = proposal.value
        return Assignment(p.action, list(p.locks), "self", p.thoughts)

    def report_found(self, agent: Agent, category: str) -> None:
        self._found.add(category)


@dataclass
class TrajectoryStep:
    step: int
    x: float
    y: float
    yaw: float
    action: str
    mode: str
    collided: bool


@dataclass
class AgentStats:
    decisions: int = 0
    panoramas: int = 0
    escapes: int = 0
    found_calls: int = 0
    failed_found: int = 0
    unusable_assignments: int = 0  # a team answer naming a room this robot had not offered
    ignored_interrupts: int = 0  # an interrupt sending it to a room it has searched
    motion_ms: list[float] = field(default_factory=list)


class Agent:
    """One robot. `explorer` is "camon" (rooms, planner, team) or "greedy"
    (nearest frontier, no language, no team)."""

    def __init__(self, robot_id: int, goals: list[str], *, planner: Planner | None = None, team: Team | None = None,
                 camera: CameraModel | None = None, explorer: str = "camon", max_steps: int = 1000, seed: int = 0,
                 describer: Describer | None = None):
        if explorer not in ("camon", "greedy"):
            raise ValueError(f"explorer must be camon or greedy, got {explorer!r}")
        self.id = robot_id
        self.goals = list(goals)
        self.planner = planner or Planner(robot=robot_id)
        self.team = team or IndependentTeam()
        self.explorer = explorer
        self.max_steps = max_steps
        self.map = SemanticMap(camera)
        self.topology = Topology()
        self.rooms = RoomSegmenter()
        self.collisions = np.zeros((0, 0), bool)
        self._coll_origin = (0, 0)
        self.my_found: set[str] = set()
        self.rejected: dict[int, int] = {}  # instance -> failed `found`s
        self.locks: list[str] = []
        self.target_room: int | None = None
        self.done_rooms: set[int] = set()
        self.panorama_rooms: set[int] = set()
        # A vision model's description of a room, written from the last frame
        # of its panorama (`--describer openai`); the semantic one otherwise.
        self.describer = describer if describer is not None and describer.backend != "semantic" else None
        self.room_notes: dict[int, RoomDescription] = {}
        self.history: list = []
        self.queue: list[tuple[str, str]] = []  # (action, mode) scripted next actions
        self.stuck = StuckDetector()
        self.rng = np.random.default_rng(seed + 7 * robot_id)
        self.trajectory: list[TrajectoryStep] = []
        self.stats = AgentStats()
        self.mode = "start"
        self.last_action = "noop"
        self.step = 0
        self.pose = (0.0, 0.0, 0.0)
        self._frontier: tuple[float, float] | None = None
        self._midterm: tuple[float, float] | None = None
        self._fails: dict[tuple, int] = {}
        self._recent: deque = deque(maxlen=40)
        self._wander: tuple[float, float] | None = None
        self._wander_since = 0
        self._grid_key: tuple | None = None
        self._grid_cache: PlanGrid | None = None
        self._coll_marks = 0
        self._bad_frontiers: list[tuple[float, float]] = []
        self._midterm_since = 0
        self._midterm_for: tuple[float, float] | None = None
        self._frontier_since = 0
        self._labels = np.zeros((0, 0), np.int32)
        self._last_rooms = -ROOMS_EVERY
        self._no_decision_until = 0
        self._last_obs: AgentObservation | None = None
        self._loop = asyncio.new_event_loop()

    def close(self) -> None:
        self._loop.close()

    # ------------------------------------------------------------- the loop

    def act(self, obs: AgentObservation) -> str:
        self.step = obs.step
        self.pose = (obs.x, obs.y, obs.yaw)
        self._last_obs = obs
        self.map.update(obs.depth, obs.x, obs.y, obs.yaw, obs.semantic, obs.instance)
        self._sync_collisions()
        if obs.collided and self.last_action == "forward":
            self._mark_collision(obs.x, obs.y, obs.yaw)
        if obs.found is not None:
            self._on_found(obs)
        self.topology.update(self.map)
        if self.explorer == "camon" and (self.step - self._last_rooms >= ROOMS_EVERY or not self.rooms.rooms):
            self._update_rooms()
        # Turning in place counts as trying to move, except when looking
        # around or claiming a goal on purpose.
        trying = self.mode not in ("panorama", "found", "face_object", "back_off", "start")
        if self.stuck.update(obs.x, obs.y, obs.collided and self.last_action == "forward", trying):
            self.stats.escapes += 1
            self.stuck.reset()
            grid = self._grid()
            self.queue = [(a, "recover") for a in escape_plan(self.rng, grid, obs.x, obs.y, obs.yaw)]
            self._frontier = None
        if trying:
            self._recent.append((obs.x, obs.y))
            if len(self._recent) == self._recent.maxlen:
                xs, ys = zip(*self._recent, strict=True)
                if max(xs) - min(xs) < 1.0 and max(ys) - min(ys) < 1.0:
                    # Busy but going nowhere (a loop between two waypoints,
                    # a target that cannot be reached): give the target up.
                    self._give_up(self._target_key(self.mode))
                    self._recent.clear()
        action, mode = self._decide_action(obs)
        self.mode = mode
        self.last_action = action
        self.trajectory.append(TrajectoryStep(obs.step, obs.x, obs.y, obs.yaw, action, mode, obs.collided))
        return action

    def _decide_action(self, obs: AgentObservation) -> tuple[str, str]:
        if self.queue:
            return self.queue.pop(0)
        if self.mode == "panorama" and self.describer is not None:
            self._describe_here(obs)
        if self.step == 0 or (self.explorer == "camon" and self._new_room_here()):
            self.stats.panoramas += 1
            self.queue = [("left", "panorama")] * (PANORAMA_TURNS - 1)
            return "left", "panorama"
        t0 = time.perf_counter()
        try:
            act = self._plan_action(obs)
            if act[0] == "blocked":
                # The same target blocking us again and again is given up.
                key = self._target_key(act[1])
                self._fails[key] = self._fails.get(key, 0) + 1
                if self._fails[key] >= 3:
                    self._give_up(key)
                self.stats.escapes += 1
                grid = self._grid()
                self.queue = [(a, "recover") for a in escape_plan(self.rng, grid, *self.pose)]
                self._frontier = self._midterm = None
                return self.queue.pop(0)
            return act
        finally:
            self.stats.motion_ms.append((time.perf_counter() - t0) * 1000)

    def _target_key(self, mode: str) -> tuple:
        if mode == "goto_object":
            return ("object", self._goal_instance())
        if mode in ("goto_room", "explore_room"):
            return ("room", self.target_room)
        f = self._frontier
        return ("frontier", None if f is None else (round(f[0], 1), round(f[1], 1)))

    def _give_up(self, key: tuple) -> None:
        kind, what = key
        if kind == "object" and what is not None:
            self.rejected[what] = 2
        elif kind == "room" and what is not None:
            self.done_rooms.add(what)
            self.target_room = None
        elif kind == "frontier" and what is not None:
            self._bad_frontiers.append(what)
            self._frontier = None

    def _plan_action(self, obs: AgentObservation) -> tuple[str, str]:
        act = self._goal_action(obs)
        if act is not None:
            return act
        if self.explorer == "camon":
            act = self._room_action()
            if act is not None:
                return act
        act = self._frontier_action()
        if act[0] == "noop":
            return self._wander_action()
        return act

    def _wander_action(self) -> tuple[str, str]:
        """Nothing left to search that we know of: forgive the targets given
        up on, and meanwhile walk to a far part of the known floor, which
        shows the map from new angles. A robot is never idle."""
        self._bad_frontiers.clear()
        self._fails.clear()
        self.done_rooms = {r.id for r in self.rooms.rooms.values() if r.explored >= ROOM_DONE}
        grid = self._grid()
        if self._wander is None or math.dist(self._wander, self.pose[:2]) < 0.5 or self.step - self._wander_since > 60:
            cells = np.argwhere(grid.traversable)
            if len(cells) == 0:
                return "left", "wander"
            pick = cells[self.rng.integers(len(cells), size=min(len(cells), 50))]
            far = max(pick, key=lambda rc: math.dist(grid.world(*rc), self.pose[:2]))
            self._wander, self._wander_since = grid.world(*far), self.step
        step = self._go(grid, self._wander)
        if not step.reachable or step.reached or step.action == "noop":
            # Hemmed in where the planner sees no way: step to the open side.
            self._wander = None
            self.queue = [(a, "wander") for a in escape_plan(self.rng, grid, *self.pose)]
            return self.queue.pop(0)
        return step.action, "wander"

    # ------------------------------------------------------------- goals

    def remaining(self) -> list[str]:
        taken = self.my_found | self.team.found()
        others = {g for r in self.team.others() if r.alive for g in r.locks}
        return [g for g in self.goals if g not in taken and g not in others]

    def _on_found(self, obs: AgentObservation) -> None:
        if obs.found:
            cat = obs.found_category
            log.info("robot %d found %s at step %d", self.id, cat, obs.step)
            self.my_found.add(cat)
            self.team.report_found(self, cat)
            if cat in self.locks:
                self.locks.remove(cat)
        else:
            self.stats.failed_found += 1
            inst = self._goal_instance()
            if inst is not None:
                self.rejected[inst] = self.rejected.get(inst, 0) + 1

    def _goal_instance(self) -> int | None:
        best, best_d = None, math.inf
        remaining = self.remaining()
        x, y, _ = self.pose
        for inst in self.map.instances.values():
            if inst.category not in remaining or self.rejected.get(inst.instance, 0) >= 2:
                continue
            px, py = inst.position()
            d = math.dist((px, py), (x, y))
            if d < best_d:
                best, best_d = inst.instance, d
        return best

    def _goal_action(self, obs: AgentObservation) -> tuple[str, str] | None:
        inst_id = self._goal_instance()
        if inst_id is None:
            return None
        inst = self.map.instances[inst_id]
        cells = inst.cell_array()
        res = self.map.res
        wx, wy = (cells[:, 1] + 0.5) * res, (cells[:, 0] + 0.5) * res
        x, y, yaw = self.pose
        dists = np.hypot(wx - x, wy - y)
        d = float(dists.min())
        if d <= REACH_M:
            visible = int((obs.instance == inst_id).sum()) if obs.instance is not None else 0
            if visible >= VISIBLE_PX:
                self.stats.found_calls += 1
                return "found", "found"
            near = dists <= d + 0.3
            heading = math.atan2(float(wy[near].mean()) - y, float(wx[near].mean()) - x)
            turn = turn_towards(yaw, heading)
            if turn is not None:
                return turn, "face_object"
            # Facing it and still not in view: too near for a level camera
            # to see a low object, or hidden. Step back and come again, twice.
            self.rejected[inst_id] = self.rejected.get(inst_id, 0) + 1
            if d < 0.75:
                self.queue = [("left", "back_off")] * 5 + [("forward", "back_off")] * 2
                return "left", "back_off"
            return None
        grid = self._grid()
        goal = np.zeros(grid.traversable.shape, bool)
        rr = np.floor((wy - grid.oy) / grid.res).astype(int)
        cc = np.floor((wx - grid.ox) / grid.res).astype(int)
        ok = (rr >= 0) & (rr < goal.shape[0]) & (cc >= 0) & (cc < goal.shape[1])
        goal[rr[ok], cc[ok]] = True
        src = goal.astype(np.uint8)

        def disk(radius_m: float) -> np.ndarray:
            k = int(2 * radius_m / grid.res) | 1
            return cv2.dilate(src, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (k, k))).astype(bool)

        # A ring 0.6-0.85 m from the object: near enough for `found`, far
        # enough to have it in view.
        target = disk(REACH_M - 0.1) & ~disk(0.6) & grid.traversable
        if not target.any():
            target = disk(REACH_M - 0.1) & grid.traversable
        if not target.any():
            self.rejected[inst_id] = self.rejected.get(inst_id, 0) + 1
            return None
        step = self._follow(next_action(grid, cost_field(grid, target), x, y, yaw, tolerance_m=0.05), "goto_object")
        if step.reached:
            near = dists <= d + 0.3
            turn = turn_towards(yaw, math.atan2(float(wy[near].mean()) - y, float(wx[near].mean()) - x))
            if turn is not None:
                return turn, "face_object"
            self.rejected[inst_id] = self.rejected.get(inst_id, 0) + 1
            return None
        if not step.reachable:
            self.rejected[inst_id] = self.rejected.get(inst_id, 0) + 1
            return None
        return step.action, "goto_object"

    # ------------------------------------------------------------- rooms

    def _update_rooms(self) -> None:
        self.rooms.update(self.map)
        self._labels = self.rooms.labels(self.map)
        self._last_rooms = self.step

    def _describe_here(self, obs: AgentObservation) -> None:
        room = self._room_here()
        if room is None or room.id in self.room_notes:
            return
        note, source = self._loop.run_until_complete(
            self.describer.describe(obs.rgb, obs.semantic, list(room.categories), room.explored))
        if source != "semantic":
            self.room_notes[room.id] = note

    def _room_type(self, room: Room) -> str:
        note = self.room_notes.get(room.id)
        return note.room_type if note is not None and note.room_type != "unknown" else room.type

    def _room_here(self) -> Room | None:
        return self.rooms.room_at(self.map, self.pose[0], self.pose[1])

    def _new_room_here(self) -> bool:
        room = self._room_here()
        if room is None or room.id in self.panorama_rooms:
            return False
        self.panorama_rooms.add(room.id)
        # A room first entered gets a look around, unless mostly seen already.
        return room.explored < 0.7

    def _room_done(self, room: Room | None) -> bool:
        return room is None or room.id in self.done_rooms or room.explored >= ROOM_DONE

    def _room_action(self) -> tuple[str, str] | None:
        rooms = self.rooms.rooms
        target = rooms.get(self.target_room) if self.target_room is not None else None
        if target is None or self._room_done(target):
            if target is not None:
                self.done_rooms.add(target.id)
            if self.step < self._no_decision_until:
                return None  # explore the frontiers for a while before asking again
            target = self._decide_room()
            if target is None:
                # Nothing to go for: asking again at once would ask every step.
                self._no_decision_until = self.step + DECISION_BACKOFF_STEPS
                return None
        here = self._room_here()
        x, y, yaw = self.pose
        if here is not None and here.id == target.id:
            # Search the room itself: its own frontiers.
            act = self._frontier_action(within=target.id)
            if act[0] == "noop":
                self.done_rooms.add(target.id)
                self.target_room = None
                return None
            return act[0], "explore_room"
        point = nearest_room_point(self.topology.graph, self._labels, target.id, self.map, x, y)
        if point is None:
            self.done_rooms.add(target.id)
            self.target_room = None
            return None
        mid = self._midterm
        if (mid is None or self.step - self._midterm_since > 30 or math.dist(mid, (x, y)) < 0.4
                or self._midterm_for != point):
            mid = midterm_goal(self.topology.graph, x, y, point)
            self._midterm, self._midterm_since, self._midterm_for = mid, self.step, point
        grid = self._grid([point])
        step = self._go(grid, mid)
        if step.reached and mid != point:
            step = self._go(grid, point)
        if not step.reachable or step.reached:
            if not step.reachable:
                self.done_rooms.add(target.id)
                self.target_room = None
                return None
            act = self._frontier_action(within=target.id)
            return act if act[0] != "noop" else None
        return step.action, "goto_room"

    def _go(self, grid: PlanGrid, point: tuple[float, float]):
        """Towards the traversable cells nearest the point (within 0.6 m)."""
        h, w = grid.traversable.shape
        r, c = grid.cell(*point)
        r = min(max(r, 0), h - 1)
        c = min(max(c, 0), w - 1)
        goal = np.zeros((h, w), bool)
        for k in (1, 3, 6):
            goal[:] = False
            goal[max(0, r - k):r + k + 1, max(0, c - k):c + k + 1] = True
            goal &= grid.traversable
            if goal.any():
                break
        if not goal.any():
            return Step("noop", reachable=False)
        return self._follow(next_action(grid, cost_field(grid, goal), *self.pose, tolerance_m=0.3), None)

    def _grid(self, extra: list[tuple[float, float]] = ()) -> PlanGrid:
        """The planning grid of this step (built once per step and target)."""
        key = (self.step, self.map.version, int(self._coll_marks), tuple(extra))
        if self._grid_key != key:
            self._grid_cache = build_grid(self.map, self.collisions, extra=list(extra))
            self._grid_key = key
        return self._grid_cache

    def _follow(self, step: Step, mode: str | None) -> Step:
        """Queue the actions a step commits to (a turn round a corner, then
        the step forward)."""
        if step.then:
            self.queue = [(a, mode or "corner") for a in step.then]
        return step

    def _here(self, grid: PlanGrid) -> np.ndarray:
        """Planning cells to measure distances from: the traversable ones
        within 0.3 m of the robot, or its own cell when it stands closer to
        an obstacle than the planning clearance."""
        x, y, _ = self.pose
        r, c = grid.cell(x, y)
        here = np.zeros(grid.traversable.shape, bool)
        k = int(0.3 / grid.res)
        r0, c0 = max(0, r - k), max(0, c - k)
        here[r0:r + k + 1, c0:c + k + 1] = True
        here &= grid.traversable
        if not here.any() and grid.inside(r, c):
            here[r, c] = True
        return here

    def options(self) -> list[Option]:
        """A_i: the rooms not yet searched, with geodesic distances."""
        x, y, _ = self.pose
        grid = self._grid()
        dist = distance_field(grid.traversable, self._here(grid), grid.res)
        out = []
        for room in self.rooms.rooms.values():
            if self._room_done(room):
                continue
            point = nearest_room_point(self.topology.graph, self._labels, room.id, self.map, x, y)
            if point is None:
                continue
            pr, pc = grid.cell(*point)
            d = float(dist[pr, pc]) if grid.inside(pr, pc) else math.inf
            if not math.isfinite(d):
                d = 2.0 * math.dist(point, (x, y))  # through unknown space, roughly
            out.append(Option(room=room.id, type=self._room_type(room), description=self.describe(room),
                              distance=round(d, 2)))
        return sorted(out, key=lambda o: o.distance)

    def describe(self, room: Room) -> str:
        note = self.room_notes.get(room.id)
        if note is not None and note.description:
            return note.description
        return semantic_description(None, room.categories, room.explored).description

    def room_records(self) -> list[RoomRecord]:
        return [RoomRecord(id=r.id, type=self._room_type(r), description=self.describe(r), explored=r.explored,
                           objects=list(r.categories), centroid=r.centroid,
                           explored_by=[self.id] if r.id in self.panorama_rooms else [])
                for r in self.rooms.rooms.values()]

    def record(self) -> RobotRecord:
        here = self._room_here()
        return RobotRecord(id=self.id, position=(round(self.pose[0], 3), round(self.pose[1], 3)),
                           room=here.id if here else None, target=self.target_room, locks=list(self.locks))

    def member_context(self, options: list[Option]) -> MemberContext:
        found = sorted(self.my_found | self.team.found())
        here = self._room_here()
        return MemberContext(agent=self.id, goals=self.goals,
                             progress=Progress(found=found, steps=self.step, max_steps=self.max_steps),
                             rooms=self.room_records() + self.team.rooms(), robots=[self.record(), *self.team.others()],
                             options=options, history=self.history[-6:],
                             current_room=here.id if here else None)

    def _decide_room(self) -> Room | None:
        options = self.options()
        if not options:
            self.target_room = None
            return None
        ctx = self.member_context(options)
        proposal = self.planner.run(self.planner.propose(ctx), self._loop)
        assignment = self.team.decide(self, ctx, proposal)
        self.stats.decisions += 1
        room = assignment.room
        offered = {o.room for o in options}
        if room not in offered:
            # A room this robot has searched, cannot reach, or does not know
            # (a team id without a local alias): it would drop it at once and
            # ask again. It follows its own proposal instead, and counts it.
            self.stats.unusable_assignments += 1
            own = proposal.value.action
            room = own if own in offered else None
        self.target_room = room
        self.locks = list(assignment.locks)
        log.debug("robot %d: room %s, locks %s (%s)", self.id, assignment.room, assignment.locks, assignment.source)
        return self.rooms.rooms.get(room) if room is not None else None

    def assign(self, room: int | None, point: tuple[float, float] | None, locks: list[str]) -> None:
        """An interrupt from the leader: a new target (the robot's own room
        id, or a point it has not mapped as a room yet) and new locks."""
        if room is None and point is not None:
            here = self.rooms.room_at(self.map, *point)
            room = here.id if here is not None else None
        known = self.rooms.rooms.get(room) if room is not None else None
        if known is not None and self._room_done(known):
            # Searched already, by this robot's own map: following it would
            # drop it at once and ask again, and the leader would answer with
            # more interrupts. Kept to its target; counted.
            self.stats.ignored_interrupts += 1
            return
        self.target_room = room
        self.locks = list(locks)
        self._midterm = None
        if room is None and point is not None:
            self._frontier, self._frontier_since = point, self.step

    # ------------------------------------------------------------- frontiers

    def _frontier_action(self, within: int | None = None) -> tuple[str, str]:
        x, y, yaw = self.pose
        grid = self._grid()
        if self._frontier is not None and within is None and self.step - self._frontier_since < 40:
            step = self._go(grid, self._frontier)
            if step.reachable and not step.reached:
                return step.action, "frontier"
        targets = frontier_targets(self.map)
        if within is not None:
            targets = [t for t in targets if self._in_room(t[0], t[1], within)]
        if not targets:
            return "noop", "idle"
        dist = distance_field(grid.traversable, self._here(grid), grid.res)
        best, best_cost = None, math.inf
        for tx, ty, size in targets:
            tr, tc = grid.cell(tx, ty)
            d = float(dist[tr, tc]) if grid.inside(tr, tc) else math.inf
            if not math.isfinite(d) or d < 0.5 or any(math.dist((tx, ty), b) < 0.5 for b in self._bad_frontiers):
                continue
            cost = d - 0.02 * min(size, 100)
            if cost < best_cost:
                best, best_cost = (tx, ty), cost
        if best is None:
            return "noop", "idle"
        self._frontier, self._frontier_since = best, self.step
        step = self._go(grid, best)
        if not step.reachable or step.reached:
            self._frontier = None
            return ("left", "frontier") if not step.reached else ("noop", "idle")
        return step.action, "frontier"

    def _in_room(self, x: float, y: float, room_id: int) -> bool:
        r, c = self.map.world_to_cell(x, y)
        lab = self._labels
        r0, r1 = max(0, int(r) - 3), min(lab.shape[0], int(r) + 4)
        c0, c1 = max(0, int(c) - 3), min(lab.shape[1], int(c) + 4)
        return bool((lab[r0:r1, c0:c1] == room_id + 1).any()) if lab.size else False

    # ------------------------------------------------------------- collisions

    def _sync_collisions(self) -> None:
        """Keep the collision marks aligned with the (growing) map."""
        if self.collisions.shape == self.map.shape:
            return
        grown = np.zeros(self.map.shape, bool)
        if self.collisions.size:
            dr = self._coll_origin[0] - self.map.origin[0]
            dc = self._coll_origin[1] - self.map.origin[1]
            h, w = self.collisions.shape
            grown[dr:dr + h, dc:dc + w] = self.collisions
        self.collisions = grown
        self._coll_origin = self.map.origin

    def _mark_collision(self, x: float, y: float, yaw: float) -> None:
        # Something we could not see (too low, too near) is just ahead.
        for side in (-0.1, 0.0, 0.1):
            ax = x + 0.28 * math.cos(yaw) - side * math.sin(yaw)
            ay = y + 0.28 * math.sin(yaw) + side * math.cos(yaw)
            r, c = self.map.world_to_cell(ax, ay)
            if 0 <= r < self.collisions.shape[0] and 0 <= c < self.collisions.shape[1]:
                self.collisions[max(0, r - 1):r + 2, max(0, c - 1):c + 2] = True
        self._frontier = None
        self._coll_marks += 1


