"""The top-down semantic map at 5 cm per cell, grown from depth, pose and
semantic ids, frame by frame.

Channels: obstacle (something between 5 cm and 2 m high), explored (floor
seen free), wall, and one per object category. The map starts small around
the first pose and grows in blocks as the robot sees farther, so it needs no
house size in advance. Object instances are remembered with their category,
cells, a position estimate and the frames that saw them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import cv2
import numpy as np

from camon.protocol import ROBOT_RADIUS, Camera
from camon.protocol.categories import OBJECT_CATEGORIES, ROBOT, WALL

RESOLUTION = 0.05
GROW_BLOCK_M = 4.0  # the map grows by at least this much on a side
OBSTACLE_MIN_H = 0.05  # lower than this is floor
OBSTACLE_MAX_H = 2.0  # higher than this is not in the robot's way (and ceilings are not rendered)
FIRST_CATEGORY_ID = 4  # camon.protocol.categories: ids 0-3 are structural


@dataclass
class ObjectInstance:
    instance: int
    category: str
    cells: set[tuple[int, int]] = field(default_factory=set)  # in the map's fixed world grid (see cell_key)
    frames: list[int] = field(default_factory=list)  # frame numbers that saw it
    pixels: int = 0
    _array: np.ndarray | None = field(default=None, repr=False, compare=False)

    def cell_array(self) -> np.ndarray:
        """Its cells as an (n, 2) array of (row, col), built once per change."""
        if self._array is None:
            self._array = np.array(sorted(self.cells), dtype=np.int64).reshape(-1, 2)
        return self._array

    def position(self, res: float = RESOLUTION) -> tuple[float, float]:
        """The mean of its cells, in world metres."""
        if not self.cells:
            return (math.nan, math.nan)
        a = self.cell_array()
        return (float((a[:, 1].mean() + 0.5) * res), float((a[:, 0].mean() + 0.5) * res))


@dataclass(frozen=True)
class DetectionNoise:
    """Missed detections and confused categories, at set rates, per instance
    and frame. Off by default (both rates 0)."""

    miss_rate: float = 0.0
    confuse_rate: float = 0.0
    seed: int = 0

    def __post_init__(self) -> None:
        for name in ("miss_rate", "confuse_rate"):
            v = getattr(self, name)
            if not 0.0 <= v <= 1.0:
                raise ValueError(f"{name} must be in [0, 1], got {v}")

    @property
    def active(self) -> bool:
        return self.miss_rate > 0 or self.confuse_rate > 0


def cell_centres(r, c, origin: tuple[int, int], res: float):
    """World (x, y) of the centres of array cells (r, c) of a map with this
    origin and resolution (`SemanticMap.cell_to_world`, for a map as it was)."""
    return (np.asarray(c) + origin[1] + 0.5) * res, (np.asarray(r) + origin[0] + 0.5) * res


class SemanticMap:
    """A growing grid. Cell (r, c) of the arrays covers world x in
    [x0 + c*res, x0 + (c+1)*res) and y in [y0 + r*res, ...) with x0, y0 the
    current origin (a multiple of res, so cells never shift between grows)."""

    def __init__(self, camera: Camera | None = None, res: float = RESOLUTION, stride: int = 2,
                 noise: DetectionNoise | None = None):
        self.camera = camera or Camera()
        self.res = res
        self.stride = stride  # use every stride-th pixel in each direction
        self.noise = noise or DetectionNoise()
        self._rng = np.random.default_rng(self.noise.seed)
        self.origin = (0, 0)  # grid index of array cell (0, 0) in the fixed world grid
        self.obstacle = np.zeros((0, 0), bool)
        self.explored = np.zeros((0, 0), bool)
        self.wall = np.zeros((0, 0), bool)
        # Cells taken from a teammate's map (camon.robot.perception.sharing),
        # not seen by this robot: its own next view of one replaces it.
        self.borrowed = np.zeros((0, 0), bool)
        # Which teammate a borrowed cell came from (its id + 1; read only where
        # borrowed): a teammate's refutation forgets its own cells, no others'.
        self.lender = np.zeros((0, 0), np.int16)
        self.last_window: tuple[int, int, int, int] | None = None  # the last frame's, in the world grid
        self.category = np.zeros((len(OBJECT_CATEGORIES), 0, 0), bool)
        self.instances: dict[int, ObjectInstance] = {}
        self.frames = 0
        self.version = 0  # bumped on every change of the free space
        self.explored_cells = 0  # explored.sum(), kept up to date
        self._bbox: tuple[int, int, int, int] | None = None
        self._rays = self._pixel_rays()

    # ------------------------------------------------------------- geometry

    def _pixel_rays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        cam = self.camera
        vs, us = np.mgrid[0:cam.height:self.stride, 0:cam.width:self.stride]
        x = (us + 0.5 - cam.width / 2) / cam.fx  # right, per metre of depth
        y = (vs + 0.5 - cam.height / 2) / cam.fx  # down
        return vs, us, x.astype(np.float32), y.astype(np.float32)

    @property
    def shape(self) -> tuple[int, int]:
        return self.explored.shape

    def world_to_cell(self, x, y):
        """Array indices (row, col) of world points (arrays or scalars)."""
        r = np.floor(np.asarray(y) / self.res).astype(np.int64) - self.origin[0]
        c = np.floor(np.asarray(x) / self.res).astype(np.int64) - self.origin[1]
        return r, c

    def cell_to_world(self, r, c):
        """World (x, y) of cell centres."""
        return cell_centres(r, c, self.origin, self.res)

    def cell_key(self, r: int, c: int) -> tuple[int, int]:
        return (int(r) + self.origin[0], int(c) + self.origin[1])

    def _ensure(self, xmin: float, ymin: float, xmax: float, ymax: float) -> None:
        """Grow the arrays so that the world box fits, by whole blocks."""
        block = int(GROW_BLOCK_M / self.res)
        g0 = (math.floor(ymin / self.res), math.floor(xmin / self.res))
        g1 = (math.floor(ymax / self.res) + 1, math.floor(xmax / self.res) + 1)
        h, w = self.shape
        if h == 0:
            cy, cx = (g0[0] + g1[0]) // 2, (g0[1] + g1[1]) // 2
            r0, c0 = min(g0[0], cy - block), min(g0[1], cx - block)
            r1, c1 = max(g1[0], cy + block), max(g1[1], cx + block)
            self.origin = (r0, c0)
            self._resize((r1 - r0, c1 - c0), (0, 0))
            return
        o = self.origin
        top = max(0, o[0] - g0[0])
        left = max(0, o[1] - g0[1])
        bottom = max(0, g1[0] - (o[0] + h))
        right = max(0, g1[1] - (o[1] + w))
        if not (top or left or bottom or right):
            return
        top, left = (block + top if top else 0), (block + left if left else 0)
        bottom, right = (block + bottom if bottom else 0), (block + right if right else 0)
        self.origin = (o[0] - top, o[1] - left)
        self._resize((h + top + bottom, w + left + right), (top, left))

    def _resize(self, shape: tuple[int, int], offset: tuple[int, int]) -> None:
        def grown(a: np.ndarray) -> np.ndarray:
            out = np.zeros(a.shape[:-2] + shape, a.dtype)
            if a.size:
                out[..., offset[0]:offset[0] + a.shape[-2], offset[1]:offset[1] + a.shape[-1]] = a
            return out

        self.obstacle, self.explored, self.wall = grown(self.obstacle), grown(self.explored), grown(self.wall)
        self.borrowed, self.lender = grown(self.borrowed), grown(self.lender)
        self.category = grown(self.category)

    # ------------------------------------------------------------- update

    def _noisy(self, semantic: np.ndarray, instance: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        if not self.noise.active:
            return semantic, instance
        semantic = semantic.copy()
        instance = instance.copy()
        n_cat = len(OBJECT_CATEGORIES)
        for inst in np.unique(instance):
            if inst == 0:
                continue
            mask = instance == inst
            u = self._rng.random()
            if u < self.noise.miss_rate:
                semantic[mask] = 0
                instance[mask] = 0
            elif u < self.noise.miss_rate + self.noise.confuse_rate:
                true = int(semantic[mask][0]) - FIRST_CATEGORY_ID
                other = (true + 1 + int(self._rng.integers(n_cat - 1))) % n_cat
                semantic[mask] = other + FIRST_CATEGORY_ID
        return semantic, instance

    def update(self, depth: np.ndarray, x: float, y: float, yaw: float, semantic: np.ndarray | None = None,
               instance: np.ndarray | None = None) -> None:
        """Integrate one frame taken at pose (x, y, yaw)."""
        cam = self.camera
        s = self.stride
        d = depth[::s, ::s].astype(np.float32)
        vs, us, rx, ry = self._rays
        valid = d > 0
        saturated = d >= cam.depth_max - 1e-3
        fwd = d
        right = rx * d
        height = cam.camera_height - ry * d
        cy, sy = math.cos(yaw), math.sin(yaw)
        px = x + fwd * cy + right * sy
        py = y + fwd * sy - right * cy
        horiz = np.hypot(fwd, right)
        hit = valid & ~saturated & (height > OBSTACLE_MIN_H) & (height < OBSTACLE_MAX_H)
        # A teammate hides what is behind it but is no obstacle of the house:
        # marked for good, one standing in a doorway would close that door in
        # this robot's map for the rest of the episode.
        static = hit if semantic is None else hit & (semantic[::s, ::s] != ROBOT)

        # Free space: per image column, the floor is free up to the nearest
        # obstacle seen in that column (or the sensor's range where it sees
        # nothing), which also covers the floor too near to be in view.
        col_obstacle = np.where(hit, horiz, np.inf).min(axis=0)
        col_free = np.where(np.isfinite(col_obstacle), col_obstacle - self.res,
                            np.where((valid | saturated).any(axis=0),
                                     np.where(saturated.any(axis=0), cam.depth_max, horiz.max(axis=0, initial=0)),
                                     0.0))
        # A column whose nearest readings are "too near" (depth 0) is blocked right away.
        col_free = np.where((~valid).all(axis=0), 0.0, col_free)
        angles = np.arctan2(-rx[0], 1.0)  # left of the optical axis is positive
        far = np.minimum(col_free, cam.depth_max / np.cos(angles))  # ranges in the ground plane
        fan_x = x + far * np.cos(yaw + angles)
        fan_y = y + far * np.sin(yaw + angles)
        reach = cam.depth_max / math.cos(math.radians(cam.hfov_deg) / 2) + self.res
        self._ensure(x - reach, y - reach, x + reach, y + reach)

        r_cam, c_cam = self.world_to_cell(x, y)
        fr, fc = self.world_to_cell(fan_x, fan_y)
        poly = np.concatenate([[[c_cam, r_cam]], np.stack([fc, fr], axis=1)]).astype(np.int32)
        hr, hc = self.world_to_cell(px[static], py[static])
        # Everything this frame touches lies in one window of the map: work
        # there, not on the whole (growing) map.
        rad = int(ROBOT_RADIUS / self.res)
        rows = np.concatenate([poly[:, 1], hr, [r_cam - rad, r_cam + rad]])
        cols = np.concatenate([poly[:, 0], hc, [c_cam - rad, c_cam + rad]])
        h, w = self.shape
        r0, r1 = max(0, int(rows.min())), min(h, int(rows.max()) + 1)
        c0, c1 = max(0, int(cols.min())), min(w, int(cols.max()) + 1)
        free = np.zeros((r1 - r0, c1 - c0), np.uint8)
        cv2.fillPoly(free, [poly - np.array([c0, r0], np.int32)], 1)
        # The floor under the robot is free: it stands there.
        cv2.circle(free, (int(c_cam) - c0, int(r_cam) - r0), rad, 1, -1)
        explored = self.explored[r0:r1, c0:c1]  # a view
        before = int(explored.sum())
        seen = free.astype(bool)
        borrowed = self.borrowed[r0:r1, c0:c1]
        if borrowed.any():  # what it sees for itself replaces a teammate's word
            self.obstacle[r0:r1, c0:c1] &= ~(seen & borrowed)
            self.wall[r0:r1, c0:c1] &= ~(seen & borrowed)
            borrowed &= ~seen
            self.borrowed[hr, hc] = False
        explored |= seen
        self.obstacle[hr, hc] = True
        self.last_window = (r0 + self.origin[0], r1 + self.origin[0], c0 + self.origin[1], c1 + self.origin[1])
        # The known area's bounding box, in the fixed world grid.
        box = (int(poly[:, 1].min()) + self.origin[0], int(poly[:, 1].max()) + self.origin[0] + 1,
               int(poly[:, 0].min()) + self.origin[1], int(poly[:, 0].max()) + self.origin[1] + 1)
        b = self._bbox
        self._bbox = box if b is None else (min(b[0], box[0]), max(b[1], box[1]), min(b[2], box[2]),
                                            max(b[3], box[3]))
        if semantic is not None:
            sem = semantic[::s, ::s]
            inst = instance[::s, ::s] if instance is not None else None
            if self.noise.active:
                sem, inst = self._noisy(sem, inst if inst is not None else np.zeros_like(sem, np.uint16))
            seen = valid & ~saturated
            wall = seen & (sem == WALL) & (height > OBSTACLE_MIN_H)
            wr, wc = self.world_to_cell(px[wall], py[wall])
            self.wall[wr, wc] = True
            obj = seen & (sem >= FIRST_CATEGORY_ID)
            if obj.any():
                orow, ocol = self.world_to_cell(px[obj], py[obj])
                ocat = sem[obj].astype(np.int64) - FIRST_CATEGORY_ID
                self.category[ocat, orow, ocol] = True
                if inst is not None:
                    self._remember(inst[obj], ocat, orow, ocol)
        # Cells seen as obstacles are not free.
        explored &= ~self.obstacle[r0:r1, c0:c1]
        after = int(explored.sum())
        self.explored_cells += after - before
        self.frames += 1
        if after != before or hit.any():
            self.version += 1

    def _remember(self, inst: np.ndarray, cat: np.ndarray, rows: np.ndarray, cols: np.ndarray) -> None:
        o = self.origin
        for i in np.unique(inst):
            if i == 0:
                continue
            m = inst == i
            c = int(np.bincount(cat[m]).argmax())
            rec = self.instances.get(int(i))
            if rec is None:
                rec = self.instances[int(i)] = ObjectInstance(int(i), OBJECT_CATEGORIES[c])
            elif rec.category != OBJECT_CATEGORIES[c] and m.sum() > rec.pixels:
                rec.category = OBJECT_CATEGORIES[c]  # a better view wins a confusion
            rec.pixels = max(rec.pixels, int(m.sum()))
            rec.cells.update(zip((rows[m] + o[0]).tolist(), (cols[m] + o[1]).tolist(), strict=True))
            rec._array = None
            rec.frames.append(self.frames)

    # ------------------------------------------------------------- queries

    def free(self) -> np.ndarray:
        """Known free floor."""
        return self.explored & ~self.obstacle

    def known_bbox(self) -> tuple[int, int, int, int] | None:
        """(r0, r1, c0, c1) in the array frame enclosing every known cell."""
        if self._bbox is None:
            return None
        b, o = self._bbox, self.origin
        h, w = self.shape
        return (max(0, b[0] - o[0]), min(h, b[1] - o[0]), max(0, b[2] - o[1]), min(w, b[3] - o[1]))

    def known(self) -> np.ndarray:
        return self.explored | self.obstacle

    def objects_of(self, category: str) -> list[ObjectInstance]:
        return [o for o in self.instances.values() if o.category == category]

    def category_mask(self, category: str) -> np.ndarray:
        return self.category[OBJECT_CATEGORIES.index(category)]


def cells_by_label(lab: np.ndarray, n: int) -> list[np.ndarray]:
    """The (row, col) cells of each label 1..n-1 of a label image, each in
    row-major order like `np.argwhere(lab == k)`, from one pass over the
    image instead of one per label (a map has dozens of frontier clusters)."""
    rr, cc = np.nonzero(lab)
    ks = lab[rr, cc]
    order = np.argsort(ks, kind="stable")
    cells = np.stack([rr[order], cc[order]], axis=1)
    bounds = np.searchsorted(ks[order], np.arange(1, n + 1))
    return [cells[bounds[k - 1]:bounds[k]] for k in range(1, n)]


def robots_in_view(camera: Camera, depth: np.ndarray, semantic: np.ndarray, x: float, y: float, yaw: float,
                   min_px: int = 20) -> list[tuple[float, float]]:
    """Where the teammates in a frame stand: each blob of robot pixels, along
    the ray of its middle column at its median depth, plus a robot's radius
    (the camera sees the near side). A blob too near to read (depth 0) is
    put just inside the sensor's minimum range."""
    mask = (semantic == ROBOT).astype(np.uint8)
    if int(mask.sum()) < min_px:
        return []
    n, lab, stats, cents = cv2.connectedComponentsWithStats(mask, connectivity=8)
    out = []
    for k in range(1, n):
        if stats[k, cv2.CC_STAT_AREA] < min_px:
            continue
        d = depth[lab == k]
        d = d[d > 0]
        z = float(np.median(d)) if d.size else camera.depth_min * 0.8
        right = (cents[k][0] - camera.width / 2) / camera.fx
        bearing = math.atan2(-right, 1.0)  # left of the optical axis is positive
        rng = z * math.hypot(1.0, right) + ROBOT_RADIUS
        out.append((x + rng * math.cos(yaw + bearing), y + rng * math.sin(yaw + bearing)))
    return out
