"""A scripted tour against the simulator's ground truth: the robot is placed
at the free point nearest each room's centre, in turn, and turns a full
circle (a panorama of 12 frames) there and at each door on the way. Used by
the perception tests and `camon bench perception` to score and time the map,
the waypoint graph and the rooms on real rendered frames."""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import cv2
import numpy as np

from camon.robot.perception.mapping import SemanticMap
from camon.robot.perception.panorama import RoomViews
from camon.robot.perception.rooms import RoomSegmenter
from camon.robot.perception.topology import Topology

PANORAMA = 12


@dataclass
class TourFrame:
    rgb: np.ndarray
    depth: np.ndarray
    semantic: np.ndarray
    instance: np.ndarray
    pose: tuple[float, float, float]


@dataclass
class TourResult:
    seed: int
    frames: list[TourFrame] = field(default_factory=list)
    stops: list[tuple[float, float]] = field(default_factory=list)


def _free_near(world, x: float, y: float) -> tuple[float, float] | None:
    house = world.house
    spec = house.grid_spec()
    reach = house.reachable()
    cells = np.argwhere(reach)
    xs, ys = spec.to_world(cells[:, 0], cells[:, 1])
    order = np.argsort((xs - x) ** 2 + (ys - y) ** 2)
    for i in order[:400]:
        px, py = float(xs[i]), float(ys[i])
        if not world._blocked_static(px, py, margin=0.05):
            return px, py
    return None


def record_tour(world, seed: int, keep_frames: bool = True) -> TourResult:
    """Reset the world with `seed` and record the tour's frames."""
    world.reset(seed=seed)
    house = world.house
    out = TourResult(seed)
    stops = []
    for room in house.rooms:
        stops.append((room.interior.cx, room.interior.cy))
    for door in house.doors:
        stops.append((door.x, door.y))
    for sx, sy in stops:
        p = _free_near(world, sx, sy)
        if p is None:
            continue
        out.stops.append(p)
        for k in range(PANORAMA):
            o = world.teleport(0, p[0], p[1], k * 2 * math.pi / PANORAMA)
            out.frames.append(TourFrame(o.rgb if keep_frames else None, o.depth, o.semantic, o.instance,
                                        (o.pose.x, o.pose.y, o.pose.yaw)))
    return out


@dataclass
class PerceptionScore:
    seed: int
    obstacle_agreement: float  # share of known cells whose label matches the truth within one cell
    rooms_total: int
    rooms_iou_ok: int  # rooms recovered with IoU >= 0.8
    ious: list[float]
    types_ok: int
    graph_components: int
    free_components: int
    map_ms: list[float]
    topology_ms: float
    rooms_ms: float


def _truth_grid(world, smap: SemanticMap):
    """The true obstacles in the robot map's frame."""
    house = world.house
    h, w = smap.shape
    rows, cols = np.mgrid[0:h, 0:w]
    x, y = smap.cell_to_world(rows, cols)
    spec = house.grid_spec()
    occ = spec.rasterize(house.floor_obstacles())
    gr = np.clip(np.floor((y - spec.oy) / spec.res).astype(int), 0, spec.rows - 1)
    gc = np.clip(np.floor((x - spec.ox) / spec.res).astype(int), 0, spec.cols - 1)
    inside = (x > spec.ox) & (y > spec.oy) & (x < spec.ox + spec.cols * spec.res) & (y < spec.oy + spec.rows * spec.res)
    return occ[gr, gc] & inside, x, y


def score_tour(world, tour: TourResult) -> PerceptionScore:
    """Build the map from the tour's frames and score it against the truth;
    room types come from the embedded describer on each room's best view."""
    from camon.robot.describe import semantic_description

    smap = SemanticMap(world.config.camera)
    map_ms = []
    for f in tour.frames:
        t0 = time.perf_counter()
        smap.update(f.depth, *f.pose, f.semantic, f.instance)
        map_ms.append((time.perf_counter() - t0) * 1000)
    topo = Topology()
    t0 = time.perf_counter()
    topo.update(smap, force=True)
    topo.build()
    topology_ms = (time.perf_counter() - t0) * 1000
    seg = RoomSegmenter()
    t0 = time.perf_counter()
    rooms = seg.update(smap)
    rooms_ms = (time.perf_counter() - t0) * 1000
    labels = seg.labels(smap)
    views = RoomViews()
    for f in tour.frames:
        views.add(smap, labels, f.depth, f.pose, f.semantic, f.rgb)

    occ, x, y = _truth_grid(world, smap)
    k3 = np.ones((3, 3), np.uint8)
    occ_near = cv2.dilate(occ.astype(np.uint8), k3).astype(bool)
    free_near = cv2.dilate((~occ).astype(np.uint8), k3).astype(bool)
    known = smap.known()
    agree = np.where(smap.obstacle, occ_near, free_near)[known]
    obstacle_agreement = float(agree.mean()) if agree.size else 0.0

    house = world.house
    ious, types_ok = [], 0
    for room in house.rooms:
        truth = (x > room.interior.x0) & (x < room.interior.x1) & (y > room.interior.y0) & (y < room.interior.y1)
        ids, counts = np.unique(labels[truth], return_counts=True)
        best = 0.0
        best_room = None
        for rid, cnt in zip(ids.tolist(), counts.tolist(), strict=True):
            if rid == 0:
                continue
            pred = labels == rid
            iou = cnt / float((pred | truth).sum())
            if iou > best:
                best, best_room = iou, rooms.get(rid - 1)
        ious.append(best)
        if best_room is not None:
            view = views.best.get(best_room.id)
            described = semantic_description(view.semantic if view else None, best_room.categories,
                                             best_room.explored)
            types_ok += int(described.room_type == room.type)
    n_free, _ = cv2.connectedComponents(topo.nav.astype(np.uint8), connectivity=8)
    return PerceptionScore(tour.seed, obstacle_agreement, len(house.rooms), sum(i >= 0.8 for i in ious), ious,
                           types_ok, topo.components(), n_free - 1, map_ms, topology_ms, rooms_ms)
