"""A seeded procedural house generator.

A house is a rectangle cut by binary space partition into 4 to 10 rooms, with
walls on every room boundary, a door (0.9-1.2 m) on each edge of a random
spanning tree of the room adjacency graph (plus a few extra doors), and
furniture placed by room-type priors. Only NumPy's PCG64 generator draws the
random numbers, so a seed gives the same house on any machine.

Every object is a few axis-aligned boxes or cylinders, so the 2D geometry
(collisions, distances, the ground-truth grid) is exact rectangles.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from camon.protocol import HOUSE_SIZES, ROBOT_RADIUS
from camon.protocol.categories import ROOM_TYPES
from sim_server.geometry import (
    GridSpec,
    Rect,
    largest_component,
    points_to_rects_distance,
    rects_array,
    traversable_grid,
)

WALL_HEIGHT = 2.5
MIN_ROOM_SIDE = 2.6
DOOR_MIN, DOOR_MAX = 0.9, 1.2
# `found` succeeds within 1.0 m; an object counts as reachable when a free
# robot position lies a safe margin inside that radius.
REACH_RADIUS = 0.85


class HouseGenerationError(RuntimeError):
    """No valid house could be generated for a seed (should not happen)."""


@dataclass(frozen=True)
class Part:
    """One MuJoCo geom: a box (half sizes hx, hy, hz) or a vertical cylinder
    (radius hx, half height hz), centred at (x, y, z)."""

    shape: str
    x: float
    y: float
    z: float
    hx: float
    hy: float
    hz: float
    rgba: tuple[float, float, float, float]


@dataclass(frozen=True)
class Room:
    id: int
    type: str
    rect: Rect  # on the wall centre lines
    interior: Rect  # free of walls


@dataclass(frozen=True)
class Door:
    id: int
    x: float
    y: float
    width: float
    vertical: bool  # the wall it cuts runs along y
    rooms: tuple[int, int]

    @property
    def gap(self) -> Rect:
        """The opening's floor rectangle, through the wall."""
        half = 0.5 * self.width
        if self.vertical:
            return Rect(self.x - 0.1, self.y - half, self.x + 0.1, self.y + half)
        return Rect(self.x - half, self.y - 0.1, self.x + half, self.y + 0.1)

    def clearance(self, depth: float = 1.0) -> Rect:
        """The area on both sides of the door that furniture must keep clear."""
        half = 0.5 * self.width + 0.2
        if self.vertical:
            return Rect(self.x - depth, self.y - half, self.x + depth, self.y + half)
        return Rect(self.x - half, self.y - depth, self.x + half, self.y + depth)


@dataclass(frozen=True)
class HouseObject:
    instance: int  # 1-based, unique in the house
    category: str
    room: int
    footprint: Rect
    height: float
    parts: tuple[Part, ...]
    support: int | None = None  # instance it stands on (a laptop on a desk)
    facing: int = 0  # k: its front faces +y rotated by k * 90 degrees


