"""Axis-aligned rectangles and the 5 cm ground-truth grid.

Everything in a generated house is an axis-aligned box (walls, furniture
footprints), so exact 2D distances are cheap and the raster is exact up to one
cell.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

GRID_RESOLUTION = 0.05  # metres per cell, as the robots' maps


@dataclass(frozen=True)
class Rect:
    x0: float
    y0: float
    x1: float
    y1: float

    @property
    def w(self) -> float:
        return self.x1 - self.x0

    @property
    def h(self) -> float:
        return self.y1 - self.y0

    @property
    def cx(self) -> float:
        return 0.5 * (self.x0 + self.x1)

    @property
    def cy(self) -> float:
        return 0.5 * (self.y0 + self.y1)

    @property
    def area(self) -> float:
        return self.w * self.h

    def inflate(self, d: float) -> Rect:
        return Rect(self.x0 - d, self.y0 - d, self.x1 + d, self.y1 + d)

    def overlaps(self, other: Rect) -> bool:
        return self.x0 < other.x1 and other.x0 < self.x1 and self.y0 < other.y1 and other.y0 < self.y1

    def inside(self, other: Rect) -> bool:
        """True when self lies entirely within other."""
        return self.x0 >= other.x0 and self.y0 >= other.y0 and self.x1 <= other.x1 and self.y1 <= other.y1

    def contains(self, x: float, y: float) -> bool:
        return self.x0 <= x <= self.x1 and self.y0 <= y <= self.y1

    def distance(self, x: float, y: float) -> float:
        """Euclidean distance from a point to the rectangle (0 inside)."""
        dx = max(self.x0 - x, 0.0, x - self.x1)
        dy = max(self.y0 - y, 0.0, y - self.y1)
        return math.hypot(dx, dy)

    def as_tuple(self) -> tuple[float, float, float, float]:
        return (self.x0, self.y0, self.x1, self.y1)


def rects_array(rects: list[Rect]) -> np.ndarray:
    """(K, 4) array of x0, y0, x1, y1 for vectorised distance queries."""
    if not rects:
        return np.zeros((0, 4), dtype=np.float64)
    return np.array([r.as_tuple() for r in rects], dtype=np.float64)


def points_to_rects_distance(px: np.ndarray, py: np.ndarray, rects: np.ndarray) -> np.ndarray:
    """Distance from each point to the nearest rectangle: shape of px."""
    if rects.shape[0] == 0:
        return np.full(np.shape(px), np.inf)
    x = np.asarray(px, dtype=np.float64)[..., None]
    y = np.asarray(py, dtype=np.float64)[..., None]
    dx = np.maximum(np.maximum(rects[:, 0] - x, x - rects[:, 2]), 0.0)
    dy = np.maximum(np.maximum(rects[:, 1] - y, y - rects[:, 3]), 0.0)
    return np.sqrt(dx * dx + dy * dy).min(axis=-1)


@dataclass(frozen=True)
class GridSpec:
    """A raster over the world: cell (row, col) covers
    [ox + col*res, ox + (col+1)*res) x [oy + row*res, oy + (row+1)*res)."""

    ox: float
    oy: float
    rows: int
    cols: int
    res: float = GRID_RESOLUTION

    @classmethod
    def covering(cls, bounds: Rect, margin: float = 0.5, res: float = GRID_RESOLUTION) -> GridSpec:
        ox = bounds.x0 - margin
        oy = bounds.y0 - margin
        cols = int(math.ceil((bounds.w + 2 * margin) / res))
        rows = int(math.ceil((bounds.h + 2 * margin) / res))
        return cls(ox, oy, rows, cols, res)

    @property
    def shape(self) -> tuple[int, int]:
        return (self.rows, self.cols)

    def to_cell(self, x: float, y: float) -> tuple[int, int]:
        return (int(math.floor((y - self.oy) / self.res)), int(math.floor((x - self.ox) / self.res)))

    def to_world(self, row: int, col: int) -> tuple[float, float]:
        return (self.ox + (col + 0.5) * self.res, self.oy + (row + 0.5) * self.res)

    def in_bounds(self, row: int, col: int) -> bool:
        return 0 <= row < self.rows and 0 <= col < self.cols

    def cell_centres(self) -> tuple[np.ndarray, np.ndarray]:
        xs = self.ox + (np.arange(self.cols) + 0.5) * self.res
        ys = self.oy + (np.arange(self.rows) + 0.5) * self.res
        return np.meshgrid(xs, ys)

    def rect_slice(self, r: Rect) -> tuple[slice, slice]:
        """Cells that overlap the rectangle at all (a conservative raster)."""
        c0 = max(0, int(math.floor((r.x0 - self.ox) / self.res)))
        c1 = min(self.cols, int(math.ceil((r.x1 - self.ox) / self.res)))
        r0 = max(0, int(math.floor((r.y0 - self.oy) / self.res)))
        r1 = min(self.rows, int(math.ceil((r.y1 - self.oy) / self.res)))
        return slice(r0, max(r0, r1)), slice(c0, max(c0, c1))

    def rasterize(self, rects: list[Rect]) -> np.ndarray:
        grid = np.zeros(self.shape, dtype=bool)
        for r in rects:
            grid[self.rect_slice(r)] = True
        return grid


def traversable_grid(spec: GridSpec, obstacles: np.ndarray, radius: float) -> np.ndarray:
    """Cells where a robot centre of this radius keeps clear of every obstacle.

    The raster marks any cell that an obstacle touches, so the distance between
    cell centres can overstate the true clearance by at most half a diagonal;
    the margin below makes the grid conservative: what it calls free is free.
    """
    free = (~obstacles).astype(np.uint8)
    dist = cv2.distanceTransform(free, cv2.DIST_L2, cv2.DIST_MASK_PRECISE) * spec.res
    return dist > radius + 0.75 * spec.res


def largest_component(mask: np.ndarray) -> np.ndarray:
    """The largest 8-connected component of a boolean mask."""
    n, labels, stats, _ = cv2.connectedComponentsWithStats(mask.astype(np.uint8), connectivity=8)
    if n <= 1:
        return np.zeros_like(mask, dtype=bool)
    biggest = 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))
    return labels == biggest
