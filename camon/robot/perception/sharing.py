"""A team's maps: what a robot's own map newly holds, as a patch of the
world's 5 cm grid for its teammates, and what it takes from theirs.

Each robot maps only what it saw, so its frontiers are the edges of its own
map: six robots that start in one room each walk the edges of what all of
them have already seen (seed 1002 at 6 robots: all six within 3 m of the
start room's door for 130 rounds, the union of their maps growing no faster
than three robots'). Coordinated exploration (Burgard et al. 2005) works on
one map the team shares; here each robot keeps its own and takes in its
teammates' free floor, obstacles and walls where it knows nothing itself,
so its frontiers are the team's and it plans through floor a teammate saw.

A robot's own view always wins: a cell taken from a teammate is marked
borrowed, and the robot's next sight of it replaces it. So a false patch
(a forged one, a teammate's mistake) lasts only until the robot looks, and
no single patch can shut a robot in for good. Patches carry only the
robot's own cells, never borrowed ones: nothing is passed on twice.

A patch forged in a robot's name is heard by the robot it names too, which
refutes it (camon.team.mapshare): its teammates forget what they took from
it in that window (`forget_lent`) and take its own cells there instead
(`own_cells`), so the forgery lasts a step or two, not until they look.
"""

from __future__ import annotations

import zlib
from typing import NamedTuple

import numpy as np

from camon.protocol.team import MAP_CELLS_MAX
from camon.robot.perception.mapping import SemanticMap

LAYERS = 3  # free floor, obstacle, wall


class HeardMap(NamedTuple):
    """A teammate's patch as heard: its cells from (row, col) of the world
    grid, and whether it refutes a forgery in that robot's name (then what
    was taken from it in the window goes first)."""

    robot: int
    row: int
    col: int
    layers: np.ndarray
    refutes: bool = False


def own_patch(smap: SemanticMap) -> tuple[int, int, int, int, bytes] | None:
    """The window of the world grid the last frame touched, as (row, col,
    rows, cols, cells) with the robot's own free, obstacle and wall cells
    packed (`MapPatch.cells`); None before any frame. A window wider than a
    patch holds is cut to its first MAP_CELLS_MAX rows and columns."""
    win = smap.last_window
    if win is None:
        return None
    g0, g1, h0, h1 = win
    rows, cols = min(g1 - g0, MAP_CELLS_MAX), min(h1 - h0, MAP_CELLS_MAX)
    if rows <= 0 or cols <= 0:
        return None
    return g0, h0, rows, cols, own_cells(smap, g0, h0, rows, cols)


def own_cells(smap: SemanticMap, row: int, col: int, rows: int, cols: int) -> bytes:
    """The robot's own free, obstacle and wall cells in a window of the world
    grid, packed as `MapPatch.cells` (nothing where the map does not reach)."""
    layers = np.zeros((LAYERS, rows, cols), bool)
    sl, out = _overlap(smap, row, col, rows, cols)
    if sl is not None:
        mine = ~smap.borrowed[sl]
        obstacle = smap.obstacle[sl] & mine
        layers[(slice(None), *out)] = np.stack([smap.explored[sl] & ~obstacle & mine, obstacle, smap.wall[sl] & mine])
    return zlib.compress(np.packbits(layers).tobytes(), 1)


def _overlap(smap: SemanticMap, row: int, col: int, rows: int, cols: int
             ) -> tuple[tuple[slice, slice] | None, tuple[slice, slice]]:
    """A window of the world grid met with the map's arrays: the map's
    slices and the window's own, or None where they do not meet."""
    o, (h, w) = smap.origin, smap.shape
    r0, c0 = max(row - o[0], 0), max(col - o[1], 0)
    r1, c1 = min(row + rows - o[0], h), min(col + cols - o[1], w)
    if r0 >= r1 or c0 >= c1:
        return None, (slice(0, 0), slice(0, 0))
    wr, wc = r0 + o[0] - row, c0 + o[1] - col
    return (slice(r0, r1), slice(c0, c1)), (slice(wr, wr + r1 - r0), slice(wc, wc + c1 - c0))


