"""Exploration: frontiers, wandering when nothing is left, and collisions."""

from __future__ import annotations

import math
from collections.abc import Sequence

import cv2
import numpy as np

from camon.robot.fanout import PATH_NEARER_COST_M, heading_cost, nearer_by_path, taken_by_lower_id, teammate_fields
from camon.robot.motion import (
    POOL,
    TURN_RAD,
    PlanGrid,
    Step,
    build_grid,
    cost_field,
    distance_field,
    escape_plan,
    frontier_targets,
    next_action,
)
from camon.robot.perception.sharing import forget_borrowed
from camon.robot.state import AgentParts
from camon.robot.traffic import Teammate
from camon.robot.tuning import (
    FINE_STEPS,
    HOLD_RECHECK_STEPS,
    ROOM_DONE,
    TEAM_ROOM_NEAR_M,
    TEAM_ROOM_SEEN,
    TEAMMATE_NEARER_M,
    TEAMMATE_PENALTY_M,
    TURN_COST_M,
)

_BESIDE_M = 0.3  # a frontier off the grid is measured from the free cells this near it


class Exploration:
    """Exploring: frontiers, wandering, collisions. A part of `Agent`, over the state it declares
    (`AgentParts`)."""

    def __init__(self, agent: AgentParts):
        self.agent = agent

    def _wander_action(self) -> tuple[str, str]:
        """Nothing left to search that we know of: forgive the targets given
        up on, and meanwhile walk to a far part of the known floor, which
        shows the map from new angles. A robot is never idle."""
        self._forgive()
        grid = self._grid()
        a = self.agent
        if a._wander is None or math.dist(a._wander, a.pose[:2]) < 0.5 or a.step - a._wander_since > 60:
            cells = np.argwhere(grid.traversable)
            if len(cells) == 0:
                return "left", "wander"
            pick = cells[self.agent.rng.integers(len(cells), size=min(len(cells), 50))]
            far = max(pick, key=lambda rc: math.dist(grid.world(*rc), self.agent.pose[:2]))
            self.agent._wander, self.agent._wander_since = grid.world(*far), self.agent.step
        step = self._go(grid, self.agent._wander)
        if not step.reachable or step.reached or step.action == "noop":
            # Hemmed in where the planner sees no way: step to the open side.
            self.agent._wander = None
            self.agent.queue = [(a, "wander") for a in escape_plan(self.agent.rng, grid, *self.agent.pose)]
            return self.agent.queue.pop(0)
        return step.action, "wander"

    def _hold_action(self) -> tuple[str, str]:
        """Nothing left to search that this robot knows of: it holds still,
        since walking about only lengthens the team's path. Now and then it
        forgives the targets it gave up on and looks again."""
        aside = self.agent.avoidance.give_way()
        if aside is not None:
            return aside
        if self.agent.mode != "hold":
            self.agent._hold_since = self.agent.step
        elif self.agent.step - self.agent._hold_since >= HOLD_RECHECK_STEPS:
            self.agent._hold_since = self.agent.step
            self._forgive()
        return "noop", "hold"

    def _destination_action(self, point: tuple[float, float]) -> tuple[str, str]:
        """Walk to a given point and hold there (`Agent.destination`)."""
        step = self._go(self._grid(), point)
        if step.reached or not step.reachable:
            return self._hold_action()
        return step.action, "goto_point"

    def _forgive(self) -> None:
        forget_borrowed(self.agent.map)
        self.agent._bad_frontiers.clear()
        self.agent._fails.clear()
        self.agent.done_rooms = {r.id for r in self.agent.rooms.rooms.values() if r.explored >= ROOM_DONE}

    def _frontier_action(self, within: int | None = None) -> tuple[str, str]:
        grid = self._grid()
        heard = self.agent.team.traffic() if self.agent.explorer == "camon" else []
        if self.agent._frontier is not None and within is None and self.agent.step - self.agent._frontier_since < 40 \
                and not taken_by_lower_id(self.agent._frontier, self.agent.id, heard):
            step = self._go(grid, self.agent._frontier)
            if step.reachable and not step.reached:
                return step.action, "frontier"
        targets = frontier_targets(self.agent.map)
        if within is not None:
            targets = [t for t in targets if self._in_room(t[0], t[1], within)]
        if not targets:
            return "noop", "idle"
        dist = distance_field(grid.traversable, self._here(grid), grid.res)
        best = self._pick_frontier(grid, targets, dist, heard)
        if best is None and self._coarse_failed():
            return self._frontier_action(within)
        if best is None:
            # Neither grid finds a way, with no marks left to forget, to
            # frontiers whose own cells the grid cannot stand on (a start
            # between chairs and a wall: in seed 200 one robot of three held
            # still all episode): measured from the traversable cells within
            # 0.3 m of them, which is where `_go` walks to.
            k = 2 * round(_BESIDE_M / grid.res) + 1
            best = self._pick_frontier(grid, targets, cv2.erode(dist.astype(np.float32), np.ones((k, k), np.uint8)),
                                       heard)
        if best is None:
            return "noop", "idle"
        self.agent._frontier, self.agent._frontier_since = best, self.agent.step
        step = self._go(grid, best)
        if not step.reachable or step.reached:
            self.agent._frontier = None
            return ("left", "frontier") if not step.reached else ("noop", "idle")
        return step.action, "frontier"

    def _pick_frontier(self, grid: PlanGrid, targets: Sequence[tuple[float, float, int]], dist: np.ndarray,
                       heard: Sequence[Teammate]) -> tuple[float, float] | None:
        """The frontier of least cost: the way there and the turns to face
        it, less a little for its size, plus what the team's whereabouts add
        (camon.robot.fanout)."""
        covered = self._covered_by_team()
        headings = [t.goal for t in heard if t.goal is not None]
        fields = teammate_fields(grid, heard)
        best, best_cost = None, math.inf
        x, y, yaw = self.agent.pose
        for tx, ty, size in targets:
            tr, tc = grid.cell(tx, ty)
            d = float(dist[tr, tc]) if grid.inside(tr, tc) else math.inf
            if not math.isfinite(d) or d < 0.5 or any(math.dist((tx, ty), b) < 0.5 for b in self.agent._bad_frontiers):
                continue
            cost = d - 0.02 * min(size, 100) + max(heading_cost((tx, ty), headings),
                                                    self._teammate_cost(tx, ty, covered))
            if nearer_by_path((tr, tc), d, fields):
                cost += PATH_NEARER_COST_M
            # The turns to face it are steps too: of two frontiers about as
            # far, the one ahead (over a third of a team's steps were turns).
            cost += TURN_COST_M * round(abs(math.remainder(math.atan2(ty - y, tx - x) - yaw, 2 * math.pi)) / TURN_RAD)
            if cost < best_cost:
                best, best_cost = (tx, ty), cost
        return best

    def _covered_by_team(self) -> list[tuple[float, float]]:
        """Centroids of the rooms only teammates have mapped, mostly seen by them."""
        if self.agent.explorer != "camon":
            return []
        return [r.centroid for r in self.agent.team.unknown_rooms() if r.explored >= TEAM_ROOM_SEEN]

    def _teammate_cost(self, tx: float, ty: float, covered: Sequence[tuple[float, float]] = ()) -> float:
        """A frontier a teammate seen lately is nearer to will be its own
        (robots that start together and each take the nearest frontier walk
        the house as a pack, seeing the same floor); one next to a room the
        team's state says teammates have mostly seen (and this robot has not
        mapped) opens onto floor they covered."""
        mine = math.dist((tx, ty), self.agent.pose[:2]) - TEAMMATE_NEARER_M
        if any(math.dist((tx, ty), (ox, oy)) < mine for _, ox, oy in self.agent.teammates_seen):
            return TEAMMATE_PENALTY_M
        if any(math.dist((tx, ty), c) < TEAM_ROOM_NEAR_M for c in covered):
            return TEAMMATE_PENALTY_M
        return 0.0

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
        # Plain floats: a point from the grid or a room's centroid is numpy's, which the wire does not take.
        self.agent.heading = (round(float(point[0]), 2), round(float(point[1]), 2))
        x, y, _ = self.agent.pose
        return self._follow(next_action(grid, cost_field(grid, goal, (x, y)), *self.agent.pose, tolerance_m=0.3), None)

    def _grid(self, extra: Sequence[tuple[float, float]] = ()) -> PlanGrid:
        """The planning grid of this step (built once per step and target)."""
        fine = self.agent.step < self.agent._fine_until
        key = (self.agent.step, self.agent.map.version, int(self.agent._coll_marks), tuple(extra), fine)
        if self.agent._grid_key != key:
            self.agent._grid_cache = build_grid(self.agent.map, self.agent.collisions, extra=list(extra),
                                                pool=1 if fine else POOL)
            self.agent._grid_key = key
        return self.agent._grid_cache

    def _coarse_failed(self) -> bool:
        """A target the coarse grid finds no way to: plan on the map's own
        cells for a while (True: try again). When the fine grid finds none
        either and collision marks are on the map, the marks go (True: try
        again): a bump into a teammate out of view leaves a mark where
        nothing stands, and one in a doorway or a hallway shuts the robot
        in for good. A real low obstacle is bumped into and marked again."""
        if self.agent.step >= self.agent._fine_until:
            self.agent._fine_until = self.agent.step + FINE_STEPS
            self.agent.stats.fine_plans += 1
            return True
        if self.agent.collisions.any():
            self.agent.collisions[:] = False
            self.agent._coll_marks += 1  # a new planning grid
            self.agent.stats.marks_cleared += 1
            return True
        return False

    def _follow(self, step: Step, mode: str | None) -> Step:
        """Queue the actions a step commits to (a turn round a corner, then
        the step forward)."""
        if step.then:
            self.agent.queue = [(a, mode or "corner") for a in step.then]
        return step

    def _here(self, grid: PlanGrid) -> np.ndarray:
        """Planning cells to measure distances from: the traversable ones
        nearest the robot (within 0.3 m, else 0.5 or 0.8 m), or its own cell
        when none is."""
        x, y, _ = self.agent.pose
        r, c = grid.cell(x, y)
        here = np.zeros(grid.traversable.shape, bool)
        # Wider when a collision mark just ahead, dilated by the robot's
        # radius, covers the cells around it: from inside an obstacle every
        # distance would be infinite and the robot would think itself shut in.
        for within_m in (0.3, 0.5, 0.8):
            k = int(within_m / grid.res)
            r0, c0 = max(0, r - k), max(0, c - k)
            here[r0:r + k + 1, c0:c + k + 1] = True
            here &= grid.traversable
            if here.any():
                return here
        if grid.inside(r, c):
            here[r, c] = True
        return here

    def _in_room(self, x: float, y: float, room_id: int) -> bool:
        r, c = self.agent.map.world_to_cell(x, y)
        lab = self.agent._labels
        r0, r1 = max(0, int(r) - 3), min(lab.shape[0], int(r) + 4)
        c0, c1 = max(0, int(c) - 3), min(lab.shape[1], int(c) + 4)
        return bool((lab[r0:r1, c0:c1] == room_id + 1).any()) if lab.size else False

    def _sync_collisions(self) -> None:
        """Keep the collision marks aligned with the (growing) map."""
        if self.agent.collisions.shape == self.agent.map.shape:
            return
        grown = np.zeros(self.agent.map.shape, bool)
        if self.agent.collisions.size:
            dr = self.agent._coll_origin[0] - self.agent.map.origin[0]
            dc = self.agent._coll_origin[1] - self.agent.map.origin[1]
            h, w = self.agent.collisions.shape
            grown[dr:dr + h, dc:dc + w] = self.agent.collisions
        self.agent.collisions = grown
        self.agent._coll_origin = self.agent.map.origin

    def _mark_collision(self, x: float, y: float, yaw: float) -> None:
        # Something we could not see (too low, too near) is just ahead.
        for side in (-0.1, 0.0, 0.1):
            ax = x + 0.28 * math.cos(yaw) - side * math.sin(yaw)
            ay = y + 0.28 * math.sin(yaw) + side * math.cos(yaw)
            r, c = self.agent.map.world_to_cell(ax, ay)
            if 0 <= r < self.agent.collisions.shape[0] and 0 <= c < self.agent.collisions.shape[1]:
                self.agent.collisions[max(0, r - 1):r + 2, max(0, c - 1):c + 2] = True
        self.agent._frontier = None
        self.agent._coll_marks += 1
