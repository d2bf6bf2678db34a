"""Where an episode's robot-steps go: every step a robot took counted under
one cause (`camon.protocol.STEP_CAUSES`: the robot says why it moved, the
simulator says whether it collided, and with what), per robot and for the
team, in the result JSON (`steps_by_cause`), the `camon run` table and the
eval table."""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from typing import Any

from camon.protocol import STEP_CAUSES

# What each cause means, for the tables' readers.
CAUSE_LABELS = {
    "path": "walking a path", "turn": "turning on a path", "look": "looking around a room",
    "approach": "approaching a goal and found", "yield": "yielding to a teammate",
    "recover": "recovering, backing off", "hold": "holding for the team", "idle": "idle, nothing reachable",
    "other": "no cause given", "collide_wall": "into a wall or furniture", "collide_teammate": "into a teammate",
}


def ordered_causes(by_cause: Mapping[str, int]) -> dict[str, int]:
    """Steps by cause in the order of STEP_CAUSES, the causes with none left out."""
    return {c: int(by_cause[c]) for c in STEP_CAUSES if by_cause.get(c)}


def team_causes(robots: Iterable[Mapping[str, int]]) -> dict[str, int]:
    """The team's robot-steps by cause: every robot's added up."""
    total: dict[str, int] = {}
    for r in robots:
        for c, n in r.items():
            total[c] = total.get(c, 0) + n
    return ordered_causes(total)


def steps_table(result: Mapping[str, Any]) -> list[str]:
    """`camon run`'s table of the steps by cause, a row per robot and the
    team's, each cause as a share of the row's steps."""
    agents = [a for a in result.get("agents", []) if a.get("steps_by_cause")]
    team = result.get("steps_by_cause") or {}
    if not team:
        return []
    causes = list(team)
    head = f"{'robot':<7}{'steps':>7}" + "".join(f"{c:>{max(len(c), 5) + 2}}" for c in causes)
    lines = ["", "where the steps went (% of each row's steps; docs/metrics.md)", head]
    for name, by in [*((str(a["id"]), a["steps_by_cause"]) for a in agents), ("team", team)]:
        n = sum(by.values())
        lines.append(f"{name:<7}{n:>7}" + "".join(f"{100 * by.get(c, 0) / max(n, 1):>{max(len(c), 5) + 2}.1f}"
                                                   for c in causes))
    return lines
