"""The L* of the first rounds, kept only to compare against: it chains the
closest pair of cells between goal regions, so a plan may enter a region at one
cell and leave from another (a jump), and it is too short. Geodesics by the
Fast Marching Method, as it had them."""

from __future__ import annotations

import math

import numpy as np
import skfmm


def geodesic_from(traversable: np.ndarray, source: np.ndarray, res: float) -> np.ndarray:
    """Geodesic distance (metres) from a set of cells over traversable cells,
    by the Fast Marching Method; inf where unreachable."""
    if not source.any():
        return np.full(traversable.shape, np.inf)
    phi = np.where(source, -1.0, 1.0)
    phi = np.ma.MaskedArray(phi, mask=~(traversable | source))
    d = skfmm.distance(phi, dx=res)
    # skfmm puts the zero level set half a cell from the source cells' centres;
    # add it back so distances run centre to centre.
    out = np.asarray(d.filled(np.inf), dtype=np.float64) + 0.5 * res
    out[source] = 0.0
    out[out < 0] = 0.0
    return out


def best_team_plan(start_dist: np.ndarray, inst_dist: np.ndarray, inst_cat: list[int], goals: list[int]) -> float:
    """Shortest sum of robot paths that together visit one instance of every
    goal: an exact dynamic programme over goal subsets.

    start_dist[r, i]: robot r's start to instance i; inst_dist[i, j]: instance
    i to instance j; inst_cat[i]: the goal index of instance i.
    """
    m = len(goals)
    if m == 0:
        return 0.0
    n_robots, n_inst = start_dist.shape
    full = (1 << m) - 1
    bit = {g: 1 << k for k, g in enumerate(goals)}
    inst_bits = [bit.get(c, 0) for c in inst_cat]
    # cost[r][S]: one robot alone visiting the goal subset S (any order).
    cost = np.full((n_robots, full + 1), np.inf)
    cost[:, 0] = 0.0
    for r in range(n_robots):
        dp = np.full((full + 1, n_inst), np.inf)
        for i in range(n_inst):
            if inst_bits[i]:
                dp[inst_bits[i], i] = start_dist[r, i]
        for s in range(1, full + 1):
            for i in range(n_inst):
                v = dp[s, i]
                if not math.isfinite(v):
                    continue
                for j in range(n_inst):
                    b = inst_bits[j]
                    if b and not s & b:
                        nv = v + inst_dist[i, j]
                        if nv < dp[s | b, j]:
                            dp[s | b, j] = nv
            cost[r, s] = dp[s].min()
    # Split the goals among robots: team[S] over robots added one by one.
    team = cost[0].copy()
    for r in range(1, n_robots):
        new = team.copy()
        for s in range(1, full + 1):
            sub = s
            while sub:
                v = team[s ^ sub] + cost[r, sub]
                if v < new[s]:
                    new[s] = v
                sub = (sub - 1) & s
        team = new
    return float(team[full])


class LegacyOracle:
    """L* for an episode: geodesics on the house's ground-truth grid from each
    robot's start to the reach region (within 1 m) of each goal instance."""

    def __init__(self, house, starts: list[tuple[float, float]], goals: list[str]):
        self.house = house
        self.starts = starts
        self.goals = list(goals)
        self._cache: dict[frozenset[str], float] = {}
        self._tables: tuple[np.ndarray, np.ndarray, list[int]] | None = None

    def _build(self) -> tuple[np.ndarray, np.ndarray, list[int]]:
        house = self.house
        spec = house.grid_spec()
        free = house.reachable()
        instances = [(gi, o) for gi, g in enumerate(self.goals) for o in house.objects_of(g) if house.is_reachable(o)]
        regions = [house.reach_region(o) for _, o in instances]
        fields = [geodesic_from(free, reg, spec.res) for reg in regions]
        start_dist = np.zeros((len(self.starts), len(instances)))
        for r, (x, y) in enumerate(self.starts):
            row, col = spec.to_cell(x, y)
            for i, f in enumerate(fields):
                start_dist[r, i] = f[row, col]
        inst_dist = np.zeros((len(instances), len(instances)))
        for i, f in enumerate(fields):
            for j, reg in enumerate(regions):
                inst_dist[i, j] = 0.0 if i == j else float(f[reg].min())
        return start_dist, inst_dist, [gi for gi, _ in instances]

    def shortest(self, goals: frozenset[str]) -> float:
        if goals not in self._cache:
            if self._tables is None:
                self._tables = self._build()
            start_dist, inst_dist, inst_cat = self._tables
            idx = [self.goals.index(g) for g in goals]
            self._cache[goals] = best_team_plan(start_dist, inst_dist, inst_cat, idx)
        return self._cache[goals]