@dataclass
class House:
    seed: int
    bounds: Rect
    wall_thickness: float
    rooms: list[Room]
    doors: list[Door]
    walls: list[Rect]
    objects: list[HouseObject]
    _cache: dict = field(default_factory=dict, repr=False, compare=False)

    def floor_obstacles(self) -> list[Rect]:
        """Footprints that block a robot: walls and furniture on the floor."""
        return self.walls + [o.footprint for o in self.objects if o.support is None]

    def obstacle_array(self) -> np.ndarray:
        if "obstacles" not in self._cache:
            self._cache["obstacles"] = rects_array(self.floor_obstacles())
        return self._cache["obstacles"]

    def grid_spec(self) -> GridSpec:
        return GridSpec.covering(self.bounds)

    def traversable(self, radius: float = ROBOT_RADIUS) -> np.ndarray:
        """Ground-truth grid of the positions a robot centre can take."""
        key = ("traversable", radius)
        if key not in self._cache:
            spec = self.grid_spec()
            occ = spec.rasterize(self.floor_obstacles())
            self._cache[key] = traversable_grid(spec, occ, radius)
        return self._cache[key]

    def reachable(self, radius: float = ROBOT_RADIUS) -> np.ndarray:
        """The connected free region every robot starts in."""
        key = ("reachable", radius)
        if key not in self._cache:
            self._cache[key] = largest_component(self.traversable(radius))
        return self._cache[key]

    def room_at(self, x: float, y: float) -> Room | None:
        for room in self.rooms:
            if room.rect.contains(x, y):
                return room
        return None

    def objects_of(self, category: str) -> list[HouseObject]:
        return [o for o in self.objects if o.category == category]

    def categories(self) -> list[str]:
        return sorted({o.category for o in self.objects})

    def reach_region(self, obj: HouseObject, radius: float = REACH_RADIUS) -> np.ndarray:
        """Reachable cells from which the object is within `radius` with no
        wall between (a `found` needs the object in view: through a wall it
        is near but never found)."""
        key = ("reach", obj.instance, radius)
        if key in self._cache:
            return self._cache[key]
        spec = self.grid_spec()
        sl = spec.rect_slice(obj.footprint.inflate(radius + spec.res))
        xs, ys = spec.cell_centres()
        px, py = xs[sl], ys[sl]
        fp = obj.footprint
        d = points_to_rects_distance(px, py, rects_array([fp]))
        near = (d <= radius) & self.reachable()[sl]
        # The segment from each cell to the footprint's nearest point must miss every wall.
        qx, qy = np.clip(px, fp.x0, fp.x1), np.clip(py, fp.y0, fp.y1)
        # Every segment lies in the box of its cells and the footprint: a
        # wall that misses the box (closed) is at a positive distance from all.
        walls = rects_array(self.walls)
        bx0, by0 = min(px.min(initial=fp.x0), fp.x0), min(py.min(initial=fp.y0), fp.y0)
        bx1, by1 = max(px.max(initial=fp.x1), fp.x1), max(py.max(initial=fp.y1), fp.y1)
        walls = walls[(walls[:, 0] <= bx1) & (walls[:, 2] >= bx0) & (walls[:, 1] <= by1) & (walls[:, 3] >= by0)]
        clear = np.ones_like(near)
        for t in np.linspace(0.0, 1.0, 12):
            clear &= points_to_rects_distance(px + t * (qx - px), py + t * (qy - py), walls) > 0.0
        region = np.zeros(spec.shape, dtype=bool)
        region[sl] = near & clear
        self._cache[key] = region
        return region

    def is_reachable(self, obj: HouseObject) -> bool:
        return bool(self.reach_region(obj).any())

    def summary(self) -> dict:
        """A JSON-friendly description (rooms, doors, objects) for clients."""
        return {
            "seed": self.seed,
            "bounds": list(self.bounds.as_tuple()),
            "rooms": [{"id": r.id, "type": r.type, "rect": list(r.rect.as_tuple())} for r in self.rooms],
            "doors": [{"id": d.id, "x": d.x, "y": d.y, "width": d.width, "rooms": list(d.rooms)} for d in self.doors],
            "objects": [
                {"instance": o.instance, "category": o.category, "room": o.room,
                 "footprint": list(o.footprint.as_tuple())}
                for o in self.objects
            ],
        }


# ---------------------------------------------------------------- furniture

# Each category: size along the wall (w), depth into the room (d), height (h),
# and a colour. Parts are built in a local frame where the footprint is
# [-w/2, w/2] x [-d/2, d/2] and the object's front faces +y.
_COLOURS: dict[str, tuple[float, float, float, float]] = {
    "chair": (0.55, 0.33, 0.18, 1),
    "bed": (0.35, 0.45, 0.75, 1),
    "plant": (0.20, 0.62, 0.22, 1),
    "toilet": (0.95, 0.95, 0.97, 1),
    "tv_monitor": (0.08, 0.08, 0.10, 1),
    "sofa": (0.60, 0.20, 0.25, 1),
    "sink": (0.85, 0.88, 0.92, 1),
    "bathtub": (0.92, 0.94, 0.96, 1),
    "refrigerator": (0.80, 0.82, 0.85, 1),
    "oven": (0.25, 0.25, 0.28, 1),
    "microwave": (0.55, 0.55, 0.60, 1),
    "dining_table": (0.50, 0.35, 0.20, 1),
    "desk": (0.70, 0.60, 0.45, 1),
    "laptop": (0.30, 0.30, 0.35, 1),
    "bookshelf": (0.45, 0.28, 0.15, 1),
    "nightstand": (0.62, 0.45, 0.30, 1),
    "wardrobe": (0.75, 0.70, 0.62, 1),
    "washing_machine": (0.97, 0.97, 0.97, 1),
    "cabinet": (0.66, 0.52, 0.40, 1),
    "coffee_table": (0.40, 0.30, 0.22, 1),
}

_SIZES: dict[str, tuple[float, float, float]] = {
    "chair": (0.45, 0.45, 0.90),
    "bed": (1.50, 2.00, 1.00),
    "plant": (0.45, 0.45, 1.00),
    "toilet": (0.40, 0.65, 0.80),
    "tv_monitor": (1.00, 0.20, 0.62),
    "sofa": (2.00, 0.90, 0.85),
    "sink": (0.60, 0.45, 0.90),
    "bathtub": (1.70, 0.75, 0.55),
    "refrigerator": (0.70, 0.70, 1.80),
    "oven": (0.60, 0.60, 0.90),
    "microwave": (0.50, 0.35, 0.30),
    "dining_table": (1.60, 0.90, 0.76),
    "desk": (1.20, 0.60, 0.76),
    "laptop": (0.34, 0.26, 0.24),
    "bookshelf": (0.90, 0.32, 1.80),
    "nightstand": (0.45, 0.40, 0.55),
    "wardrobe": (1.00, 0.60, 2.00),
    "washing_machine": (0.60, 0.60, 0.85),
    "cabinet": (1.00, 0.45, 0.55),
    "coffee_table": (1.00, 0.55, 0.42),
}

