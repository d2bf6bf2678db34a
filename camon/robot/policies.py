"""Simple robot policies that need no map: the scripted baseline that `camon
run` used before the full CAMON robot, and the benchmark's instant replier.

They see only the current frame: go for a remaining goal in view, call
`found` when it is within reach, otherwise wander and turn away from walls.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from camon.protocol.categories import CATEGORY_ID

REACH_M = 0.9


class RandomWalk:
    """Wander, steer towards a visible goal, claim it when close."""

    def __init__(self, seed: int = 0):
        self.rng = np.random.default_rng(seed)
        self.goals: set[str] = set()
        self.found: set[str] = set()
        self._turning = 0
        self._turn_dir = "left"
        self._cooldown = 0
        self._avoid = 0  # steps of plain wandering after bumping while steering to a goal

    def set_goals(self, goals: list[str], found: Sequence[str] = ()) -> None:
        self.goals = set(goals)
        self.found = set(found)

    def act(self, depth: np.ndarray, semantic: np.ndarray, collided: bool) -> str:
        h, w = depth.shape
        self._cooldown = max(0, self._cooldown - 1)
        self._avoid = max(0, self._avoid - 1)
        remaining = [CATEGORY_ID[g] for g in self.goals - self.found]
        if collided and remaining and self._avoid == 0:
            # Something low or beside the goal is in the way: wander off a while
            # instead of pushing into it.
            self._avoid = 8
        if remaining and self._avoid == 0:
            mask = np.isin(semantic, remaining)
            if mask.sum() >= 30:
                near = mask & (depth > 0) & (depth <= REACH_M)
                if near.sum() >= 30 and self._cooldown == 0:
                    self._cooldown = 6
                    return "found"
                cols = np.nonzero(mask)[1]
                centre = cols.mean() / w
                # The dead band is wider than one 30-degree turn (about 0.38
                # of the 79-degree view), so steering cannot oscillate.
                if centre < 0.3:
                    return "left"
                if centre > 0.7:
                    return "right"
                if not self._blocked(depth, 0.45):
                    return "forward"
                self._avoid = 8
        if self._turning > 0:
            self._turning -= 1
            return self._turn_dir
        blocked = self._blocked(depth, 0.6)
        if collided or blocked:
            self._turning = int(self.rng.integers(1, 4))
            self._turn_dir = "left" if self.rng.random() < 0.5 else "right"
            return self._turn_dir
        if self.rng.random() < 0.1:
            return "left" if self.rng.random() < 0.5 else "right"
        return "forward"

    @staticmethod
    def _blocked(depth: np.ndarray, within: float) -> bool:
        """Something nearer than `within` in the middle of the view (a reading
        of 0 is nearer than the sensor's minimum range)."""
        h, w = depth.shape
        ahead = depth[h // 3: 2 * h // 3, w // 3: 2 * w // 3]
        valid = ahead[ahead > 0]
        return valid.size < ahead.size * 0.5 or float(np.percentile(valid, 10)) < within


class Scripted:
    """A fixed pseudo-random action sequence, computed in microseconds: the
    benchmark's client, so that it measures the server and not the robot."""

    def __init__(self, seed: int = 0):
        self.rng = np.random.default_rng(seed)

    def act(self, depth: np.ndarray, semantic: np.ndarray, collided: bool) -> str:
        return "left" if collided else ("forward", "forward", "left", "right")[int(self.rng.integers(4))]
