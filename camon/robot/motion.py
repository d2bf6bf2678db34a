"""The robot's legs: where to go in a room, the mid-term goal along the
waypoint graph, and the Fast Marching Method for the path and the next
discrete action. Unknown space counts as free; collisions leave marks that
count as obstacles; being stuck is detected and escaped.

Planning runs on a 10 cm grid pooled from the 5 cm map (an obstacle in any of
the four cells blocks the coarse cell), cropped to the known area plus a
margin: FMM on it takes a few milliseconds.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import networkx as nx
import numpy as np
import skfmm

from camon.protocol import ROBOT_RADIUS
from camon.robot.perception.mapping import SemanticMap, cells_by_label

CLEARANCE = 0.04  # kept free around the robot's body on top of its radius
FORWARD_M = 0.25
TURN_RAD = math.radians(30.0)
HEADING_TOLERANCE = math.radians(16.0)  # a little over half a turn: never see-saw
POOL = 2  # map cells per planning cell along each axis
MARGIN_M = 1.5  # planning reaches this far beyond the known area


@dataclass
class PlanGrid:
    """Traversable cells at the planning resolution, and the mapping from world."""

    traversable: np.ndarray  # for planning: kept CLEARANCE off obstacles
    res: float
    ox: float  # world x of column 0's left edge
    oy: float
    passable: np.ndarray | None = None  # for single steps: the robot's body fits
    clearance: np.ndarray | None = None  # metres to the nearest obstacle

    def can_pass(self, r: int, c: int) -> bool:
        grid = self.passable if self.passable is not None else self.traversable
        return bool(grid[r, c])

    def cell(self, x: float, y: float) -> tuple[int, int]:
        return int(math.floor((y - self.oy) / self.res)), int(math.floor((x - self.ox) / self.res))

    def world(self, r: int, c: int) -> tuple[float, float]:
        return self.ox + (c + 0.5) * self.res, self.oy + (r + 0.5) * self.res

    def inside(self, r: int, c: int) -> bool:
        return 0 <= r < self.traversable.shape[0] and 0 <= c < self.traversable.shape[1]


def build_grid(smap: SemanticMap, collisions: np.ndarray | None = None, extra: Sequence[tuple[float, float]] = (),
               radius: float = ROBOT_RADIUS + CLEARANCE, pool: int = POOL) -> PlanGrid:
    """Obstacles (and collision marks) dilated by the robot's radius; unknown is free.
    `pool` 1 plans on the map's own cells: slower, but pooling loses up to a
    coarse cell of each gap, and a 0.6 m gap between a table and a cabinet
    closes at 10 cm."""
    box = smap.known_bbox() or (smap.shape[0] // 2, smap.shape[0] // 2 + 1, smap.shape[1] // 2,
                                smap.shape[1] // 2 + 1)
    m = int(MARGIN_M / smap.res)
    r0, r1 = max(0, box[0] - m), min(smap.shape[0], box[1] + m)
    c0, c1 = max(0, box[2] - m), min(smap.shape[1], box[3] + m)
    # Points that must be on the grid (a goal beyond the known area) widen it.
    for x, y in extra:
        r, c = smap.world_to_cell(x, y)
        r0, r1 = max(0, min(r0, int(r) - 4)), min(smap.shape[0], max(r1, int(r) + 5))
        c0, c1 = max(0, min(c0, int(c) - 4)), min(smap.shape[1], max(c1, int(c) + 5))
    # Whole planning cells only.
    r1 = r0 + (r1 - r0) // pool * pool
    c1 = c0 + (c1 - c0) // pool * pool
    obst = smap.obstacle[r0:r1, c0:c1]
    if collisions is not None:
        obst = obst | collisions[r0:r1, c0:c1]
    h, w = obst.shape
    # Max-pooling as pool*pool strided ORs: ten times faster than any(axis=(1, 3)).
    coarse = np.zeros((h // pool, w // pool), bool)
    for i in range(pool):
        for j in range(pool):
            coarse |= obst[i::pool, j::pool]
    res = smap.res * pool
    free = (~coarse).astype(np.uint8)
    dist = cv2.distanceTransform(free, cv2.DIST_L2, 5) * res if coarse.any() else np.full(coarse.shape, np.inf)
    # A cell centre is traversable when the nearest obstacle cell's edge is
    # farther than the radius (distanceTransform measures centre to centre).
    trav = dist > radius + 0.5 * res - 1e-6
    passable = dist > ROBOT_RADIUS + 0.5 * res - 1e-6
    ox, oy = smap.cell_to_world(r0, c0)
    return PlanGrid(trav, res, float(ox) - 0.5 * smap.res, float(oy) - 0.5 * smap.res, passable | trav,
                    np.minimum(dist, 10.0))


def distance_field(traversable: np.ndarray, goal: np.ndarray, res: float) -> np.ndarray:
    """Geodesic distance to the goal cells over traversable cells (FMM); inf
    where unreachable. Goal cells count even if not traversable."""
    if not goal.any():
        return np.full(traversable.shape, np.inf)
    phi = np.ma.MaskedArray(np.where(goal, -1.0, 1.0), mask=~(traversable | goal))
    try:
        d = skfmm.distance(phi, dx=res, order=1)
    except ValueError:  # the goal touches no traversable cell
        out = np.full(traversable.shape, np.inf)
        out[goal] = 0.0
        return out
    out = np.asarray(np.ma.filled(d, np.inf), dtype=np.float64) + 0.5 * res
    out[goal] = 0.0
    return out


def cost_field(grid: PlanGrid, goal: np.ndarray, start: tuple[float, float] | None = None) -> np.ndarray:
    """Like distance_field, but slower near obstacles (full speed from 0.5 m
    of clearance), so paths keep to the middle of free space and do not hug
    corners that a 30-degree turn cannot follow.

    With `start` (the robot's position, on a traversable cell), the march
    stops a little beyond the robot (a narrow band; cells outside it are
    inf), widened until the robot's cell is inside it. Fast marching settles cells in order of their
    time, so every cell inside the band has its exact value, and the path
    from the robot only ever descends: `next_action` gives the same step as
    on the whole field, at a fraction of the cost when the goal is near."""
    if grid.clearance is None or not goal.any():
        return distance_field(grid.traversable, goal, grid.res)
    speed = np.clip((grid.clearance - ROBOT_RADIUS) / 0.3, 0.25, 1.0)
    phi = np.ma.MaskedArray(np.where(goal, -1.0, 1.0), mask=~(grid.traversable | goal))
    band = None
    r, c = grid.cell(*start) if start is not None else (-1, -1)
    if grid.inside(r, c) and grid.traversable[r, c]:
        # (On a blocked cell next_action starts from its neighbours, over the
        # whole field: no band.)
        gr, gc = np.nonzero(goal)
        # Travel time is at least the straight distance (speed <= 1); the
        # first band allows some detour and the slow lanes by the walls.
        band = 2.0 * float(np.sqrt(np.min((gr - r) ** 2 + (gc - c) ** 2))) * grid.res + 1.0
    while True:
        try:
            if band is None:
                t = skfmm.travel_time(phi, speed, dx=grid.res, order=1)
            else:
                t = skfmm.travel_time(phi, speed, dx=grid.res, order=1, narrow=band)
        except ValueError:
            out = np.full(goal.shape, np.inf)
            out[goal] = 0.0
            return out
        out = np.asarray(np.ma.filled(t, np.inf), dtype=np.float64) + 0.5 * grid.res
        out[goal] = 0.0
        if band is None or np.isfinite(out[r, c]):
            return out
        band = None if band * 2 > grid.res * sum(goal.shape) * 4 else band * 2  # then the whole field


def descend(dist: np.ndarray, start: tuple[int, int], length_cells: int) -> list[tuple[int, int]]:
    """Follow the steepest descent of a distance field from start."""
    path = [start]
    r, c = start
    h, w = dist.shape
    for _ in range(length_cells):
        best, best_d = None, dist[r, c]
        for dr in (-1, 0, 1):
            for dc in (-1, 0, 1):
                if dr == 0 and dc == 0:
                    continue
                q = (r + dr, c + dc)
                if 0 <= q[0] < h and 0 <= q[1] < w and dist[q] < best_d:
                    best, best_d = q, dist[q]
        if best is None:
            break
        r, c = best
        path.append(best)
        if best_d == 0.0:
            break
    return path


def _angle(a: float) -> float:
    return math.atan2(math.sin(a), math.cos(a))


def turn_towards(yaw: float, heading: float) -> str | None:
    """The turn that brings yaw towards heading, or None when it is within tolerance."""
    err = _angle(heading - yaw)
    if abs(err) <= HEADING_TOLERANCE:
        return None
    return "left" if err > 0 else "right"


def line_passable(grid: PlanGrid, x0: float, y0: float, x1: float, y1: float) -> bool:
    n = max(2, int(math.dist((x0, y0), (x1, y1)) / (0.5 * grid.res)) + 1)
    for t in np.linspace(0.0, 1.0, n)[1:]:
        r, c = grid.cell(x0 + t * (x1 - x0), y0 + t * (y1 - y0))
        if grid.inside(r, c) and not grid.can_pass(r, c):
            return False
    return True


def forward_free(grid: PlanGrid, x: float, y: float, yaw: float) -> bool:
    """Whether one forward step stays on traversable cells (checked at 5 points)."""
    for t in np.linspace(0.25, 1.0, 4):
        r, c = grid.cell(x + t * FORWARD_M * math.cos(yaw), y + t * FORWARD_M * math.sin(yaw))
        if grid.inside(r, c) and not grid.can_pass(r, c):
            return False
    return True


@dataclass
class Step:
    action: str
    reached: bool = False
    reachable: bool = True
    distance: float = math.inf
    blocked: bool = False  # the next step is blocked: time for an escape
    then: list[str] | None = None  # actions committed to after this one


def next_action(grid: PlanGrid, dist: np.ndarray, x: float, y: float, yaw: float, tolerance_m: float = 0.2) -> Step:
    """The next discrete action along the FMM path to the goal of `dist`."""
    r, c = grid.cell(x, y)
    if not grid.inside(r, c):
        return Step("noop", reachable=False)
    here = dist[r, c]
    if not math.isfinite(here):
        # The robot's own cell may be blocked by a fresh mark: plan from the
        # best neighbour.
        win = dist[max(0, r - 2):r + 3, max(0, c - 2):c + 3]
        if not np.isfinite(win).any():
            return Step("noop", reachable=False)
        here = float(win[np.isfinite(win)].min())
    if here <= tolerance_m:
        return Step("noop", reached=True, distance=here)
    path = descend(dist, (r, c), int(0.6 / grid.res) + 1)
    if len(path) < 2:
        return Step("noop", reachable=False, distance=here)
    # Aim at the farthest point of the path that is in straight sight, so the
    # heading never cuts a corner the path goes round.
    tx, ty = grid.world(*path[1])
    for cell in reversed(path[1:]):
        px, py = grid.world(*cell)
        if line_passable(grid, x, y, px, py):
            tx, ty = px, py
            break
    heading = math.atan2(ty - y, tx - x)
    turn = turn_towards(yaw, heading)
    if turn is not None:
        return Step(turn, distance=here)
    if not forward_free(grid, x, y, yaw):
        # The straight step clips a corner of the path: turn to the nearest
        # heading that has a free step and is still roughly on the way, and
        # commit to it (turns then the step), so it cannot see-saw.
        for k in (1, -1, 2, -2):
            alt = yaw + k * TURN_RAD
            if forward_free(grid, x, y, alt) and abs(_angle(heading - alt)) <= math.radians(75):
                turn = "left" if k > 0 else "right"
                return Step(turn, distance=here, then=[turn] * (abs(k) - 1) + ["forward"])
        # Blocked along a planned path (a fresh obstacle): the caller decides.
        return Step("blocked", reachable=True, distance=here, blocked=True)
    return Step("forward", distance=here)


# ------------------------------------------------------------------ targets


def nearest_room_point(graph: nx.Graph, labels: np.ndarray, room_id: int, smap: SemanticMap,
                       x: float, y: float) -> tuple[float, float] | None:
    """The skeleton (Voronoi) point inside the room nearest to the robot: a
    waypoint-graph node whose cell is in the room, else the room's cell
    nearest to the robot."""
    best, best_d = None, math.inf
    for node, data in graph.nodes(data=True):
        rr, cc = data.get("cell", smap.world_to_cell(*node))
        if 0 <= rr < labels.shape[0] and 0 <= cc < labels.shape[1] and labels[rr, cc] == room_id + 1:
            d = math.dist(node, (x, y))
            if d < best_d:
                best, best_d = node, d
    if best is not None:
        return best
    cells = np.argwhere(labels == room_id + 1)
    if len(cells) == 0:
        return None
    wx, wy = smap.cell_to_world(cells[:, 0], cells[:, 1])
    i = int(np.argmin((wx - x) ** 2 + (wy - y) ** 2))
    return float(wx[i]), float(wy[i])


def midterm_goal(graph: nx.Graph, x: float, y: float, target: tuple[float, float],
                 min_ahead_m: float = 0.6) -> tuple[float, float]:
    """Dijkstra along the waypoint graph from the node nearest the robot to the
    node nearest the target; the first waypoint at least `min_ahead_m` away is
    the mid-term goal. Without a path on the graph, the target itself."""
    if graph.number_of_nodes() == 0:
        return target
    start = min(graph.nodes, key=lambda n: (n[0] - x) ** 2 + (n[1] - y) ** 2)
    end = min(graph.nodes, key=lambda n: (n[0] - target[0]) ** 2 + (n[1] - target[1]) ** 2)
    if math.dist(end, target) > 1.0:
        return target
    try:
        path = nx.dijkstra_path(graph, start, end, weight="length")
    except nx.NetworkXNoPath:
        return target
    for node in path:
        if math.dist(node, (x, y)) >= min_ahead_m:
            return node
    return target


def frontier_cells(smap: SemanticMap) -> np.ndarray:
    """Known free cells next to unknown ones (map frame)."""
    free = smap.free().astype(np.uint8)
    unknown = (~smap.known()).astype(np.uint8)
    near_unknown = cv2.dilate(unknown, np.ones((3, 3), np.uint8)).astype(bool)
    return free.astype(bool) & near_unknown


def frontier_targets(smap: SemanticMap, min_cells: int = 6) -> list[tuple[float, float, int]]:
    """Frontier clusters as (x, y, size), larger than min_cells."""
    f = frontier_cells(smap)
    n, lab, stats, cents = cv2.connectedComponentsWithStats(f.astype(np.uint8), connectivity=8)
    out = []
    by_label = cells_by_label(lab, n)
    for k in range(1, n):
        size = int(stats[k, cv2.CC_STAT_AREA])
        if size < min_cells:
            continue
        cells = by_label[k - 1]
        mid = cells[np.argmin(((cells - cells.mean(axis=0)) ** 2).sum(axis=1))]
        wx, wy = smap.cell_to_world(mid[0], mid[1])
        out.append((float(wx), float(wy), size))
    return out


# ------------------------------------------------------------------ stuck


class StuckDetector:
    """No progress (the pose barely moved over a window of steps while trying
    to move) or repeated collisions mean stuck."""

    def __init__(self, window: int = 16, min_move_m: float = 0.3, collisions: int = 3):
        self.window = window
        self.min_move_m = min_move_m
        self.collision_limit = collisions
        self.poses: deque = deque(maxlen=window)
        self.collided: deque = deque(maxlen=collisions)

    def reset(self) -> None:
        self.poses.clear()
        self.collided.clear()

    def update(self, x: float, y: float, collided: bool, moving: bool) -> bool:
        if not moving:
            self.poses.clear()
            return False
        self.poses.append((x, y))
        self.collided.append(collided)
        if len(self.collided) == self.collision_limit and all(self.collided):
            return True
        if len(self.poses) == self.window:
            xs = [p[0] for p in self.poses]
            ys = [p[1] for p in self.poses]
            if max(xs) - min(xs) < self.min_move_m and max(ys) - min(ys) < self.min_move_m:
                return True
        return False


def escape_plan(rng: np.random.Generator, grid: PlanGrid, x: float, y: float, yaw: float,
                bumped: Sequence[float] = ()) -> list[str]:
    """A way out: turn to the most open direction (of 12, but those in
    `bumped`, where a step from here ran into something), then two steps forward."""
    best_k, best_free = 0, -1.0
    for k in range(1, 12):
        a = yaw + k * TURN_RAD
        if any(abs(math.remainder(a - b, 2 * math.pi)) < 0.1 for b in bumped):
            continue
        free = 0.0
        for s in range(1, 9):
            r, c = grid.cell(x + s * 0.15 * math.cos(a), y + s * 0.15 * math.sin(a))
            if grid.inside(r, c) and not grid.can_pass(r, c):
                break
            free += 0.15
        # Prefer turning away from where we were heading, break ties at random.
        free += 0.01 * rng.random()
        if free > best_free:
            best_k, best_free = k, free
    turns = ["left"] * best_k if best_k <= 6 else ["right"] * (12 - best_k)
    return turns + ["forward", "forward"]


def back_out(yaw: float, came_yaw: float) -> list[str]:
    """Turns to face back along the robot's last step that moved it, then that
    step in reverse: the one way known to be free, since it just came by it
    (a way out by the map ran into what the map lacks, say a gap the coarse
    grid closes, and the next would too)."""
    k = round(_angle(came_yaw + math.pi - yaw) / TURN_RAD) % 12
    return [*(["left"] * k if k <= 6 else ["right"] * (12 - k)), "forward"]
