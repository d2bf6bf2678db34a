"""Episode metrics (MultiON definitions, team level), each a small class with
reset/update registered by name, and the oracle that gives the shortest team
plan L* from geodesic distances on the ground-truth grid.

- success: 1 if every goal was found.
- progress: goals found / m.
- spl: success * L* / max(L*, L), L the sum of the robots' travelled paths.
- ppl: progress * L*_found / max(L*_found, L), L*_found the same oracle
  restricted to the goals that were found.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

import numpy as np
import skfmm


@dataclass
class StepEvent:
    """What one robot's action did."""

    robot: int
    action: str
    step: int
    distance: float = 0.0
    collided: bool = False
    found_category: str | None = None
    found_failed: bool = False


class PlanOracle(Protocol):
    def shortest(self, goals: frozenset[str]) -> float: ...


@dataclass
class EpisodeContext:
    goals: list[str]
    oracle: PlanOracle
    num_robots: int


class Metric:
    """A team-level metric: reset at episode start, update per robot event."""

    name: str = ""

    def reset(self, ctx: EpisodeContext) -> None:
        self.ctx = ctx

    def update(self, event: StepEvent) -> None:  # pragma: no cover - interface
        pass

    def value(self, others: dict[str, Metric]) -> float:  # pragma: no cover - interface
        raise NotImplementedError


METRICS: dict[str, type[Metric]] = {}


def register_metric(cls: type[Metric]) -> type[Metric]:
    METRICS[cls.name] = cls
    return cls


@register_metric
class Found(Metric):
    """The goal categories found, in order (a helper the others read)."""

    name = "found"

    def reset(self, ctx: EpisodeContext) -> None:
        super().reset(ctx)
        self.categories: list[str] = []

    def update(self, event: StepEvent) -> None:
        c = event.found_category
        if c is not None and c in self.ctx.goals and c not in self.categories:
            self.categories.append(c)

    def value(self, others: dict[str, Metric]) -> float:
        return float(len(self.categories))


@register_metric
class Success(Metric):
    name = "success"

    def value(self, others: dict[str, Metric]) -> float:
        return 1.0 if len(others["found"].categories) == len(self.ctx.goals) else 0.0


@register_metric
class Progress(Metric):
    name = "progress"

    def value(self, others: dict[str, Metric]) -> float:
        return len(others["found"].categories) / len(self.ctx.goals)


@register_metric
class PathLength(Metric):
    name = "path_length"

    def reset(self, ctx: EpisodeContext) -> None:
        super().reset(ctx)
        self.total = 0.0

    def update(self, event: StepEvent) -> None:
        self.total += event.distance

    def value(self, others: dict[str, Metric]) -> float:
        return self.total


@register_metric
class SPL(Metric):
    name = "spl"

    def value(self, others: dict[str, Metric]) -> float:
        if others["success"].value(others) == 0.0:
            return 0.0
        best = self.ctx.oracle.shortest(frozenset(self.ctx.goals))
        travelled = others["path_length"].value(others)
        return best / max(best, travelled) if max(best, travelled) > 0 else 1.0


@register_metric
class PPL(Metric):
    name = "ppl"

    def value(self, others: dict[str, Metric]) -> float:
        found = others["found"].categories
        if not found:
            return 0.0
        best = self.ctx.oracle.shortest(frozenset(found))
        travelled = others["path_length"].value(others)
        ratio = best / max(best, travelled) if max(best, travelled) > 0 else 1.0
        return others["progress"].value(others) * ratio


class _Counter(Metric):
    def reset(self, ctx: EpisodeContext) -> None:
        super().reset(ctx)
        self.count = 0

    def value(self, others: dict[str, Metric]) -> float:
        return float(self.count)


@register_metric
class Collisions(_Counter):
    name = "collisions"

    def update(self, event: StepEvent) -> None:
        self.count += int(event.collided)


@register_metric
class FailedFound(_Counter):
    name = "failed_found"

    def update(self, event: StepEvent) -> None:
        self.count += int(event.found_failed)


@register_metric
class Steps(Metric):
    """The largest step count of any robot: the episode's length in rounds."""

    name = "steps"

    def reset(self, ctx: EpisodeContext) -> None:
        super().reset(ctx)
        self.per_robot: dict[int, int] = {}

    def update(self, event: StepEvent) -> None:
        self.per_robot[event.robot] = max(self.per_robot.get(event.robot, 0), event.step)

    def value(self, others: dict[str, Metric]) -> float:
        return float(max(self.per_robot.values(), default=0))


class EpisodeScorer:
    """All registered metrics of one episode."""

    def __init__(self, goals: list[str], oracle: PlanOracle, num_robots: int, names: list[str] | None = None):
        self.ctx = EpisodeContext(list(goals), oracle, num_robots)
        wanted = names or list(METRICS)
        for dep in ("found", "success", "progress", "path_length"):
            if dep not in wanted:
                wanted.append(dep)
        self.metrics: dict[str, Metric] = {n: METRICS[n]() for n in wanted}
        for m in self.metrics.values():
            m.reset(self.ctx)

    def update(self, event: StepEvent) -> None:
        for m in self.metrics.values():
            m.update(event)

    def value(self, name: str) -> float:
        return self.metrics[name].value(self.metrics)

    def summary(self) -> dict:
        out = {n: self.value(n) for n in self.metrics if n != "found"}
        out["found"] = list(self.metrics["found"].categories)
        return out


# ------------------------------------------------------------------ oracle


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


class Oracle:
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
