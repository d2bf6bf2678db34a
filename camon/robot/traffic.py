"""Teammates as moving obstacles: what a robot does with its teammates'
traffic (their poses and next steps, camon.team.traffic). Reservation
tables and prioritized planning (WHCA*, PIBT), cut down to the robot's
discrete 0.25 m moves and a step or three of look-ahead:

- a forward step that would end within a body's width of where a
  teammate stands, or stands next, is not taken: the robot waits;
- right of way goes to the lower id: it waits for the way to clear, up to
  `RIGHT_OF_WAY_WAITS` steps, or `YIELDING_WAITS` while the teammate in
  its way says it is making way; the higher id waits `GIVE_WAY_WAITS`,
  then steps aside (two steps to free floor away from the teammate's places
  and next steps), waits there while the one it made way for is near, for
  up to `AFTER_GIVE_WAY_STEPS`, and walks on to the target it had, so
  nobody gives a target up for a teammate in the way (both stepping aside
  and back, in step, was a livelock in a doorway);
- a robot holding still where a teammate's next steps go steps aside too.

Waits are bounded and ids are a total order, so two robots head-on in a
doorway or a queue in a corridor cannot wait on each other for ever."""

from __future__ import annotations

import math
from dataclasses import dataclass

from camon.protocol import ROBOT_RADIUS
from camon.robot.motion import TURN_RAD, PlanGrid
from camon.robot.state import AgentParts

FORWARD_M = 0.25
PATH_POINTS = 3  # what a robot says of its path: its next three positions (0.75 m)
CLEAR_M = 2 * ROBOT_RADIUS + 0.06  # a step may not end this near a teammate's place
RIGHT_OF_WAY_WAITS = 4  # the robot with the way waits this long for a teammate in it ...
YIELDING_WAITS = 12  # ... or this long, while the teammate makes way
GIVE_WAY_WAITS = 1  # ... the other this long before it steps aside
AFTER_GIVE_WAY_STEPS = 6  # then waits aside while the one with the way is near ...
NEAR_M = 1.5  # ... this near


@dataclass(frozen=True)
class Teammate:
    """A teammate as its traffic last said: where it is, where it stands next."""

    robot: int
    x: float
    y: float
    path: tuple[tuple[float, float], ...]
    heard_at: float
    yielding: bool = False  # it waits or steps aside for a teammate
    goal: tuple[float, float] | None = None  # where it is heading

    def places(self) -> list[tuple[float, float]]:
        """Where it is and where its next step puts it."""
        return [(self.x, self.y), *self.path[:1]]


def path_ahead(x: float, y: float, yaw: float, action: str, walking: bool) -> list[tuple[float, float]]:
    """Where a robot stands after its next steps: one forward step for
    `forward`, then (when it walks a path) more along its heading."""
    if action != "forward":
        return []
    dx, dy = FORWARD_M * math.cos(yaw), FORWARD_M * math.sin(yaw)
    return [(round(x + k * dx, 3), round(y + k * dy, 3)) for k in range(1, (PATH_POINTS if walking else 1) + 1)]


def step_aside(grid: PlanGrid, x: float, y: float, yaw: float, teammates: list[Teammate]) -> list[str]:
    """Turns, then two steps forward, to the free spot 0.5 m off that is
    farthest from the teammates' places and next steps (fewer turns break
    ties); nothing when no such spot is clear of them."""
    avoid = [p for t in teammates for p in (*t.places(), *t.path)]
    best: tuple[float, list[str]] | None = None
    for k in range(12):
        a = yaw + k * TURN_RAD
        pts = [(x + s * 0.125 * math.cos(a), y + s * 0.125 * math.sin(a)) for s in range(1, 5)]
        if any(grid.inside(*grid.cell(*p)) and not grid.can_pass(*grid.cell(*p)) for p in pts):
            continue
        clear = min((math.dist(pts[-1], p) for p in avoid), default=math.inf)
        if clear < CLEAR_M:
            continue
        turns = ["left"] * k if k <= 6 else ["right"] * (12 - k)
        score = min(clear, 2.0) - 0.1 * len(turns)
        if best is None or score > best[0]:
            best = (score, [*turns, "forward", "forward"])
    return [] if best is None else best[1]


class Avoidance:
    """The traffic rules of one robot. A part of `Agent`, over the state it declares (`AgentParts`)."""

    def __init__(self, agent: AgentParts):
        self.agent = agent
        self.waits = 0
        self.made_way: tuple[int, int] | None = None  # (the robot it stepped aside for, until which step)

    def heard(self) -> list[Teammate]:
        return self.agent.team.traffic()

    def blocker(self, x: float, y: float, yaw: float) -> Teammate | None:
        """The teammate a forward step from this pose would end too near."""
        nx, ny = x + FORWARD_M * math.cos(yaw), y + FORWARD_M * math.sin(yaw)
        for t in self.heard():
            if any(math.dist((nx, ny), p) < CLEAR_M for p in t.places()):
                return t
        return None

    def filter(self, action: str, mode: str) -> tuple[str, str]:
        """The action to take instead, when a teammate is in the way."""
        a = self.agent
        if action != "forward" or mode == "give_way":
            self.waits = 0
            return self._check_aside(action, mode)
        if self._waiting_aside():
            return "noop", "yield"
        t = self.blocker(*a.pose)
        if t is None:
            self.waits = 0
            return action, mode
        self.waits += 1
        a.stats.traffic_waits += 1
        limit = (YIELDING_WAITS if t.yielding else RIGHT_OF_WAY_WAITS) if a.id < t.robot else GIVE_WAY_WAITS
        if self.waits > limit:
            self.waits = 0
            aside = self._aside(t.robot)
            if aside is not None:
                return aside
        return "noop", "yield"

    def _check_aside(self, action: str, mode: str) -> tuple[str, str]:
        """A step of stepping aside: forward only where no teammate is."""
        if action == "forward" and self.blocker(*self.agent.pose) is not None:
            return "noop", "yield"
        return action, mode

    def _waiting_aside(self) -> bool:
        """Stepped aside: wait while the one it made way for is still near."""
        if self.made_way is None:
            return False
        rid, until = self.made_way
        a = self.agent
        near = [t for t in self.heard() if t.robot == rid and math.dist((t.x, t.y), a.pose[:2]) < NEAR_M]
        if a.step >= until or not near or a.queue and a.queue[0][1] == "give_way":
            if a.step >= until or not near:
                self.made_way = None
            return False
        return True

    def give_way(self) -> tuple[str, str] | None:
        """Holding still where a teammate's next steps go: step aside."""
        x, y, _ = self.agent.pose
        for t in self.heard():
            if any(math.dist((x, y), p) < CLEAR_M for p in t.path):
                return self._aside(t.robot)
        return None

    def _aside(self, rid: int) -> tuple[str, str] | None:
        a = self.agent
        plan = step_aside(a.exploration._grid(), *a.pose, self.heard())
        if not plan:
            return None
        a.stats.gave_way += 1
        self.made_way = (rid, a.step + len(plan) + AFTER_GIVE_WAY_STEPS)
        # Before whatever it had queued: it walks on to the same target after.
        a.queue[:0] = [(act, "give_way") for act in plan[1:]]
        return plan[0], "give_way"
