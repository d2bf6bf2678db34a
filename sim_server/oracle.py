"""The oracle behind SPL, PPL and time_spl: the shortest team plan L* and the
makespan bound T*, exact on the house's ground-truth grid.

A robot's plan visits one reach cell (within REACH_RADIUS of the object) of
one instance of each goal it takes; a plan moves cell to cell and never jumps
inside a reach region. For one robot and a goal subset S, D_S(c) is the
shortest path from the robot's start to cell c that has passed through the
reach region of every goal in S. Looking at the last goal g of S whose region
the path enters for the first time, at cell c':

    D_{}(c) = geo(start, c)
    D_S(c)  = min over g in S, c' in R_g of D_{S-g}(c') + geo(c', c)

so each layer is one multi-source shortest-path search seeded with the layer
below it (a virtual source joined to every seed cell by its seed value). The
robot's shortest tour of S is min over g in S, c' in R_g of D_{S-g}(c'): the
tour ends where it first enters the last region. L* is the best split of the
goals among robots (sum of tours), T* the best split by the longest tour.

Geodesics are shortest paths on the 16-neighbour lattice of free cells (the
8 neighbours and the 8 knight moves, each edge its Euclidean length, no
corner cutting): within 2.7% of the straight line in every direction, and
never shorter than it.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra

FORWARD_STEP = 0.25  # metres per `forward`, as the world's

# (drow, dcol) and the cells each move passes beside: a move is allowed only
# when those cells are free too, so no path cuts a corner.
_MOVES: list[tuple[int, int, list[tuple[int, int]]]] = [
    (0, 1, []), (1, 0, []),
    (1, 1, [(0, 1), (1, 0)]), (1, -1, [(0, -1), (1, 0)]),
    (1, 2, [(0, 1), (1, 1)]), (2, 1, [(1, 0), (1, 1)]),
    (1, -2, [(0, -1), (1, -1)]), (2, -1, [(1, 0), (1, -1)]),
]


class GridGraph:
    """Free cells of a boolean grid as a sparse graph, plus one spare node
    (the last) that a search uses as its virtual source."""

    def __init__(self, free: np.ndarray, res: float):
        self.free = free
        self.res = res
        self.cells = np.argwhere(free)
        self.n = len(self.cells)
        self.index = np.full(free.shape, -1, dtype=np.int64)
        self.index[free] = np.arange(self.n)
        rows_, cols_ = free.shape
        src, dst, w = [], [], []
        r0, c0 = self.cells[:, 0], self.cells[:, 1]
        for dr, dc, beside in _MOVES:
            ok = np.ones(self.n, dtype=bool)
            for er, ec in [(dr, dc), *beside]:
                r1, c1 = r0 + er, c0 + ec
                inside = (r1 >= 0) & (r1 < rows_) & (c1 >= 0) & (c1 < cols_)
                ok &= inside
                ok[inside] &= free[r1[inside], c1[inside]]
            a = self.index[r0[ok], c0[ok]]
            b = self.index[r0[ok] + dr, c0[ok] + dc]
            length = math.hypot(dr, dc) * res
            src += [a, b]
            dst += [b, a]
            w += [np.full(len(a), length)] * 2
        src_ = np.concatenate(src) if src else np.zeros(0, np.int64)
        dst_ = np.concatenate(dst) if dst else np.zeros(0, np.int64)
        w_ = np.concatenate(w) if w else np.zeros(0)
        # The lattice in CSR form once, with an empty row for the virtual
        # source: a search only appends that row (its edges to the seeds).
        base = csr_matrix((w_, (src_, dst_)), shape=(self.n + 1, self.n + 1))
        self._data, self._indices, self._indptr = base.data, base.indices, base.indptr

    def edges(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The lattice's directed edges: (source, target, length) arrays."""
        src = np.repeat(np.arange(self.n + 1), np.diff(self._indptr))
        return src, self._indices.astype(np.int64), self._data

    def distances(self, seeds: np.ndarray) -> np.ndarray:
        """Shortest distance to every free cell from a set of cells with
        starting values (seeds: value per free cell, inf where none)."""
        seeded = np.flatnonzero(np.isfinite(seeds))
        if len(seeded) == 0:
            return np.full(self.n, np.inf)
        # csgraph treats a zero weight as no edge: lift every seed by 1 m and
        # take it off again.
        virtual = self.n
        indptr = self._indptr.copy()
        indptr[-1] += len(seeded)
        g = csr_matrix(
            (np.concatenate([self._data, seeds[seeded] + 1.0]),
             np.concatenate([self._indices, seeded.astype(self._indices.dtype)]), indptr),
            shape=(self.n + 1, self.n + 1),
        )
        d = dijkstra(g, directed=True, indices=virtual)[: self.n] - 1.0
        return np.maximum(d, 0.0)

    def cell_of(self, row: int, col: int) -> int:
        """The node of a cell; the nearest free cell's when it is not free."""
        if 0 <= row < self.free.shape[0] and 0 <= col < self.free.shape[1] and self.index[row, col] >= 0:
            return int(self.index[row, col])
        if self.n == 0:
            raise ValueError("the grid has no free cell")
        d2 = (self.cells[:, 0] - row) ** 2 + (self.cells[:, 1] - col) ** 2
        return int(np.argmin(d2))


