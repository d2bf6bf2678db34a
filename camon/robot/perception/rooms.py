"""Rooms, segmented from the walls-only map.

Furniture makes gaps that look like doors, so segmentation uses walls only
(docs/architecture.md, the facts measured): the distance to the nearest wall or unknown cell,
thresholded above half a door's width, gives one core per room; a watershed
grows the cores over the known floor. Room ids stay stable as the map grows:
a new segment takes the id of the old room it overlaps most.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import cv2
import numpy as np
from skimage.segmentation import watershed

from camon.planning.priors import prior
from camon.protocol.categories import ROOM_TYPES
from camon.robot.perception.mapping import SemanticMap

CORE_M = 0.7  # farther from walls than half the widest door (1.2 m)
MIN_CORE_M2 = 0.25
MIN_ROOM_M2 = 1.0


@dataclass
class Room:
    id: int
    mask: np.ndarray = field(repr=False)  # in the map's array frame at segmentation time
    origin: tuple[int, int] = (0, 0)  # the map origin of that frame
    area_m2: float = 0.0
    centroid: tuple[float, float] = (0.0, 0.0)
    outline: list[tuple[float, float]] = field(default_factory=list)  # world polygon
    explored: float = 0.0  # share of the room's extent seen
    objects: list[int] = field(default_factory=list)  # instance ids in the map
    categories: list[str] = field(default_factory=list)
    type: str = "unknown"


def guess_room_type(categories: list[str] | set[str], explored: float = 1.0) -> str:
    """The most likely room type from the categories seen in it: naive Bayes
    on presence, and on absence weighted by how much of the room was seen (a
    well-seen room with no bed is unlikely a bedroom). An empty, barely seen
    room is "unknown"."""
    present = set(categories)
    if not present and explored < 0.5:
        return "unknown"
    from camon.protocol.categories import OBJECT_CATEGORIES

    best, best_score = "unknown", -math.inf
    for t in ROOM_TYPES:
        score = 0.0
        for c in OBJECT_CATEGORIES:
            p = min(max(prior(c, t), 0.01), 0.99)
            score += math.log(p) if c in present else explored * math.log(1.0 - p)
        if score > best_score:
            best, best_score = t, score
    return best


class RoomSegmenter:
    def __init__(self, core_m: float = CORE_M):
        self.core_m = core_m
        self.rooms: dict[int, Room] = {}
        self._labels = np.zeros((0, 0), np.int32)
        self._labels_origin = (0, 0)
        self._next_id = 0

    def _previous_labels(self, smap: SemanticMap) -> np.ndarray:
        """The last labels, shifted into the map's current array frame."""
        out = np.zeros(smap.shape, np.int32)
        if self._labels.size == 0:
            return out
        dr = self._labels_origin[0] - smap.origin[0]
        dc = self._labels_origin[1] - smap.origin[1]
        h, w = self._labels.shape
        out[dr:dr + h, dc:dc + w] = self._labels
        return out

    def update(self, smap: SemanticMap) -> dict[int, Room]:
        known = smap.known()
        if not known.any():
            return self.rooms
        res = smap.res
        # Close specks of unseen floor; walls are thickened by one cell so a
        # wall seen as a dotted line still separates.
        k3 = np.ones((3, 3), np.uint8)
        wall = cv2.dilate(smap.wall.astype(np.uint8), k3).astype(bool)
        domain = cv2.morphologyEx(known.astype(np.uint8), cv2.MORPH_CLOSE, np.ones((5, 5), np.uint8)).astype(bool)
        domain &= ~wall
        dist = cv2.distanceTransform(domain.astype(np.uint8), cv2.DIST_L2, 5) * res
        cores = (dist > self.core_m).astype(np.uint8)
        n, markers = cv2.connectedComponents(cores, connectivity=8)
        min_core = MIN_CORE_M2 / (res * res)
        # Sizes by bincount, not a pass over the image per label (this runs every step).
        small = np.bincount(markers.ravel(), minlength=n) < min_core
        small[0] = False
        if small.any():
            markers[small[markers]] = 0  # type: ignore[index]  # numpy's stubs: an int label array indexes
        # Grow over the floor right up to the wall cells themselves: the
        # thickened walls only serve to separate the cores.
        floor = cv2.morphologyEx(known.astype(np.uint8), cv2.MORPH_CLOSE, np.ones((5, 5), np.uint8)).astype(bool)
        floor &= ~smap.wall
        labels = watershed(-dist, markers, mask=floor).astype(np.int32)
        prev = self._previous_labels(smap)
        new_rooms: dict[int, Room] = {}
        sizes = np.bincount(labels.ravel(), minlength=n)
        segments = [k for k in range(1, n) if sizes[k] * res * res >= MIN_ROOM_M2]
        # Match by overlap, largest segments first, each old id used once.
        segments.sort(key=lambda k: -int(sizes[k]))
        final = np.zeros_like(labels)
        used: set[int] = set()
        masks: dict[int, np.ndarray] = {}
        for k in segments:
            mask = labels == k
            olds, counts = np.unique(prev[mask], return_counts=True)
            rid = None
            for o, cnt in sorted(zip(olds.tolist(), counts.tolist(), strict=True), key=lambda t: -t[1]):
                if o != 0 and o - 1 not in used and cnt >= 0.2 * mask.sum():
                    rid = o - 1
                    break
            if rid is None:
                rid = self._next_id
                self._next_id += 1
            used.add(rid)
            final[mask] = rid + 1
            masks[rid] = mask
        # Floor hidden behind furniture is still the room's: unseen cells in a
        # room's convex hull that no other room claims join it.
        unseen = ~known & ~smap.wall
        for rid, mask in masks.items():
            contours, _ = cv2.findContours(mask.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
            if not contours:
                continue
            hull = np.zeros(mask.shape, np.uint8)
            cv2.fillConvexPoly(hull, cv2.convexHull(max(contours, key=cv2.contourArea)), 1)
            extra = hull.astype(bool) & unseen & (final == 0)
            final[extra] = rid + 1
        for rid in masks:
            new_rooms[rid] = self._describe(rid, final == rid + 1, smap, known)
        self._labels = final
        self._labels_origin = smap.origin
        self.rooms = new_rooms
        return self.rooms

    def _describe(self, rid: int, mask: np.ndarray, smap: SemanticMap, known: np.ndarray) -> Room:
        res = smap.res
        rows, cols = np.nonzero(mask)
        x, y = smap.cell_to_world(rows, cols)
        contours, _ = cv2.findContours(mask.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
        outline: list[tuple[float, float]] = []
        if contours:
            c = max(contours, key=cv2.contourArea)
            poly = cv2.approxPolyDP(c, 2.0, True)[:, 0, :]
            px, py = smap.cell_to_world(poly[:, 1], poly[:, 0])
            outline = [(round(float(a), 3), round(float(b), 3)) for a, b in zip(px, py, strict=True)]
        explored = float((mask & known).sum() / mask.sum()) if mask.any() else 0.0
        objs = []
        o = smap.origin
        # An object counts for the room that holds most of its cells, or their
        # neighbourhood: a wall-side object's cells may sit on the wall line.
        near = cv2.dilate(mask.astype(np.uint8), np.ones((7, 7), np.uint8)).astype(bool)
        for inst in smap.instances.values():
            cells = inst.cell_array()
            r = cells[:, 0] - o[0]
            c = cells[:, 1] - o[1]
            ok = (r >= 0) & (r < mask.shape[0]) & (c >= 0) & (c < mask.shape[1])
            if ok.any() and near[r[ok], c[ok]].mean() > 0.5:
                objs.append(inst.instance)
        cats = sorted({smap.instances[i].category for i in objs})
        return Room(id=rid, mask=mask, origin=smap.origin, area_m2=float(mask.sum() * res * res),
                    centroid=(round(float(x.mean()), 3), round(float(y.mean()), 3)), outline=outline,
                    explored=round(explored, 3), objects=objs, categories=cats,
                    type=guess_room_type(cats, explored))

    def room_at(self, smap: SemanticMap, x: float, y: float) -> Room | None:
        r, c = smap.world_to_cell(x, y)
        labels = self._previous_labels(smap)
        if 0 <= r < labels.shape[0] and 0 <= c < labels.shape[1] and labels[r, c] > 0:
            return self.rooms.get(int(labels[r, c]) - 1)
        return None

    def labels(self, smap: SemanticMap) -> np.ndarray:
        """Room id + 1 per cell of the map's current frame (0: no room)."""
        return self._previous_labels(smap)
