"""Episode metrics, each a small class with reset/update registered by name
(as habitat-lab's measures), over the events of the robots' actions. The
formulas, and how they relate to habitat-lab's and MultiON's, are in
docs/metrics.md.

- success: 1 if every goal was found.
- progress: goals found / m (MultiON's Progress).
- spl: success * L* / max(L*, L); L the sum of the robots' travelled paths.
- ppl: progress * L*_found / max(L*_found, L) with L to the episode's end.
- ppl_multion: the same with L the team's path up to the round in which the
  last found goal was found, as MultiON publishes PPL.
- makespan: the round in which the last goal was found (the episode's length
  when not every goal was found); time_spl: success * T* / max(T*, makespan).
- l_star (metres) and t_star (steps): the oracle's figures, so a result can be
  checked by hand.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Protocol


@dataclass
class StepEvent:
    """What one robot's action did."""

    robot: int
    action: str
    step: int
    distance: float = 0.0
    collided: bool = False
    teammate: bool = False  # the collision was into another robot
    found_category: str | None = None
    found_failed: bool = False


class PlanOracle(Protocol):
    def shortest(self, goals: frozenset[str]) -> float: ...

    def makespan_bound(self, goals: frozenset[str]) -> float: ...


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

    def value(self, others: dict[str, Any]) -> float:  # pragma: no cover - interface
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
        self.last_step = 0  # the robot step (the round, in lockstep) of the latest find

    def update(self, event: StepEvent) -> None:
        c = event.found_category
        if c is not None and c in self.ctx.goals and c not in self.categories:
            self.categories.append(c)
            self.last_step = max(self.last_step, event.step)

    def value(self, others: dict[str, Any]) -> float:
        return float(len(self.categories))


@register_metric
class Success(Metric):
    name = "success"

    def value(self, others: dict[str, Any]) -> float:
        return 1.0 if len(others["found"].categories) == len(self.ctx.goals) else 0.0


@register_metric
class Progress(Metric):
    name = "progress"

    def value(self, others: dict[str, Any]) -> float:
        return len(others["found"].categories) / len(self.ctx.goals)


@register_metric
class PathLength(Metric):
    name = "path_length"

    def reset(self, ctx: EpisodeContext) -> None:
        super().reset(ctx)
        self.total = 0.0
        self.by_step: dict[int, float] = {}  # team path travelled in each step index

    def update(self, event: StepEvent) -> None:
        self.total += event.distance
        if event.distance:
            self.by_step[event.step] = self.by_step.get(event.step, 0.0) + event.distance

    def value(self, others: dict[str, Any]) -> float:
        return self.total

    def up_to(self, step: int) -> float:
        """The team's path over steps 1..step (every robot's)."""
        return sum(d for s, d in self.by_step.items() if s <= step)


def _efficiency(best: float, travelled: float) -> float:
    return best / max(best, travelled) if max(best, travelled) > 0 else 1.0


@register_metric
class SPL(Metric):
    name = "spl"

    def value(self, others: dict[str, Any]) -> float:
        if others["success"].value(others) == 0.0:
            return 0.0
        best = self.ctx.oracle.shortest(frozenset(self.ctx.goals))
        return _efficiency(best, others["path_length"].value(others))


@register_metric
class PPL(Metric):
    """Progress weighted by path length, L the team's whole path to the
    episode's end (the definition of the first rounds)."""

    name = "ppl"

    def travelled(self, others: dict[str, Any]) -> float:
        return others["path_length"].value(others)

    def value(self, others: dict[str, Any]) -> float:
        found = others["found"].categories
        if not found:
            return 0.0
        best = self.ctx.oracle.shortest(frozenset(found))
        return others["progress"].value(others) * _efficiency(best, self.travelled(others))


@register_metric
class MultiONPPL(PPL):
    """PPL as MultiON publishes it: L is the path up to the last goal found;
    what the team walks after its last find does not count."""

    name = "ppl_multion"

    def travelled(self, others: dict[str, Any]) -> float:
        return others["path_length"].up_to(others["found"].last_step)


@register_metric
class Makespan(Metric):
    """Rounds until the last goal was found; the episode's length in rounds
    when the team did not find every goal."""

    name = "makespan"

    def value(self, others: dict[str, Any]) -> float:
        if others["success"].value(others) == 1.0:
            return float(others["found"].last_step)
        return others["steps"].value(others)


@register_metric
class TimeSPL(Metric):
    """success * T* / max(T*, makespan): SPL's form with time in steps in place
    of path length, T* a lower bound on the makespan."""

    name = "time_spl"

    def value(self, others: dict[str, Any]) -> float:
        if others["success"].value(others) == 0.0:
            return 0.0
        return _efficiency(self.ctx.oracle.makespan_bound(frozenset(self.ctx.goals)),
                           others["makespan"].value(others))


@register_metric
class LStar(Metric):
    """The oracle's L* in metres (the shortest team plan for every goal)."""

    name = "l_star"

    def value(self, others: dict[str, Any]) -> float:
        return self.ctx.oracle.shortest(frozenset(self.ctx.goals))


@register_metric
class TStar(Metric):
    """The oracle's T* in steps (the makespan bound for every goal)."""

    name = "t_star"

    def value(self, others: dict[str, Any]) -> float:
        return self.ctx.oracle.makespan_bound(frozenset(self.ctx.goals))


class _Counter(Metric):
    def reset(self, ctx: EpisodeContext) -> None:
        super().reset(ctx)
        self.count = 0

    def value(self, others: dict[str, Any]) -> float:
        return float(self.count)


@register_metric
class Collisions(_Counter):
    name = "collisions"

    def update(self, event: StepEvent) -> None:
        self.count += int(event.collided)


@register_metric
class TeammateCollisions(_Counter):
    """Of the collisions, the forward steps another robot blocked."""

    name = "teammate_collisions"

    def update(self, event: StepEvent) -> None:
        self.count += int(event.collided and event.teammate)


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

    def value(self, others: dict[str, Any]) -> float:
        return float(max(self.per_robot.values(), default=0))


class EpisodeScorer:
    """All registered metrics of one episode."""

    def __init__(self, goals: list[str], oracle: PlanOracle, num_robots: int, names: list[str] | None = None):
        self.ctx = EpisodeContext(list(goals), oracle, num_robots)
        wanted = names or list(METRICS)
        for dep in ("found", "success", "progress", "path_length", "steps", "makespan"):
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

    def summary(self) -> dict[str, Any]:
        out: dict[str, Any] = {n: self.value(n) for n in self.metrics if n != "found"}
        found: Any = self.metrics["found"]
        out["found"] = list(found.categories)
        return out