def tour_costs(graph: GridGraph, start: int, regions: list[np.ndarray]) -> np.ndarray:
    """cost[S]: the shortest path from `start` that passes through every
    region in the subset S (bit k: regions[k]), without jumps; inf where a
    region cannot be reached. regions[k] holds node indices."""
    m = len(regions)
    full = 1 << m
    cost = np.full(full, np.inf)
    cost[0] = 0.0
    seeds = np.full(graph.n, np.inf)
    seeds[start] = 0.0
    layers: dict[int, np.ndarray] = {0: graph.distances(seeds)}
    # Layers by size: a layer is dropped once every superset one larger is built.
    for size in range(1, m + 1):
        nxt: dict[int, np.ndarray] = {}
        for s in range(1, full):
            if s.bit_count() != size:
                continue
            seeds = np.full(graph.n, np.inf)
            for k in range(m):
                if s >> k & 1 and len(regions[k]):
                    below = layers[s ^ (1 << k)]
                    np.minimum.at(seeds, regions[k], below[regions[k]])
            finite = seeds[np.isfinite(seeds)]
            cost[s] = float(finite.min()) if len(finite) else math.inf
            if size < m and math.isfinite(cost[s]):
                nxt[s] = graph.distances(seeds)
            elif size < m:
                nxt[s] = np.full(graph.n, np.inf)
        layers = nxt
    return cost


def best_split(costs: np.ndarray, combine: str) -> np.ndarray:
    """team[S] over robots added one at a time: the best division of the goal
    subset S among the robots, each robot's share costing costs[r, share].
    combine "sum": total of the shares (L*); "max": the largest share (T*)."""
    n_robots, full = costs.shape
    team = costs[0].copy()
    for r in range(1, n_robots):
        new = team.copy()
        for s in range(1, full):
            sub = s
            while sub:
                a, b = team[s ^ sub], costs[r, sub]
                v = a + b if combine == "sum" else max(a, b)
                if v < new[s]:
                    new[s] = v
                sub = (sub - 1) & s
        team = new
    return team


class Oracle:
    """L* (metres) and T* (steps) of one episode, for any subset of its goals.

    L*(F): the shortest sum of robot paths that together visit a reach cell of
    one instance of every goal in F (any order, any split among robots).
    T*(F): the least, over splits, of the longest robot's share in steps:
    ceil(tour / 0.25 m) forward moves plus one `found` per goal it takes. No
    turn is counted, so T* is a lower bound on the makespan of the plan.
    """

    def __init__(self, house, starts: list[tuple[float, float]], goals: list[str]):
        self.house = house
        self.starts = list(starts)
        self.goals = list(goals)
        self._team: tuple[np.ndarray, np.ndarray] | None = None

    def _build(self) -> tuple[np.ndarray, np.ndarray]:
        house = self.house
        spec = house.grid_spec()
        graph = GridGraph(house.reachable(), spec.res)
        regions = []
        for g in self.goals:
            mask = np.zeros(spec.shape, dtype=bool)
            for o in house.objects_of(g):
                mask |= house.reach_region(o)
            regions.append(graph.index[mask & graph.free])
        costs = np.array([tour_costs(graph, graph.cell_of(*spec.to_cell(x, y)), regions) for x, y in self.starts])
        # Steps per share: forward moves (a hair of slack for float error) plus its `found`s.
        subset_sizes = np.array([s.bit_count() for s in range(costs.shape[1])])
        steps = np.ceil(costs / FORWARD_STEP - 1e-9) + subset_sizes
        return best_split(costs, "sum"), best_split(steps, "max")

    def _mask(self, goals) -> int:
        bits = 0
        for g in goals:
            if g not in self.goals:
                raise KeyError(f"{g!r} is not a goal of this episode")
            bits |= 1 << self.goals.index(g)
        return bits

    def tables(self) -> tuple[np.ndarray, np.ndarray]:
        if self._team is None:
            self._team = self._build()
        return self._team

    def shortest(self, goals) -> float:
        """L* in metres for a subset of the goals."""
        return float(self.tables()[0][self._mask(goals)])

    def makespan_bound(self, goals) -> float:
        """T* in steps for a subset of the goals."""
        return float(self.tables()[1][self._mask(goals)])