_WHITE = (0.96, 0.96, 0.96, 1.0)
_DARK = (0.12, 0.12, 0.14, 1.0)


def _shade(rgba: tuple[float, float, float, float], f: float) -> tuple[float, float, float, float]:
    return (min(1.0, rgba[0] * f), min(1.0, rgba[1] * f), min(1.0, rgba[2] * f), rgba[3])


def _local_parts(category: str) -> list[tuple[str, float, float, float, float, float, float, tuple]]:
    """(shape, x, y, z0, hx, hy, z1, rgba) in the local frame; z0/z1 bottom/top."""
    w, d, h = _SIZES[category]
    c = _COLOURS[category]
    hw, hd = w / 2, d / 2
    box = "box"
    if category == "chair":
        return [
            (box, 0, 0, 0.0, 0.04, 0.04, 0.42, _shade(c, 0.7)),
            (box, 0, 0, 0.42, hw, hd, 0.47, c),
            (box, 0, -hd + 0.03, 0.47, hw, 0.03, h, c),
        ]
    if category == "bed":
        return [
            (box, 0, 0.05, 0.0, hw, hd - 0.05, 0.50, c),
            (box, 0, -hd + 0.05, 0.0, hw, 0.05, h, _shade(c, 0.6)),
            (box, 0, -hd + 0.35, 0.50, hw - 0.1, 0.2, 0.60, _WHITE),
        ]
    if category == "plant":
        return [
            ("cylinder", 0, 0, 0.0, 0.16, 0.16, 0.35, (0.55, 0.30, 0.15, 1)),
            ("cylinder", 0, 0, 0.35, hw, hw, h, c),
        ]
    if category == "toilet":
        return [
            (box, 0, 0.08, 0.0, 0.19, 0.24, 0.42, c),
            (box, 0, -hd + 0.09, 0.0, hw, 0.09, h, c),
        ]
    if category == "tv_monitor":
        return [
            (box, 0, 0, 0.0, 0.12, 0.08, 0.06, _DARK),
            (box, 0, 0, 0.06, hw, 0.03, h, c),
        ]
    if category == "sofa":
        return [
            (box, 0, 0.05, 0.0, hw, hd - 0.05, 0.45, c),
            (box, 0, -hd + 0.1, 0.0, hw, 0.1, h, _shade(c, 0.8)),
            (box, -hw + 0.1, 0.05, 0.0, 0.1, hd - 0.05, 0.62, _shade(c, 0.8)),
            (box, hw - 0.1, 0.05, 0.0, 0.1, hd - 0.05, 0.62, _shade(c, 0.8)),
        ]
    if category == "sink":
        return [
            (box, 0, 0, 0.0, hw, hd, 0.80, (0.55, 0.45, 0.38, 1)),
            (box, 0, 0.03, 0.80, hw - 0.05, hd - 0.08, h, c),
        ]
    if category == "dining_table" or category == "desk" or category == "coffee_table":
        legs = [(sx * (hw - 0.05), sy * (hd - 0.05)) for sx in (-1, 1) for sy in (-1, 1)]
        top0 = h - 0.04
        return [(box, lx, ly, 0.0, 0.03, 0.03, top0, _shade(c, 0.7)) for lx, ly in legs] + [
            (box, 0, 0, top0, hw, hd, h, c)
        ]
    if category == "laptop":
        return [
            (box, 0, 0.02, 0.0, hw, hd - 0.02, 0.02, c),
            (box, 0, -hd + 0.01, 0.02, hw, 0.01, h, _DARK),
        ]
    if category == "refrigerator":
        return [
            (box, 0, 0, 0.0, hw, hd, h, c),
            (box, hw - 0.08, hd, 0.9, 0.02, 0.02, 1.5, _DARK),
        ]
    if category == "oven":
        return [
            (box, 0, 0, 0.0, hw, hd, h, c),
            (box, 0, hd, 0.25, hw - 0.08, 0.01, 0.65, (0.05, 0.05, 0.05, 1)),
        ]
    if category == "washing_machine":
        return [
            (box, 0, 0, 0.0, hw, hd, h, c),
            ("cylinder", 0, hd - 0.01, 0.30, 0.18, 0.18, 0.32, (0.3, 0.35, 0.45, 1)),
        ]
    if category == "microwave":
        return [
            (box, 0, 0, 0.0, hw, hd, h, c),
            (box, -0.05, hd, 0.05, hw - 0.12, 0.01, h - 0.05, _DARK),
        ]
    return [(box, 0, 0, 0.0, hw, hd, h, c)]


