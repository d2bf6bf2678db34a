"""Where an episode starts and what it looks for: start poses and goals that
make the team search.

The robots start together in one room (spilling into its neighbours when it is
too small for the team). A goal category is eligible only when none of its
instances is in sight of any start: a segment from the start to its edge
that no wall blocks (furniture is taken as see-through, so this errs
towards "in sight"),
exact on the walls' rectangles, which covers the 12-frame panorama a robot
turns on the spot. At least half of
the goals should also lie two or more rooms (doors) away from every start.
Start rooms are tried in a seeded order until one allows all of that; where
none does (a 4-room house), the first room with enough goals out of sight is
taken, and the plan records how far each goal is.

A seed is one task at every team size up to PLAN_TEAM robots: the start
room, the goals and the first robots' starts are drawn for a team of
PLAN_TEAM (goals out of sight of all its starts), and a smaller team takes
the first of those starts. Drawn for the team at hand, only 24 of 60 seeds
had the same goals at 1 and 3 robots, so a speed-up "paired by seed"
compared different tasks. Where no room allows that (small houses), the
plan is drawn for the team at hand.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from camon.protocol.categories import HM3D_CATEGORIES
from sim_server.geometry import Rect, points_to_rects_distance, rects_array
from sim_server.houses import ROBOT_RADIUS, House, HouseObject

START_SPACING = 1.0  # metres between two robots' starts
PLAN_TEAM = 8  # the team an episode is drawn for (see the module text)


class EpisodeSamplingError(ValueError):
    """The house cannot host the episode asked for (too many robots or goals)."""


@dataclass(frozen=True)
class EpisodePlan:
    starts: list[tuple[float, float, int]]  # x, y, heading in 30-degree turns
    goals: list[str]
    start_rooms: list[int]
    # Per goal: door hops from the nearest start room to the nearest instance's room.
    goal_rooms_away: dict[str, int]


def _boundary_points(fp: Rect, step: float = 0.01) -> np.ndarray:
    """Points every `step` metres round a footprint's edge."""
    n_x = max(2, int(math.ceil(fp.w / step)) + 1)
    n_y = max(2, int(math.ceil(fp.h / step)) + 1)
    xs, ys = np.linspace(fp.x0, fp.x1, n_x), np.linspace(fp.y0, fp.y1, n_y)
    return np.concatenate([
        np.stack([xs, np.full(n_x, fp.y0)], 1), np.stack([xs, np.full(n_x, fp.y1)], 1),
        np.stack([np.full(n_y, fp.x0), ys], 1), np.stack([np.full(n_y, fp.x1), ys], 1),
    ])


def in_sight(house: House, x: float, y: float) -> set[int]:
    """Instances a camera at (x, y) could see by turning on the spot: those
    with a point of their footprint's edge joined to (x, y) by a segment that
    passes through no wall. Furniture does not block (the camera may see over
    it) and a segment that only grazes a wall's edge passes, so this errs
    towards "in sight"."""
    walls = rects_array(house.walls)
    out = set()
    for o in house.objects:
        pts = _boundary_points(o.footprint)
        dx, dy = pts[:, 0:1] - x, pts[:, 1:2] - y
        # Slab test of each segment against each wall: the parameter interval
        # inside the rectangle, open at both ends.
        with np.errstate(divide="ignore", invalid="ignore"):
            tx1, tx2 = (walls[None, :, 0] - x) / dx, (walls[None, :, 2] - x) / dx
            ty1, ty2 = (walls[None, :, 1] - y) / dy, (walls[None, :, 3] - y) / dy
        in_x = (walls[None, :, 0] < x) & (x < walls[None, :, 2])
        in_y = (walls[None, :, 1] < y) & (y < walls[None, :, 3])
        lo_x = np.where(dx == 0, np.where(in_x, -np.inf, np.inf), np.minimum(tx1, tx2))
        hi_x = np.where(dx == 0, np.where(in_x, np.inf, -np.inf), np.maximum(tx1, tx2))
        lo_y = np.where(dy == 0, np.where(in_y, -np.inf, np.inf), np.minimum(ty1, ty2))
        hi_y = np.where(dy == 0, np.where(in_y, np.inf, -np.inf), np.maximum(ty1, ty2))
        lo = np.maximum(np.maximum(lo_x, lo_y), 0.0)
        hi = np.minimum(np.minimum(hi_x, hi_y), 1.0)
        blocked = (lo < hi).any(axis=1)
        if not blocked.all():
            out.add(o.instance)
    return out


def room_hops(house: House) -> dict[int, dict[int, int]]:
    """Door hops between every pair of rooms."""
    adj: dict[int, set[int]] = {r.id: set() for r in house.rooms}
    for d in house.doors:
        a, b = d.rooms
        adj[a].add(b)
        adj[b].add(a)
    out = {}
    for src in adj:
        dist, frontier = {src: 0}, [src]
        while frontier:
            nxt = []
            for a in frontier:
                for b in adj[a]:
                    if b not in dist:
                        dist[b] = dist[a] + 1
                        nxt.append(b)
            frontier = nxt
        out[src] = dist
    return out


