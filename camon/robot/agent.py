"""One robot's loop (docs/architecture.md): observe, map, topology, rooms, act in
the room, decide, move.

The loop never imports zenoh: it sees observations and answers actions, and
talks to its team through the narrow `Team` interface, so it runs in-process
over the simulator's Python API (here, with `IndependentTeam`) and over Zenoh
in the distributed runtime. Decisions come from a `Planner` (proposal), and
the team turns a proposal into an assignment (alone: as proposed; with a
leader: as the leader says).

The Agent is split along the paper's lines into four parts, each an object
of its own over the state the Agent holds (declared in `state.AgentParts`):
exploration (`explore`), room search with the panorama (`rooms`), goal
approach (`goal`) and the team link (`team_link`).
"""

from __future__ import annotations

import logging
import math
import time
from collections import deque
from dataclasses import dataclass, field

import numpy as np

from camon.planning import Planner, RobotRecord, RoomRecord
from camon.protocol import ACTION_CAUSES, ROBOT_RADIUS, Camera, StepCause
from camon.protocol.categories import ROBOT
from camon.robot.describe import Describer, RoomDescription
from camon.robot.explore import Exploration
from camon.robot.goal import GoalApproach
from camon.robot.motion import (
    FORWARD_M,
    PlanGrid,
    StuckDetector,
    back_out,
    build_grid,
    escape_plan,
)
from camon.robot.perception.mapping import SemanticMap, robots_in_view
from camon.robot.perception.rooms import RoomSegmenter
from camon.robot.perception.sharing import forget_lent, own_cells, own_patch, take_in
from camon.robot.perception.topology import Topology
from camon.robot.rooms import RoomSearch
from camon.robot.state import AgentParts
from camon.robot.team_link import IndependentTeam, Team, TeamLink
from camon.robot.traffic import Avoidance, path_ahead
from camon.robot.tuning import (
    PANORAMA_TURNS,
    ROOMS_EVERY,
    TEAMMATE_MEMORY_STEPS,
    YIELD_MAX_STEPS,
    YIELD_WITHIN_M,
)

log = logging.getLogger("camon.agent")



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