def _make_object(
    instance: int, category: str, room: int, cx: float, cy: float, k: int, z0: float = 0.0, support: int | None = None
) -> HouseObject:
    """Place a category's parts at (cx, cy) rotated by k * 90 degrees."""
    w, d, h = _SIZES[category]
    parts = []
    for shape, lx, ly, b, hx, hy, t, rgba in _local_parts(category):
        # Rotation by k*90 deg counter-clockwise; half sizes swap on odd k.
        for _ in range(k % 4):
            lx, ly = -ly, lx
        if k % 2:
            hx, hy = hy, hx
        if shape == "cylinder":
            hy = hx
        parts.append(Part(shape, cx + lx, cy + ly, z0 + 0.5 * (b + t), hx, hy, 0.5 * (t - b), rgba))
    fw, fd = (d, w) if k % 2 else (w, d)
    fp = Rect(cx - fw / 2, cy - fd / 2, cx + fw / 2, cy + fd / 2)
    return HouseObject(instance, category, room, fp, z0 + h, tuple(parts), support, k % 4)


# Room-type priors: (category, probability, min count, max count, placement).
# placement: "wall" (back against a wall), "centre", or "on:<category>".
_PRIORS: dict[str, list[tuple[str, float, int, int, str]]] = {
    "living_room": [
        ("sofa", 0.95, 1, 1, "wall"),
        ("cabinet", 0.85, 1, 1, "wall"),
        ("tv_monitor", 0.9, 1, 1, "on:cabinet"),
        ("coffee_table", 0.7, 1, 1, "centre"),
        ("plant", 0.75, 1, 2, "wall"),
        ("bookshelf", 0.4, 1, 1, "wall"),
        ("chair", 0.5, 1, 2, "wall"),
    ],
    "kitchen": [
        ("refrigerator", 0.95, 1, 1, "wall"),
        ("oven", 0.9, 1, 1, "wall"),
        ("sink", 0.85, 1, 1, "wall"),
        ("cabinet", 0.75, 1, 1, "wall"),
        ("microwave", 0.85, 1, 1, "on:cabinet"),
        ("dining_table", 0.3, 1, 1, "centre"),
        ("plant", 0.2, 1, 1, "wall"),
    ],
    "dining_room": [
        ("dining_table", 1.0, 1, 1, "centre"),
        ("chair", 1.0, 2, 6, "around:dining_table"),
        ("plant", 0.5, 1, 2, "wall"),
        ("cabinet", 0.4, 1, 1, "wall"),
    ],
    "bedroom": [
        ("bed", 1.0, 1, 1, "wall"),
        ("nightstand", 0.8, 1, 2, "beside:bed"),
        ("wardrobe", 0.7, 1, 1, "wall"),
        ("cabinet", 0.3, 1, 1, "wall"),
        ("tv_monitor", 0.8, 1, 1, "on:cabinet"),
        ("desk", 0.25, 1, 1, "wall"),
        ("laptop", 0.8, 1, 1, "on:desk"),
        ("plant", 0.3, 1, 1, "wall"),
        ("chair", 0.3, 1, 1, "wall"),
    ],
    "bathroom": [
        ("toilet", 0.95, 1, 1, "wall"),
        ("sink", 0.95, 1, 1, "wall"),
        ("bathtub", 0.6, 1, 1, "wall"),
        ("washing_machine", 0.3, 1, 1, "wall"),
        ("plant", 0.1, 1, 1, "wall"),
    ],
    "office": [
        ("desk", 1.0, 1, 1, "wall"),
        ("chair", 0.9, 1, 1, "front:desk"),
        ("laptop", 0.85, 1, 1, "on:desk"),
        ("bookshelf", 0.8, 1, 2, "wall"),
        ("plant", 0.5, 1, 1, "wall"),
        ("cabinet", 0.3, 1, 1, "wall"),
        ("tv_monitor", 0.6, 1, 1, "on:cabinet"),
    ],
    "hallway": [
        ("plant", 0.5, 1, 2, "wall"),
        ("cabinet", 0.3, 1, 1, "wall"),
        ("bookshelf", 0.2, 1, 1, "wall"),
        ("washing_machine", 0.15, 1, 1, "wall"),
    ],
}


# ---------------------------------------------------------------- layout


def _split(rng: np.random.Generator, n: int, width: float, height: float) -> list[Rect] | None:
    rects = [Rect(0.0, 0.0, width, height)]
    while len(rects) < n:
        candidates = [i for i, r in enumerate(rects) if max(r.w, r.h) >= 2 * MIN_ROOM_SIDE]
        if not candidates:
            return None
        i = max(candidates, key=lambda j: (rects[j].area, -j))
        r = rects.pop(i)
        vertical = r.w >= r.h
        length = r.w if vertical else r.h
        lo = MIN_ROOM_SIDE / length
        frac = float(rng.uniform(max(0.36, lo), min(0.64, 1 - lo)))
        cut = round((r.x0 if vertical else r.y0) + frac * length, 2)
        if vertical:
            rects += [Rect(r.x0, r.y0, cut, r.y1), Rect(cut, r.y0, r.x1, r.y1)]
        else:
            rects += [Rect(r.x0, r.y0, r.x1, cut), Rect(r.x0, cut, r.x1, r.y1)]
    rects.sort(key=lambda r: (round(r.y0, 3), round(r.x0, 3)))
    return rects


