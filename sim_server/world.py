"""The MuJoCo world of one episode: a house, N robots, their actions and
observations, in the Gymnasium manner (`reset(seed=...)`, `step(actions)`),
usable as a plain Python object without Zenoh.

Robots are mocap bodies, which MuJoCo gives no contacts, so moves are checked
against the house's exact rectangles (walls, furniture) and against the other
robots by distance.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field

import mujoco
import numpy as np

from camon.protocol import STEP_CAUSES, Camera
from camon.protocol.categories import VOID
from sim_server.episodes import EpisodePlan, EpisodeSamplingError, sample_episode
from sim_server.geometry import points_to_rects_distance
from sim_server.houses import (
    HOUSE_SIZES,
    ROBOT_RADIUS,
    House,
    HouseGenerationError,
    HouseObject,
    generate_house,
)
from sim_server.mjcf import build_mjcf
from sim_server.oracle import Oracle
from sim_server.render import CameraRenderer
from sim_server.scoring import EpisodeScorer, StepEvent

ACTIONS: tuple[str, ...] = ("forward", "left", "right", "found", "noop")
FORWARD_STEP = 0.25
TURN_ANGLE = math.radians(30.0)
FOUND_RADIUS = 1.0
# A target counts as visible when this many of its pixels are in the frame.
VISIBLE_MIN_PIXELS = 10


class InvalidAction(ValueError):
    """An action that is not one of ACTIONS, or for a robot not in the episode."""


@dataclass(frozen=True)
class WorldConfig:
    num_robots: int = 3
    num_goals: int = 3
    max_steps: int = 500
    camera: Camera = Camera()
    house: str = "small"

    def __post_init__(self) -> None:
        if self.house not in HOUSE_SIZES:
            raise ValueError(f"house must be one of {', '.join(HOUSE_SIZES)}, got {self.house!r}")
        if not 1 <= self.num_robots <= 64:
            raise ValueError(f"num_robots must be 1..64, got {self.num_robots}")
        if not 1 <= self.num_goals <= 8:
            raise ValueError(f"num_goals must be 1..8, got {self.num_goals}")
        if self.max_steps < 1:
            raise ValueError(f"max_steps must be positive, got {self.max_steps}")
        c = self.camera
        if not (16 <= c.width <= 2048 and 16 <= c.height <= 2048):
            raise ValueError(f"image size {c.width}x{c.height} out of range")


@dataclass(frozen=True)
class Pose:
    x: float
    y: float
    yaw: float


@dataclass(frozen=True)
class FoundResult:
    success: bool
    category: str | None = None  # the goal category claimed, when success
    instance: int | None = None


@dataclass
class Observation:
    """What one robot senses after a step.

    depth is in metres along the optical axis; readings beyond depth_max are
    saturated to depth_max, readings nearer than depth_min are 0 (no return).
    semantic holds category ids (camon.protocol.categories), instance the object
    instance ids (0: not an object).
    """

    robot: int
    step: int
    pose: Pose
    rgb: np.ndarray | None  # None: the episode asked for no colour (World.reset(rgb=False))
    depth: np.ndarray
    semantic: np.ndarray
    instance: np.ndarray
    collided: bool = False
    found: FoundResult | None = None
    done: bool = False


@dataclass
class RobotState:
    id: int
    pose: Pose
    start: Pose
    steps: int = 0
    path_length: float = 0.0
    collisions: int = 0
    teammate_collisions: int = 0  # of `collisions`, those into another robot
    # Each step under one cause (camon.protocol.STEP_CAUSES); they add up to `steps`.
    by_cause: dict[str, int] = field(default_factory=dict)
    alive: bool = True
    last_instance: np.ndarray | None = field(default=None, repr=False)


@dataclass
class StepResult:
    observations: dict[int, Observation]
    events: list[StepEvent]
    done: bool


def _yaw_quat(yaw: float) -> np.ndarray:
    return np.array([math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)])


def _norm_angle(a: float) -> float:
    return math.atan2(math.sin(a), math.cos(a))


class World:
    """One house and its robots. Deterministic by seed."""

    def __init__(self, config: WorldConfig | None = None):
        self.config = config or WorldConfig()
        self.house: House | None = None
        self.robots: dict[int, RobotState] = {}
        self.goals: list[str] = []
        self.found: dict[str, tuple[int, int, int]] = {}  # category -> (robot, step, instance)
        self.scorer: EpisodeScorer | None = None
        self.oracle: Oracle | None = None
        self.plan: EpisodePlan | None = None
        self._house_key: tuple | None = None
        self.seed: int | None = None
        self._model: mujoco.MjModel | None = None
        self._data: mujoco.MjData | None = None
        self._renderer: CameraRenderer | None = None
        self._obs: dict[int, Observation] = {}
        self.rgb = True

    # ------------------------------------------------------------- episode

    def reset(self, seed: int, *, num_robots: int | None = None, num_goals: int | None = None,
              max_steps: int | None = None, goals: list[str] | None = None,
              house: str | None = None, rgb: bool | None = None,
              starts: Sequence[tuple[float, float, float]] | None = None) -> dict[int, Observation]:
        """Start an episode: the house, goals and start poses all follow from
        seed (and the house size); sim_server.episodes says how. rgb=False
        renders no colour image (observations' rgb is None), which halves
        the rendering; None keeps the last episode's choice. `starts`, one
        (x, y, yaw) per robot, puts the robots elsewhere than the seed's
        start (a scenario: two robots either side of a door); each must be
        free floor, clear of the others, or InvalidAction."""
        if rgb is not None:
            self.rgb = rgb
        cfg = self.config
        overrides = {k: v for k, v in (("num_robots", num_robots), ("num_goals", num_goals),
                                        ("max_steps", max_steps), ("house", house)) if v is not None}
        if overrides:
            cfg = WorldConfig(**{**cfg.__dict__, **overrides})
        n_goals = cfg.num_goals if goals is None else len(goals)
        plans: list[EpisodePlan] = []

        def hosts(h: House) -> bool:
            # The same draws for every house tried: the plan follows from (seed, house).
            try:
                plans.append(sample_episode(h, cfg.num_robots, n_goals, np.random.default_rng([seed, 7919])))
            except EpisodeSamplingError:
                return False
            return True

        # The house depends on the team it hosts: reuse it only for the same key.
        key = (seed, cfg.house, cfg.num_robots, n_goals)
        same_house = self.house is not None and self._house_key == key and hosts(self.house)
        self._house_key = key
        try:
            built = self.house if same_house else generate_house(seed, cfg.house, accept=hosts)
        except HouseGenerationError as e:
            raise EpisodeSamplingError(f"no {cfg.house} house for seed {seed} hosts {cfg.num_robots} robots with "
                                       f"{n_goals} goals out of their sight; try fewer robots or goals") from e
        self.plan = plans[-1]
        self.goals = list(self.plan.goals) if goals is None else self._check_goals(built, goals)
        rebuild = self._model is None or not same_house or \
            cfg.num_robots != self.config.num_robots or cfg.camera != self.config.camera
        self.config = cfg
        self.house = built
        self.seed = seed
        if rebuild:
            self._build()
        self.found = {}
        poses = [Pose(x, y, _norm_angle(k * TURN_ANGLE)) for x, y, k in self.plan.starts]
        if starts is not None:
            poses = self._check_starts(starts, cfg.num_robots)
        self.robots = {i: RobotState(i, p, p) for i, p in enumerate(poses)}
        for r in self.robots.values():
            self._place(r)
        self.oracle = Oracle(built, [(p.x, p.y) for p in poses], self.goals)
        self.scorer = EpisodeScorer(self.goals, self.oracle, cfg.num_robots)
        self._obs = {}
        return {rid: self._observe(rid) for rid in self.robots}

    def _build(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
        xml, labels = build_mjcf(self.house, self.config)
        self._model = mujoco.MjModel.from_xml_string(xml)
        self._data = mujoco.MjData(self._model)
        cats = np.array([c for c, _ in labels], np.uint8)
        insts = np.array([i for _, i in labels], np.uint16)
        assert self._model.ngeom == len(labels)
        cam = self.config.camera
        self._renderer = CameraRenderer(self._model, cam.width, cam.height, cats, insts)

    def _check_starts(self, starts: Sequence[tuple[float, float, float]], n: int) -> list[Pose]:
        if len(starts) != n:
            raise InvalidAction(f"{len(starts)} start poses for {n} robots")
        poses = [Pose(float(x), float(y), _norm_angle(float(yaw))) for x, y, yaw in starts]
        for i, p in enumerate(poses):
            if not all(math.isfinite(v) for v in (p.x, p.y, p.yaw)) or self._blocked_static(p.x, p.y):
                raise InvalidAction(f"start pose {i} ({p.x:.2f}, {p.y:.2f}) is not free floor in this house")
            if any(math.hypot(p.x - q.x, p.y - q.y) < 2 * ROBOT_RADIUS for q in poses[:i]):
                raise InvalidAction(f"start poses {i} and another are closer than two robots' radius")
        return poses

    @staticmethod
    def _check_goals(house: House, goals: list[str]) -> list[str]:
        for g in goals:
            if not any(house.is_reachable(o) for o in house.objects_of(g)):
                raise ValueError(f"goal {g!r} has no reachable instance in house {house.seed}")
        if len(set(goals)) != len(goals):
            raise ValueError(f"goals repeat a category: {goals}")
        return list(goals)

    # ------------------------------------------------------------- physics

    def _blocked_static(self, x: float, y: float, margin: float = 0.0) -> bool:
        d = points_to_rects_distance(np.array([x]), np.array([y]), self.house.obstacle_array())
        b = self.house.bounds
        inside = b.x0 + ROBOT_RADIUS < x < b.x1 - ROBOT_RADIUS and b.y0 + ROBOT_RADIUS < y < b.y1 - ROBOT_RADIUS
        return (not inside) or float(d[0]) < ROBOT_RADIUS + margin

    def _forward_blocked(self, robot: RobotState, x1: float, y1: float) -> str | None:
        """What a forward step to (x1, y1) runs into: "wall" (a wall, the
        furniture, the house's edge), "teammate" (another robot), or None."""
        x0, y0 = robot.pose.x, robot.pose.y
        ts = np.linspace(0.2, 1.0, 5)
        px, py = x0 + ts * (x1 - x0), y0 + ts * (y1 - y0)
        if float(points_to_rects_distance(px, py, self.house.obstacle_array()).min()) < ROBOT_RADIUS:
            return "wall"
        b = self.house.bounds
        if not (b.x0 + ROBOT_RADIUS < x1 < b.x1 - ROBOT_RADIUS and b.y0 + ROBOT_RADIUS < y1 < b.y1 - ROBOT_RADIUS):
            return "wall"
        for other in self.robots.values():
            if other.id == robot.id or not other.alive:
                continue
            if math.hypot(other.pose.x - x1, other.pose.y - y1) < 2 * ROBOT_RADIUS:
                return "teammate"
        return None

    def _place(self, robot: RobotState) -> None:
        body = self._model.body(f"robot{robot.id}").mocapid[0]
        self._data.mocap_pos[body] = (robot.pose.x, robot.pose.y, 0.0)
        self._data.mocap_quat[body] = _yaw_quat(robot.pose.yaw)

    def _nearest_visible_goal(self, robot: RobotState) -> HouseObject | None:
        best, best_d = None, math.inf
        frame = robot.last_instance
        for g in self.goals:
            if g in self.found:
                continue
            for obj in self.house.objects_of(g):
                d = obj.footprint.distance(robot.pose.x, robot.pose.y)
                if d > FOUND_RADIUS or d >= best_d:
                    continue
                if frame is not None and int((frame == obj.instance).sum()) >= VISIBLE_MIN_PIXELS:
                    best, best_d = obj, d
        return best

    def step(self, actions: dict[int, str], on_observation: Callable[[Observation], None] | None = None,
             on_stepped: Callable[[], None] | None = None, causes: Mapping[int, str] | None = None) -> StepResult:
        """Apply one action per robot (in id order), then observe each robot
        that acted. Robots not in `actions` stay where they are. `causes`
        says why each robot took its step (camon.protocol.StepCause; none
        given: "other"); a blocked forward step counts as `collide_wall` or
        `collide_teammate` whatever its cause. With
        `on_observation`, each observation is handed over as soon as it is
        rendered (the server publishes it while it renders the next robot);
        `on_stepped` is called once the actions are applied, before any
        rendering (the server publishes the round's score there)."""
        if self.house is None:
            raise RuntimeError("reset() before step()")
        for rid, action in actions.items():
            if rid not in self.robots:
                raise InvalidAction(f"robot {rid} is not in this episode")
            if action not in ACTIONS:
                raise InvalidAction(f"unknown action {action!r}; expected one of {', '.join(ACTIONS)}")
        for rid, cause in (causes or {}).items():
            if cause not in STEP_CAUSES[:-2]:
                raise InvalidAction(f"unknown step cause {cause!r} for robot {rid}")
        events: list[StepEvent] = []
        collided: dict[int, bool] = {}
        found: dict[int, FoundResult] = {}
        for rid in sorted(actions):
            robot = self.robots[rid]
            action = actions[rid]
            if self.done or not robot.alive or robot.steps >= self.config.max_steps:
                continue
            robot.steps += 1
            cause = (causes or {}).get(rid, "other")
            ev = StepEvent(robot=rid, action=action, step=robot.steps)
            p = robot.pose
            if action == "forward":
                x1, y1 = p.x + FORWARD_STEP * math.cos(p.yaw), p.y + FORWARD_STEP * math.sin(p.yaw)
                if into := self._forward_blocked(robot, x1, y1):
                    robot.collisions += 1
                    ev.collided = True
                    ev.teammate = into == "teammate"
                    robot.teammate_collisions += ev.teammate
                    cause = f"collide_{into}"
                else:
                    robot.pose = Pose(x1, y1, p.yaw)
                    robot.path_length += FORWARD_STEP
                    ev.distance = FORWARD_STEP
            elif action in ("left", "right"):
                sign = 1.0 if action == "left" else -1.0
                robot.pose = Pose(p.x, p.y, _norm_angle(p.yaw + sign * TURN_ANGLE))
            elif action == "found":
                obj = self._nearest_visible_goal(robot)
                if obj is None:
                    ev.found_failed = True
                    found[rid] = FoundResult(False)
                else:
                    self.found[obj.category] = (rid, robot.steps, obj.instance)
                    ev.found_category = obj.category
                    found[rid] = FoundResult(True, obj.category, obj.instance)
            robot.by_cause[cause] = robot.by_cause.get(cause, 0) + 1
            collided[rid] = ev.collided
            self._place(robot)
            events.append(ev)
        for ev in events:
            self.scorer.update(ev)
        if on_stepped is not None:
            on_stepped()
        done = self.done
        obs = {}
        for ev in events:
            o = obs[ev.robot] = self._observe(ev.robot, collided.get(ev.robot, False), found.get(ev.robot))
            o.done = o.done or done
            if on_observation is not None:
                on_observation(o)
        return StepResult(obs, events, done)

    def teleport(self, rid: int, x: float, y: float, yaw: float) -> Observation:
        """Put a robot at a pose without a step (tests, scripted tours); the
        pose must be free for the robot's body."""
        if rid not in self.robots:
            raise InvalidAction(f"robot {rid} is not in this episode")
        if self._blocked_static(x, y):
            raise InvalidAction(f"pose ({x:.2f}, {y:.2f}) is inside an obstacle or outside the house")
        robot = self.robots[rid]
        robot.pose = Pose(x, y, _norm_angle(yaw))
        self._place(robot)
        return self._observe(rid)

    def retire(self, rid: int) -> None:
        """Mark a robot dead (its process is gone): it no longer acts or blocks."""
        if rid in self.robots:
            self.robots[rid].alive = False

    def revive(self, rid: int) -> None:
        if rid in self.robots:
            self.robots[rid].alive = True

    @property
    def done(self) -> bool:
        if self.house is None:
            return False
        if all(g in self.found for g in self.goals):
            return True
        return all((not r.alive) or r.steps >= self.config.max_steps for r in self.robots.values())

    def robot_done(self, rid: int) -> bool:
        r = self.robots[rid]
        return self.done or r.steps >= self.config.max_steps

    # ------------------------------------------------------------- sensing

    def render(self, rid: int) -> tuple[np.ndarray | None, np.ndarray, np.ndarray, np.ndarray]:
        """The raw camera of one robot: rgb (None without colour), depth
        (unclipped), semantic, instance."""
        mujoco.mj_kinematics(self._model, self._data)
        mujoco.mj_camlight(self._model, self._data)
        cam = self._model.camera(f"cam{rid}").id
        return self._renderer.render(self._data, cam, self.rgb)

    def _observe(self, rid: int, collided: bool = False, found: FoundResult | None = None) -> Observation:
        rgb, depth, sem, inst = self.render(rid)
        cfg = self.config
        cam = cfg.camera
        depth = np.where(depth < cam.depth_min, 0.0, np.minimum(depth, cam.depth_max)).astype(np.float32)
        robot = self.robots[rid]
        robot.last_instance = inst
        obs = Observation(rid, robot.steps, robot.pose, rgb, depth, sem, inst, collided, found, self.robot_done(rid))
        self._obs[rid] = obs
        return obs

    def observation(self, rid: int) -> Observation:
        """The latest observation of a robot (rendered at reset or its last step)."""
        if rid not in self._obs:
            raise InvalidAction(f"robot {rid} is not in this episode")
        return self._obs[rid]

    def score(self) -> dict:
        return self.scorer.summary() if self.scorer else {}

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    def __enter__(self) -> World:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


__all__ = ["ACTIONS", "FOUND_RADIUS", "InvalidAction", "Observation", "Pose", "FoundResult", "World", "WorldConfig",
           "StepResult", "VOID"]