def _teammate_ahead(obs: AgentObservation, within_m: float = 0.8) -> bool:
    """Another robot fills part of the middle of the view, near."""
    h, w = obs.semantic.shape
    sem = obs.semantic[:, w // 3: 2 * w // 3]
    near = obs.depth[:, w // 3: 2 * w // 3]
    # (A depth of 0 is nearer than the sensor's range: a robot right ahead.)
    return bool(((sem == ROBOT) & (near < within_m)).sum() >= 20)


# Why a step was taken, by the robot's mode (camon.protocol.StepCause); the
# rest are a path's forward steps and turns. The simulator decides collisions.
_MODE_CAUSES: dict[str, StepCause] = {
    "panorama": "look", "goto_object": "approach", "face_object": "approach", "found": "approach",
    "yield": "yield", "give_way": "yield", "recover": "recover", "back_off": "recover", "hold": "hold", "idle": "idle",
}


# Modes in which a robot is heading nowhere its teammates should leave to it.
_NOT_HEADING = frozenset({"hold", "idle", "wander", "goto_point"})


def step_cause(action: str, mode: str) -> StepCause:
    """The cause of a step taken with `action` in `mode`."""
    if mode in _MODE_CAUSES:
        return _MODE_CAUSES[mode]
    return ACTION_CAUSES.get(action, "idle")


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
    backed_out: int = 0  # ways out by the map that got nowhere, followed by backing out the way it came
    fine_plans: int = 0  # times the coarse planning grid found no way and the fine one was tried
    marks_cleared: int = 0  # times the collision marks shut the robot in and were forgotten
    found_calls: int = 0
    failed_found: int = 0
    unusable_assignments: int = 0  # a team answer naming a room this robot had not offered
    ignored_interrupts: int = 0  # an interrupt sending it to a room it has searched
    yields: int = 0  # steps waited for a teammate just ahead to move on
    traffic_waits: int = 0  # steps waited for a teammate the traffic puts in the way
    gave_way: int = 0  # times it stepped aside for a teammate (camon.robot.traffic)
    motion_ms: list[float] = field(default_factory=list)


class Agent(AgentParts):
    """One robot. `explorer` is "camon" (rooms, planner, team) or "greedy"
    (nearest frontier, no language, no team)."""

    def __init__(self, robot_id: int, goals: list[str], *, planner: Planner | None = None, team: Team | None = None,
                 camera: Camera | None = None, explorer: str = "camon", max_steps: int = 1000, seed: int = 0,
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
        self.reach: dict[int, float] = {}  # instance -> how near its map to call `found` (after one failed)
        self._found_try: tuple[int, float] | None = None  # the instance `found` was called for, how far
        self._rejected_view: dict[int, int] = {}  # instance given up on -> known cells around it then
        self._sighted: set[str] = set()  # goals this robot told the team it goes for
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
        self.rng = np.random.default_rng(seed)  # the robot's own seed (camon.protocol.robot_seed)
        self.trajectory: list[TrajectoryStep] = []
        self.stats = AgentStats()
        self.mode = "start"
        self.last_action = "noop"
        self.step = 0
        self.pose = (0.0, 0.0, 0.0)
        self._frontier: tuple[float, float] | None = None
        self._midterm: tuple[float, float] | None = None
        self._fails: dict[tuple, int] = {}
        self._bumps: deque = deque(maxlen=24)  # (x, y, yaw) of its last forward steps into walls
        self._came: float | None = None  # the heading of the last step that moved it
        self._escaped_at: tuple[float, float] | None = None  # where its last way out began
        self._recent: deque = deque(maxlen=40)
        self._wander: tuple[float, float] | None = None
        self._wander_since = 0
        self._hold_since = 0
        self._grid_key: tuple | None = None
        self._grid_cache: PlanGrid | None = None
        self._fine_until = 0  # plans on the map's own cells before this step (explore._coarse_failed)
        self._coll_marks = 0
        self._bad_frontiers: list[tuple[float, float]] = []
        self._midterm_since = 0
        self._midterm_for: tuple[float, float] | None = None
        self._entry: tuple[int, tuple[float, float]] | None = None  # the target room and where to enter it
        self._yields = 0  # steps waited in a row for a teammate just ahead
        self._yield_limit = 0
        self._frontier_since = 0
        self._labels = np.zeros((0, 0), np.int32)
        self._last_rooms = -ROOMS_EVERY
        self._no_decision_until = 0
        self._last_obs: AgentObservation | None = None
        self.teammates_seen: list[tuple[int, float, float]] = []  # (step, x, y) of teammates in recent frames
        self.exploration = Exploration(self)
        self.room_search = RoomSearch(self)
        self.goal_approach = GoalApproach(self)
        self.team_link = TeamLink(self)
        # A point to walk to and hold at, in place of the search (a scenario:
        # two robots crossing a doorway); None: search.
        self.destination: tuple[float, float] | None = None
        # Where it walks to (a frontier, a room's way in), as its traffic
        # tells the team, which leaves what lies around it to this robot.
        self.heading: tuple[float, float] | None = None
        self.avoidance = Avoidance(self)

    # What the team and the tools ask of a robot, answered by its parts.

    def record(self) -> RobotRecord:
        return self.team_link.record()

    def room_records(self) -> list[RoomRecord]:
        return self.room_search.room_records()

    def assign(self, room: int | None, point: tuple[float, float] | None, locks: list[str]) -> None:
        self.team_link.assign(room, point, locks)

    def remaining(self) -> list[str]:
        return self.goal_approach.remaining()

    def cause(self) -> StepCause:
        """Why the robot took its last action (`Action.cause`)."""
        return step_cause(self.last_action, self.mode)

    async def act(self, obs: AgentObservation) -> str:
        """The action for an observation; awaits only when the robot consults
        its planner and its team (or describes a room)."""
        self.step = obs.step
        self.pose = (obs.x, obs.y, obs.yaw)
        self._last_obs = obs
        if self.explorer == "camon":
            # Teammates' maps where this robot knows nothing; its own view then wins.
            for heard in self.team.map_patches():
                if heard.refutes:  # a forgery in its name: what it said there stands, nothing else of it
                    forget_lent(self.map, heard.robot, heard.row, heard.col, *heard.layers.shape[1:])
                take_in(self.map, heard.row, heard.col, heard.layers, lender=heard.robot)
        self.map.update(obs.depth, obs.x, obs.y, obs.yaw, obs.semantic, obs.instance)
        if self.explorer == "camon" and (patch := own_patch(self.map)) is not None:
            self.team.tell_map(self.step, *patch)
        for row, col, rows, cols in self.team.forged_maps():
            self.team.refute_map(self.step, row, col, rows, cols, own_cells(self.map, row, col, rows, cols))
        self.exploration._sync_collisions()
        if self.explorer == "camon":
            self._see_teammates(obs)
        if obs.collided and self.last_action == "forward" and not self._into_teammate(obs):
            # (A teammate in the way moves on: marked, it would wall off a
            # doorway for good.)
            self.exploration._mark_collision(obs.x, obs.y, obs.yaw)
            self._bumps.append((obs.x, obs.y, obs.yaw))
        if obs.collided and self.last_action == "forward" and self.mode in ("recover", "give_way"):
            # A way out or aside that ran into something: the rest of it would too.
            while self.queue and self.queue[0][1] == self.mode:
                self.queue.pop(0)
        if self.trajectory and self.last_action == "forward" and not obs.collided:
            self._came = self.trajectory[-1].yaw
        if obs.found is not None:
            self.goal_approach._on_found(obs)
        self.topology.update(self.map)
        if self.explorer == "camon" and (self.step - self._last_rooms >= ROOMS_EVERY or not self.rooms.rooms):
            self.room_search._update_rooms()
        # Turning in place counts as trying to move, except when looking
        # around or claiming a goal on purpose.
        trying = self.mode not in ("panorama", "found", "face_object", "back_off", "start", "hold", "yield",
                                   "give_way")
        if self.stuck.update(obs.x, obs.y, obs.collided and self.last_action == "forward", trying):
            self.stats.escapes += 1
            self.stuck.reset()
            self.queue = self._way_out()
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
        action, mode = await self._decide_action(obs)
        if action == "forward" and any(abs(math.remainder(obs.yaw - b, 2 * math.pi)) < 0.1 for b in self._bumped()):
            # This very step ran into something before (unseen, or in a gap
            # the grid gets wrong), and would again: a way out instead.
            self.stats.escapes += 1
            self.queue = self._way_out()
            action, mode = self.queue.pop(0)
        if self.explorer == "camon":
            action, mode = self.avoidance.filter(action, mode)
            if action == "forward" and self._yield_to_teammate(obs):
                action, mode = "noop", "yield"
        self.mode = mode
        self.last_action = action
        self.trajectory.append(TrajectoryStep(obs.step, obs.x, obs.y, obs.yaw, action, mode, obs.collided))
        cause = step_cause(action, mode)
        self.team.tell_traffic(self.step, obs.x, obs.y, obs.yaw,
                               path_ahead(obs.x, obs.y, obs.yaw, action, cause == "path"),
                               yielding=cause == "yield", goal=self.heading if mode not in _NOT_HEADING else None)
        return action

    def _yield_to_teammate(self, obs: AgentObservation) -> bool:
        """A teammate just ahead: wait a step or a few for it to move on
        rather than walk into it (robots going the same way down a hallway
        bumped and backed off in turn for 70 steps in seed 27 at 6 robots).
        The wait's length is the robot's own draw, so two robots face to face
        do not wait and push in step."""
        if not _teammate_ahead(obs, YIELD_WITHIN_M):
            self._yields = 0
            return False
        if self._yields == 0:
            self._yield_limit = int(self.rng.integers(1, YIELD_MAX_STEPS + 1))
        if self._yields >= self._yield_limit:
            return False
        self._yields += 1
        self.stats.yields += 1
        return True

    def _see_teammates(self, obs: AgentObservation) -> None:
        """Remember where teammates were seen lately (a frontier one of them
        is nearer to is left to it: `Exploration._frontier_action`)."""
        keep = [t for t in self.teammates_seen if self.step - t[0] < TEAMMATE_MEMORY_STEPS]
        seen = robots_in_view(self.map.camera, obs.depth, obs.semantic, obs.x, obs.y, obs.yaw)
        self.teammates_seen = keep + [(self.step, tx, ty) for tx, ty in seen]

    async def _decide_action(self, obs: AgentObservation) -> tuple[str, str]:
        if self.queue:
            return self.queue.pop(0)
        if self.mode == "panorama" and self.describer is not None:
            await self.room_search._describe_here(obs)
        if self.step == 0 or (self.explorer == "camon" and self.destination is None
                              and self.room_search._new_room_here()):
            # The first look is all round; later ones turn only as far as
            # there is unknown floor to see (none: no panorama at all).
            turns = ["left"] * PANORAMA_TURNS if self.step == 0 else self.room_search._panorama_turns()
            if turns:
                self.stats.panoramas += 1
                self.queue = [(a, "panorama") for a in turns[1:]]
                return turns[0], "panorama"
        t0 = time.perf_counter()
        try:
            act = await self._plan_action(obs)
            if act[0] == "blocked":
                # The same target blocking us again and again is given up.
                key = self._target_key(act[1])
                self._fails[key] = self._fails.get(key, 0) + 1
                if self._fails[key] >= 3:
                    self._give_up(key)
                self.stats.escapes += 1
                self.queue = self._way_out()
                self._frontier = self._midterm = None
                return self.queue.pop(0)
            return act
        finally:
            self.stats.motion_ms.append((time.perf_counter() - t0) * 1000)

    def _into_teammate(self, obs: AgentObservation) -> bool:
        """Whether the forward step that collided ran into a teammate: one
        whose traffic puts it where the step ends, or (a robot that hears no
        traffic) one in the middle of the view. The view alone says so of a
        wall bumped into with a teammate near ahead, and leaves it unmarked."""
        heard = self.avoidance.heard() if self.explorer == "camon" else []
        if not heard:
            return _teammate_ahead(obs)
        nx, ny = obs.x + FORWARD_M * math.cos(obs.yaw), obs.y + FORWARD_M * math.sin(obs.yaw)
        return any(math.dist((nx, ny), p) < 2 * ROBOT_RADIUS + 0.1 for t in heard for p in t.places())

    def _bumped(self) -> list[float]:
        """The headings in which a step from here ran into a wall."""
        x, y, _ = self.pose
        return [b[2] for b in self._bumps if math.dist((x, y), b[:2]) < 0.05]

    def _way_out(self) -> list[tuple[str, str]]:
        """A way out by the map; from where the last one began and got
        nowhere, back the way it came instead (seed 4, 6 robots: a robot in
        a gap the coarse grid closes took a way out by the map 26 times, each
        into furniture)."""
        x, y, yaw = self.pose
        if self._escaped_at is not None and math.dist((x, y), self._escaped_at) < 0.1 and self._came is not None:
            self.stats.backed_out += 1
            plan = back_out(yaw, self._came)
        else:
            # On the map's own cells: the coarse grid closes a 0.5 m gap
            # the robot stands in, and a way out into it looks walled.
            plan = escape_plan(self.rng, build_grid(self.map, self.collisions, pool=1), x, y, yaw, self._bumped())
        self._escaped_at = (x, y)
        return [(a, "recover") for a in plan]

    def _target_key(self, mode: str) -> tuple:
        if mode == "goto_object":
            return ("object", self.goal_approach._goal_instance())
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

    async def _plan_action(self, obs: AgentObservation) -> tuple[str, str]:
        if self.destination is not None:
            return self.exploration._destination_action(self.destination)
        act = self.goal_approach._goal_action(obs)
        if act is not None:
            return act
        if self.explorer == "camon":
            act = await self.room_search._room_action()
            if act is not None:
                return act
        act = self.exploration._frontier_action()
        if act[0] == "noop":
            # A CAMON robot with teammates holds still and leaves the rest to
            # them; alone (or greedy, as published) it keeps walking, which
            # shows its map from new angles.
            teamed = self.explorer == "camon" and any(r.alive for r in self.team.others())
            return self.exploration._hold_action() if teamed else self.exploration._wander_action()
        return act
