"""A team that fans out: what a robot's choice of frontier makes of where
its teammates are and where they head, as their traffic says
(camon.team.traffic). Coordinated multi-robot exploration (Burgard et al.
2005) lowers a target's worth to the others once one robot is assigned
it; here each robot does it for itself, in the simulator's turns, from
the heading every teammate puts in its traffic each step:

- a frontier near where a teammate heads costs more, the nearer the more
  (`heading_cost`): the others leave that part of the house to it;
- a frontier a teammate stands nearer to, by the way there on this robot's
  own map, costs more (`nearer_by_path`): robots that start together take
  different ways out, not the same nearest frontier;
- a robot drops the frontier it keeps once a teammate with a lower id heads
  near it (`taken_by_lower_id`), and the lower id keeps its own: ids are a
  total order, so two robots cannot hand one frontier back and forth.

Independent robots hear no traffic, so none of this is theirs: they spread
out only from the teammates they see (`Exploration._teammate_cost`)."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from camon.robot.motion import PlanGrid, distance_field
from camon.robot.traffic import Teammate

HEADING_NEAR_M = 8.0  # a frontier within this of a teammate's heading costs more ...
HEADING_COST_M = 6.0  # ... up to this much, falling to nothing at HEADING_NEAR_M
TAKEN_NEAR_M = 2.5  # a kept frontier this near a lower id's heading is given up
PATH_NEARER_M = 0.5  # a frontier a teammate is this much nearer to, by path, ...
PATH_NEARER_COST_M = 3.0  # ... costs this much more
_FROM_CELLS = 3  # a teammate's distances are measured from the free cells this near it (0.3 m on the coarse grid)


def heading_cost(point: tuple[float, float], headings: Sequence[tuple[float, float]]) -> float:
    """What a frontier costs more for the nearest teammate's heading: from
    HEADING_COST_M on the heading itself down to 0 at HEADING_NEAR_M."""
    near = min((math.dist(point, h) for h in headings), default=math.inf)
    return HEADING_COST_M * max(0.0, 1.0 - near / HEADING_NEAR_M)


def taken_by_lower_id(point: tuple[float, float], me: int, teammates: Sequence[Teammate]) -> bool:
    """A teammate with a lower id heads within TAKEN_NEAR_M of the point."""
    return any(t.robot < me and t.goal is not None and math.dist(point, t.goal) < TAKEN_NEAR_M for t in teammates)


def teammate_fields(grid: PlanGrid, teammates: Sequence[Teammate]) -> list[np.ndarray]:
    """The distance, by the way there on this robot's grid, from the nearest
    teammate to every cell (one march from the free cells within
    _FROM_CELLS of where each stands, which is the least of each one's own:
    one field for the team, not one a teammate); none when no teammate is on
    the grid with a free cell near it."""
    near = np.zeros(grid.traversable.shape, bool)
    k = _FROM_CELLS
    for t in teammates:
        r, c = grid.cell(t.x, t.y)
        if grid.inside(r, c):
            near[max(0, r - k):r + k + 1, max(0, c - k):c + k + 1] = True
    near &= grid.traversable
    return [distance_field(grid.traversable, near, grid.res)] if near.any() else []


def nearer_by_path(cell: tuple[int, int], mine: float, fields: Sequence[np.ndarray]) -> bool:
    """A teammate is PATH_NEARER_M or more nearer to the cell than this robot (`mine` away)."""
    return any(float(f[cell]) < mine - PATH_NEARER_M for f in fields)