def _shared_edges(rects: list[Rect], min_overlap: float) -> list[tuple[int, int, bool, float, float, float]]:
    """(i, j, vertical, coord, lo, hi) for room pairs that share a wall."""
    out = []
    for i, a in enumerate(rects):
        for j in range(i + 1, len(rects)):
            b = rects[j]
            for vertical, ca, cb, lo, hi in (
                (True, a.x1, b.x0, max(a.y0, b.y0), min(a.y1, b.y1)),
                (True, b.x1, a.x0, max(a.y0, b.y0), min(a.y1, b.y1)),
                (False, a.y1, b.y0, max(a.x0, b.x0), min(a.x1, b.x1)),
                (False, b.y1, a.y0, max(a.x0, b.x0), min(a.x1, b.x1)),
            ):
                if abs(ca - cb) < 1e-6 and hi - lo >= min_overlap:
                    out.append((i, j, vertical, ca, lo, hi))
    return out


# Room types beyond the first ten, for houses along corridors.
_MORE_ROOMS = ["bedroom", "office", "bathroom", "bedroom", "living_room", "dining_room", "kitchen"]


def _assign_types(rng: np.random.Generator, rects: list[Rect], hallways: set[int] | None = None) -> list[str]:
    n = len(rects)
    types: list[str | None] = [None] * n
    free = set(range(n))

    def take(idx: int, t: str) -> None:
        types[idx] = t
        free.discard(idx)

    if hallways:
        for i in sorted(hallways):
            take(i, "hallway")
        base = ["living_room", "kitchen", "bedroom", "bathroom", "dining_room", "bedroom", "office", "bathroom",
                "bedroom"]
        wanted = (base + _MORE_ROOMS * 4)[: len(free)]
    else:
        wanted = ["living_room", "kitchen", "bedroom", "bathroom", "dining_room", "bedroom", "office", "hallway",
                  "bathroom", "bedroom"][:n]
    by_area = sorted(range(n), key=lambda i: rects[i].area)
    for _ in range(wanted.count("bathroom")):
        take(next(i for i in by_area if i in free), "bathroom")
    if "hallway" in wanted:
        take(max(free, key=lambda i: max(rects[i].w, rects[i].h) / min(rects[i].w, rects[i].h)), "hallway")
    take(max(free, key=lambda i: rects[i].area), "living_room")
    rest = [t for t in wanted if t not in ("bathroom", "hallway")]
    rest.remove("living_room")
    order = sorted(free)
    rng.shuffle(order)
    for i, t in zip(order, rest, strict=False):
        take(i, t)
    assert all(t in ROOM_TYPES for t in types)
    return [t for t in types if t is not None]


def _walls(rects: list[Rect], doors: list[Door], t: float) -> list[Rect]:
    # Every room edge is a wall line; merge collinear overlapping pieces, then
    # cut the door openings out of them.
    lines: dict[tuple[bool, float], list[tuple[float, float]]] = {}
    for r in rects:
        for vertical, c, lo, hi in ((True, r.x0, r.y0, r.y1), (True, r.x1, r.y0, r.y1),
                                     (False, r.y0, r.x0, r.x1), (False, r.y1, r.x0, r.x1)):
            lines.setdefault((vertical, round(c, 4)), []).append((lo, hi))
    walls = []
    for (vertical, c), spans in sorted(lines.items()):
        spans.sort()
        merged = [list(spans[0])]
        for lo, hi in spans[1:]:
            if lo <= merged[-1][1] + 1e-6:
                merged[-1][1] = max(merged[-1][1], hi)
            else:
                merged.append([lo, hi])
        cuts = sorted(
            ((d.y if vertical else d.x) - d.width / 2, (d.y if vertical else d.x) + d.width / 2)
            for d in doors
            if d.vertical == vertical and abs((d.x if vertical else d.y) - c) < 1e-6
        )
        for lo, hi in merged:
            pieces = []
            start, start_is_end = lo, True
            for a, b in cuts:
                if a >= lo and b <= hi:
                    pieces.append((start, a, start_is_end, False))
                    start, start_is_end = b, False
            pieces.append((start, hi, start_is_end, True))
            for a, b, ext_a, ext_b in pieces:
                # Extend ends at corners by half a thickness to close them,
                # but never into a door opening.
                a -= t / 2 if ext_a else 0.0
                b += t / 2 if ext_b else 0.0
                if b - a < 1e-3:
                    continue
                if vertical:
                    walls.append(Rect(c - t / 2, a, c + t / 2, b))
                else:
                    walls.append(Rect(a, c - t / 2, b, c + t / 2))
    return walls