def unpack(rows: int, cols: int, cells: bytes) -> np.ndarray | None:
    """The (3, rows, cols) layers of a patch; None when the bytes are not
    what rows and cols need (and no more is ever inflated than that)."""
    want = (LAYERS * rows * cols + 7) // 8
    d = zlib.decompressobj()
    try:
        raw = d.decompress(cells, want)
    except zlib.error:
        return None
    if len(raw) != want or d.unconsumed_tail or not d.eof:
        return None
    bits = np.unpackbits(np.frombuffer(raw, np.uint8), count=LAYERS * rows * cols)
    return bits.reshape(LAYERS, rows, cols).astype(bool)


def take_in(smap: SemanticMap, row: int, col: int, layers: np.ndarray, lender: int = -1) -> int:
    """Write a teammate's (`lender`'s) cells into the map where this robot
    has not seen for itself (unknown, or borrowed before: a later patch is
    newer), and mark them borrowed. Returns how many cells changed."""
    if smap.shape[0] == 0:
        return 0  # no frame of its own yet: the map has no frame to grow from
    _, rows, cols = layers.shape
    res = smap.res
    smap._ensure((col + 0.5) * res, (row + 0.5) * res, (col + cols - 0.5) * res, (row + rows - 0.5) * res)
    r0, c0 = row - smap.origin[0], col - smap.origin[1]
    sl = (slice(r0, r0 + rows), slice(c0, c0 + cols))
    free, obstacle, wall = layers
    said = free | obstacle
    explored, obst, walls, borrowed = smap.explored[sl], smap.obstacle[sl], smap.wall[sl], smap.borrowed[sl]
    open_ = said & (borrowed | ~(explored | obst))
    new_explored = np.where(open_, free & ~obstacle, explored)
    new_obstacle = np.where(open_, obstacle, obst)
    changed = int((new_explored != explored).sum() + (new_obstacle != obst).sum())
    smap.explored_cells += int(new_explored.sum()) - int(explored.sum())
    explored[...] = new_explored
    obst[...] = new_obstacle
    walls[...] = np.where(open_, wall, walls)
    borrowed |= open_
    smap.lender[sl][open_] = lender + 1
    if changed:
        smap.version += 1
        box = (row, row + rows, col, col + cols)
        b = smap._bbox
        smap._bbox = box if b is None else (min(b[0], box[0]), max(b[1], box[1]), min(b[2], box[2]),
                                            max(b[3], box[3]))
    return changed


def forget_lent(smap: SemanticMap, lender: int, row: int, col: int, rows: int, cols: int) -> int:
    """Forget the cells taken from `lender` in a window of the world grid
    (it refuted a patch forged in its name there). Returns how many."""
    sl, _ = _overlap(smap, row, col, rows, cols)
    if sl is None:
        return 0
    lent = smap.borrowed[sl] & (smap.lender[sl] == lender + 1)
    n = int(lent.sum())
    if n:
        smap.explored_cells -= int((smap.explored[sl] & lent).sum())
        for layer in (smap.explored, smap.obstacle, smap.wall, smap.borrowed):
            layer[sl] &= ~lent
        smap.version += 1
    return n


def forget_borrowed(smap: SemanticMap) -> int:
    """Drop every cell taken from a teammate (the robot holds still with
    nothing left to search, and looks again): a false patch that walled off
    the floor round it, or a teammate's view of floor where a goal it never
    saw stands, then counts for nothing. Returns how many cells it forgot."""
    b = smap.borrowed
    n = int(b.sum())
    if n:
        smap.explored_cells -= int((smap.explored & b).sum())
        smap.explored &= ~b
        smap.obstacle &= ~b
        smap.wall &= ~b
        b[...] = False
        smap.version += 1
    return n