def _room_cells(house: House, room_ids: list[int]) -> np.ndarray:
    spec = house.grid_spec()
    mask = np.zeros(spec.shape, dtype=bool)
    for rid in room_ids:
        mask[spec.rect_slice(house.rooms[rid].interior)] = True
    return np.argwhere(mask & house.reachable())


def _place_starts(house: House, room: int, hops: dict[int, dict[int, int]], n: int,
                  rng: np.random.Generator) -> list[tuple[float, float, int]]:
    """Up to n starts in the room and its neighbours. Each is accepted in the
    order the generator draws, whatever n is, so fewer robots get the first
    of a larger team's starts."""
    spec = house.grid_spec()
    obstacles = house.obstacle_array()
    # The start room first, then its neighbours, for a team too big for it.
    rings = sorted({h for h in hops[room].values()})
    starts: list[tuple[float, float, int]] = []
    for ring in rings[:2]:
        cells = _room_cells(house, [r for r, h in hops[room].items() if h == ring])
        for idx in rng.permutation(len(cells)):
            x, y = spec.to_world(*map(int, cells[int(idx)]))
            # Clear of furniture by more than the robot radius: the first turn never hugs a wall.
            if float(points_to_rects_distance(np.array([x]), np.array([y]), obstacles)[0]) < ROBOT_RADIUS + 0.05:
                continue
            if any(math.hypot(x - sx, y - sy) < START_SPACING for sx, sy, _ in starts):
                continue
            starts.append((round(x, 3), round(y, 3), int(rng.integers(12))))
            if len(starts) == n:
                return starts
    return starts


def _ranked(pool: list[str], rng: np.random.Generator) -> list[str]:
    """A seeded shuffle with HM3D's categories first, as in the benchmark."""
    order = [pool[int(i)] for i in rng.permutation(len(pool))]
    return [c for c in order if c in HM3D_CATEGORIES] + [c for c in order if c not in HM3D_CATEGORIES]


def sample_episode(house: House, n_robots: int, n_goals: int, rng: np.random.Generator) -> EpisodePlan:
    """Start poses and goals for an episode in `house` (see the module text)."""
    base = int(rng.integers(2**62))
    hops = room_hops(house)
    reachable = [o for o in house.objects if house.is_reachable(o)]
    sight: dict[tuple[float, float], set[int]] = {}  # both passes draw the same starts first
    for team in dict.fromkeys((max(n_robots, PLAN_TEAM), n_robots)):
        plan = _sample(house, hops, reachable, sight, n_robots, team, n_goals, base)
        if plan is not None:
            return plan
    raise EpisodeSamplingError(
        f"house {house.seed} ({len(house.rooms)} rooms) has no start room that fits {n_robots} robots with "
        f"{n_goals} goals out of sight ({(n_goals + 1) // 2} of them two or more rooms away); "
        "try fewer robots or goals, a larger --house, or another seed")


def _sample(house: House, hops: dict[int, dict[int, int]], reachable: list[HouseObject],
            sight: dict[tuple[float, float], set[int]], n_robots: int, team: int, n_goals: int,
            base: int) -> EpisodePlan | None:
    """The plan of a team of `team` robots (None: no room allows one), its
    first n_robots starts taken. Each draw has its own generator, so that
    the number of robots placed changes none of the others."""
    categories = sorted({o.category for o in reachable})
    need_far = (n_goals + 1) // 2

    def rooms_of(starts: list[tuple[float, float, int]]) -> list[int]:
        return sorted({r.id for x, y, _ in starts if (r := house.room_at(x, y)) is not None})

    def hops_from(rooms: list[int], c: str) -> int:
        return min(hops[s].get(o.room, 99) for s in rooms for o in reachable if o.category == c)

    best: EpisodePlan | None = None
    for room in (int(r) for r in np.random.default_rng([base, 0]).permutation(len(house.rooms))):
        drawn = _place_starts(house, room, hops, team, np.random.default_rng([base, 1, room]))
        if len(drawn) < team:
            continue
        team_rooms = rooms_of(drawn)
        for x, y, _ in drawn:
            if (x, y) not in sight:
                sight[(x, y)] = in_sight(house, x, y)
        seen = set().union(*(sight[(x, y)] for x, y, _ in drawn))
        seen_cats = {o.category for o in house.objects if o.instance in seen}
        eligible = [c for c in categories if c not in seen_cats]
        if len(eligible) < n_goals:
            continue
        far = [c for c in eligible if hops_from(team_rooms, c) >= 2]
        pick = np.random.default_rng([base, 2, room])
        goals = _ranked(far, pick)[:need_far]
        goals += [c for c in _ranked(eligible, pick) if c not in goals][: n_goals - len(goals)]
        starts = drawn[:n_robots]
        start_rooms = rooms_of(starts)
        plan = EpisodePlan(starts, goals, start_rooms, {c: hops_from(start_rooms, c) for c in goals})
        if len(far) >= need_far:
            return plan
        # Out of sight but too near: keep the first such plan in case no room does better.
        best = best or plan
    return best