class _Placer:
    """Furniture placement inside one house, checking clearances."""

    def __init__(self, rng: np.random.Generator, house_doors: list[Door]):
        self.rng = rng
        self.doors = house_doors
        self.objects: list[HouseObject] = []

    def _free(self, fp: Rect, interior: Rect) -> bool:
        if not fp.inside(interior):
            return False
        if any(fp.overlaps(d.clearance()) for d in self.doors):
            return False
        return not any(fp.overlaps(o.footprint.inflate(0.08)) for o in self.objects if o.support is None)

    def wall(self, category: str, room: Room, inst: int) -> HouseObject | None:
        w, d, _ = _SIZES[category]
        r = room.interior
        for _ in range(40):
            side = int(self.rng.integers(4))  # 0: south wall, 1: east, 2: north, 3: west
            along = r.w if side in (0, 2) else r.h
            if along < w + 0.1:
                continue
            p = float(self.rng.uniform(0.05 + w / 2, along - 0.05 - w / 2))
            gap = 0.02
            if side == 0:
                cx, cy, k = r.x0 + p, r.y0 + gap + d / 2, 0
            elif side == 2:
                cx, cy, k = r.x0 + p, r.y1 - gap - d / 2, 2
            elif side == 1:
                cx, cy, k = r.x1 - gap - d / 2, r.y0 + p, 1
            else:
                cx, cy, k = r.x0 + gap + d / 2, r.y0 + p, 3
            obj = _make_object(inst, category, room.id, cx, cy, k)
            if self._free(obj.footprint, r):
                return obj
        return None

    def centre(self, category: str, room: Room, inst: int) -> HouseObject | None:
        w, d, _ = _SIZES[category]
        r = room.interior.inflate(-0.75)
        for _ in range(40):
            k = int(self.rng.integers(2))
            fw, fd = (d, w) if k else (w, d)
            if r.w < fw or r.h < fd:
                continue
            cx = float(self.rng.uniform(r.x0 + fw / 2, r.x1 - fw / 2))
            cy = float(self.rng.uniform(r.y0 + fd / 2, r.y1 - fd / 2))
            obj = _make_object(inst, category, room.id, cx, cy, k)
            if self._free(obj.footprint, room.interior):
                return obj
        return None

    def relative(self, category: str, room: Room, inst: int, mode: str, anchor: HouseObject) -> list[HouseObject]:
        """Objects placed relative to an anchor: around a table, beside a bed,
        in front of a desk, on top of a support."""
        a = anchor.footprint
        w, d, _ = _SIZES[category]
        out: list[HouseObject] = []
        if mode == "on":
            k = anchor.facing
            fw, fd = (d, w) if k % 2 else (w, d)
            if fw > a.w or fd > a.h:
                return out
            # Towards the anchor's front edge, so that it is seen and reached.
            fx, fy = _front_vector(k)
            cx = a.cx + fx * max(0.0, a.w / 2 - fw / 2 - 0.05)
            cy = a.cy + fy * max(0.0, a.h / 2 - fd / 2 - 0.05)
            out.append(_make_object(inst, category, room.id, cx, cy, k, z0=anchor.height, support=anchor.instance))
            return out
        if mode == "front":
            k = anchor.facing
            fx, fy = _front_vector(k)
            ext = (a.h if k % 2 == 0 else a.w) / 2 + 0.1 + d / 2
            obj = _make_object(inst, category, room.id, a.cx + fx * ext, a.cy + fy * ext, (k + 2) % 4)
            if self._free(obj.footprint, room.interior):
                out.append(obj)
            return out
        if mode == "beside":
            k = anchor.facing
            fx, fy = _front_vector(k)
            sx, sy = -fy, fx  # sideways along the wall
            ext = (a.w if k % 2 == 0 else a.h) / 2 + 0.1 + w / 2
            back = (a.h if k % 2 == 0 else a.w) / 2 - d / 2 - 0.01
            for sign in (1, -1):
                cx = a.cx + sign * sx * ext - fx * back
                cy = a.cy + sign * sy * ext - fy * back
                obj = _make_object(inst, category, room.id, cx, cy, k)
                if self._free(obj.footprint, room.interior):
                    out.append(obj)
                    return out
            return out
        if mode == "around":
            spots = []
            long_x = a.w >= a.h
            n_side = max(1, int((a.w if long_x else a.h) // 0.6))
            length = a.w if long_x else a.h
            for s in range(n_side):
                t = (s + 0.5) / n_side * length
                if long_x:
                    spots.append((a.x0 + t, a.y0 - 0.1 - d / 2, 0))
                    spots.append((a.x0 + t, a.y1 + 0.1 + d / 2, 2))
                else:
                    spots.append((a.x0 - 0.1 - d / 2, a.y0 + t, 3))
                    spots.append((a.x1 + 0.1 + d / 2, a.y0 + t, 1))
            order = self.rng.permutation(len(spots))
            for idx in order:
                cx, cy, k = spots[int(idx)]
                obj = _make_object(inst + len(out), category, room.id, cx, cy, k)
                if self._free(obj.footprint, room.interior):
                    out.append(obj)
                    self.objects.append(obj)
            del self.objects[len(self.objects) - len(out):]
            return out
        raise ValueError(mode)


def _front_vector(k: int) -> tuple[float, float]:
    return [(0.0, 1.0), (-1.0, 0.0), (0.0, -1.0), (1.0, 0.0)][k % 4]


def _room_ok(bounds: Rect, doors: list[Door], walls: list[Rect], objects: list[HouseObject],
             spec: GridSpec, room: Room) -> bool:
    """Everything placed so far keeps the house connected and its objects
    reachable: doors, the room's floor and each object of the room."""
    occ = spec.rasterize(walls + [o.footprint for o in objects if o.support is None])
    free = traversable_grid(spec, occ, ROBOT_RADIUS)
    main = largest_component(free)
    # No pocket: furniture must never wall off free floor a robot could stand
    # on, or the ground truth would hold space that nobody can reach.
    if (free & ~main)[spec.rect_slice(bounds)].any():
        return False
    for d in doors:
        r, c = spec.to_cell(d.x, d.y)
        if not main[r, c]:
            return False
    sl = spec.rect_slice(room.interior)
    if main[sl].mean() < 0.25:
        return False
    xs, ys = spec.cell_centres()
    for o in objects:
        if o.room != room.id:
            continue
        osl = spec.rect_slice(o.footprint.inflate(REACH_RADIUS + spec.res))
        dist = points_to_rects_distance(xs[osl], ys[osl], rects_array([o.footprint]))
        if not ((dist <= REACH_RADIUS) & main[osl]).any():
            return False
    return True


def _spanning_doors(rng: np.random.Generator, n: int, edges: list) -> list | None:
    """A random spanning tree of the room adjacency (Kruskal over shuffled
    edges) plus a few extra doors; None when the rooms are not connected."""
    parent = list(range(n))

    def find(i: int) -> int:
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    chosen = []
    for idx in rng.permutation(len(edges)):
        e = edges[int(idx)]
        a, b = find(e[0]), find(e[1])
        if a != b:
            parent[a] = b
            chosen.append(e)
        elif rng.random() < 0.2:
            chosen.append(e)
    if len({find(i) for i in range(n)}) != 1:
        return None
    return chosen


def _layout_small(rng: np.random.Generator) -> tuple | None:
    """4-10 rooms by binary space partition of one rectangle."""
    n = int(rng.integers(4, 11))
    area = n * float(rng.uniform(12.0, 17.0))
    aspect = float(rng.uniform(1.0, 1.6))
    width = round(math.sqrt(area * aspect), 1)
    height = round(area / width, 1)
    rects = _split(rng, n, width, height)
    if rects is None:
        return None
    t = round(float(rng.uniform(0.10, 0.20)), 2)
    chosen = _spanning_doors(rng, n, _shared_edges(rects, min_overlap=DOOR_MAX + 0.8))
    if chosen is None:
        return None
    return rects, chosen, t, width, height, set()


def _row(rng: np.random.Generator, k: int, x0: float, x1: float, y0: float, y1: float) -> list[Rect]:
    """k rooms side by side across [x0, x1], each at least MIN_ROOM_SIDE wide."""
    spare = (x1 - x0) - k * MIN_ROOM_SIDE
    cuts = np.cumsum(MIN_ROOM_SIDE + spare * rng.dirichlet(np.full(k, 4.0)))[:-1]
    xs = [x0] + [round(x0 + float(c), 2) for c in cuts] + [x1]
    return [Rect(a, y0, b, y1) for a, b in itertools.pairwise(xs)]


# Rows of rooms along corridors: (room rows, corridors) from the bottom up.
_CORRIDOR_PLANS = {
    "medium": (10, 16, ["rooms", "corridor", "rooms"]),
    "large": (16, 24, ["rooms", "corridor", "rooms", "corridor", "rooms"]),
}


def _layout_corridors(rng: np.random.Generator, size: str) -> tuple | None:
    """Rows of rooms along straight corridors that run the house's length.
    Every room that touches a corridor opens onto it; a few more doors join
    neighbours. In `large`, one room of the middle row is a cross passage
    with doors to both corridors, so the corridors meet without a detour."""
    lo_n, hi_n, plan = _CORRIDOR_PLANS[size]
    n = int(rng.integers(lo_n, hi_n + 1))
    n_corr = plan.count("corridor")
    n_rows = plan.count("rooms")
    k_rooms = n - n_corr
    per_row = [k_rooms // n_rows + (1 if i < k_rooms % n_rows else 0) for i in range(n_rows)]
    length = round(max(per_row) * float(rng.uniform(3.2, 4.0)), 1)
    rects: list[Rect] = []
    corridors: set[int] = set()
    y = 0.0
    row_i = 0
    passage: int | None = None
    for part in plan:
        if part == "corridor":
            depth = round(float(rng.uniform(1.5, 1.9)), 2)
            corridors.add(len(rects))
            rects.append(Rect(0.0, y, length, round(y + depth, 2)))
        else:
            depth = round(float(rng.uniform(3.4, 5.0)), 2)
            row = _row(rng, per_row[row_i], 0.0, length, y, round(y + depth, 2))
            if 0 < row_i < n_rows - 1 and passage is None:
                passage = len(rects) + int(rng.integers(len(row)))
            rects += row
            row_i += 1
        y = round(y + depth, 2)
    height = y
    t = round(float(rng.uniform(0.10, 0.20)), 2)
    edges = _shared_edges(rects, min_overlap=DOOR_MAX + 0.8)
    first_corridor: dict[int, int] = {}
    for i, j, *_ in edges:
        for room, corr in ((i, j), (j, i)):
            if corr in corridors and room not in corridors:
                first_corridor[room] = min(corr, first_corridor.get(room, corr))
    chosen = []
    for e in edges:
        i, j = e[0], e[1]
        if (i in corridors) != (j in corridors):
            room, corr = (j, i) if i in corridors else (i, j)
            if room == passage or corr == first_corridor[room]:
                chosen.append(e)
        elif rng.random() < 0.15:
            chosen.append(e)
    if not _connected(len(rects), chosen):
        return None
    hallways = set(corridors) | ({passage} if passage is not None else set())
    return rects, chosen, t, length, height, hallways


def _connected(n: int, edges: list) -> bool:
    seen, todo = {0}, [0]
    adj: dict[int, list[int]] = {}
    for e in edges:
        adj.setdefault(e[0], []).append(e[1])
        adj.setdefault(e[1], []).append(e[0])
    while todo:
        for j in adj.get(todo.pop(), []):
            if j not in seen:
                seen.add(j)
                todo.append(j)
    return len(seen) == n


def _try_generate(rng: np.random.Generator, seed: int, size: str = "small") -> House | None:
    layout = _layout_small(rng) if size == "small" else _layout_corridors(rng, size)
    if layout is None:
        return None
    rects, chosen, t, width, height, hallways = layout
    doors: list[Door] = []
    for i, j, vertical, c, lo, hi in sorted(chosen, key=lambda e: (e[0], e[1], e[3])):
        width_d = round(float(rng.uniform(DOOR_MIN, DOOR_MAX)), 2)
        pos = round(float(rng.uniform(lo + 0.4 + width_d / 2, hi - 0.4 - width_d / 2)), 2)
        x, y = (c, pos) if vertical else (pos, c)
        doors.append(Door(len(doors), x, y, width_d, vertical, (i, j)))
    types = _assign_types(rng, rects, hallways)
    rooms = [Room(i, types[i], r, r.inflate(-t / 2)) for i, r in enumerate(rects)]
    walls = _walls(rects, doors, t)
    bounds = Rect(0.0, 0.0, width, height).inflate(t / 2)
    spec = GridSpec.covering(bounds)
    placer = _Placer(rng, doors)
    next_inst = 1
    for room in rooms:
        for category, prob, lo_n, hi_n, placement in _PRIORS[room.type]:
            if rng.random() >= prob:
                continue
            count = int(rng.integers(lo_n, hi_n + 1))
            mode, _, anchor_cat = placement.partition(":")
            for _ in range(count if mode in ("wall", "centre") else 1):
                before = len(placer.objects)
                if mode == "wall":
                    placed = [placer.wall(category, room, next_inst)]
                elif mode == "centre":
                    placed = [placer.centre(category, room, next_inst)]
                else:
                    anchors = [o for o in placer.objects if o.room == room.id and o.category == anchor_cat]
                    if not anchors:
                        break
                    placed = placer.relative(category, room, next_inst, mode, anchors[-1])
                    if mode == "around":
                        placed = placed[:count]
                placed = [p for p in placed if p is not None]
                if not placed:
                    continue
                placer.objects.extend(placed)
                if not _room_ok(bounds, doors, walls, placer.objects, spec, room):
                    del placer.objects[before:]
                    continue
                next_inst += len(placed)
    # Renumber instances densely, in placement order.
    objects: list[HouseObject] = []
    remap: dict[int, int] = {}
    for o in placer.objects:
        remap[o.instance] = len(objects) + 1
        objects.append(o)
    objects = [
        HouseObject(remap[o.instance], o.category, o.room, o.footprint, o.height, o.parts,
                    remap.get(o.support) if o.support is not None else None, o.facing)
        for o in objects
    ]
    return House(seed, bounds, t, rooms, doors, walls, objects)


def generate_house(seed: int, size: str = "small", accept: Callable[[House], bool] | None = None) -> House:
    """The house for a seed and size: the same seed gives the same house
    everywhere. small: 4-10 rooms; medium: 10-16 rooms along a corridor;
    large: 16-24 rooms along two corridors. With `accept`, the first house of
    the seed's stream that it accepts (an episode the first cannot host)."""
    if not isinstance(seed, int) or seed < 0:
        raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
    if size not in HOUSE_SIZES:
        raise ValueError(f"house size must be one of {', '.join(HOUSE_SIZES)}, got {size!r}")
    # small keeps the stream of the first rounds (the same houses); larger sizes draw their own.
    rng = np.random.default_rng(seed if size == "small" else [seed, HOUSE_SIZES.index(size)])
    for _ in range(100):
        house = _try_generate(rng, seed, size)
        if house is not None and (accept is None or accept(house)):
            return house
    raise HouseGenerationError(f"no valid {size} house for seed {seed}")
