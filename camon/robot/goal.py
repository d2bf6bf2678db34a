"""Goal approach: which goals remain, going for a mapped goal instance, and
calling `found` within reach."""

from __future__ import annotations

import logging
import math
from typing import TYPE_CHECKING, cast

import cv2
import numpy as np

from camon.robot.motion import (
    cost_field,
    next_action,
    turn_towards,
)
from camon.robot.state import AgentParts
from camon.robot.tuning import REACH_M, REACH_MIN_M, RETRY_NEW_CELLS, VISIBLE_PX

if TYPE_CHECKING:
    from camon.robot.agent import Agent, AgentObservation

log = logging.getLogger("camon.agent")


class GoalApproach:
    """Going for the goals: remaining ones, a mapped instance, `found` within
    reach. A part of `Agent`, over the state it declares (`AgentParts`)."""

    def __init__(self, agent: AgentParts):
        self.agent = agent

    def remaining(self) -> list[str]:
        """Goals to search for: not found, not held by a live teammate."""
        taken = self.agent.my_found | self.agent.team.found()
        others = {g for r in self.agent.team.others() if r.alive for g in r.locks}
        return [g for g in self.agent.goals if g not in taken and g not in others]

    def _to_approach(self) -> set[str]:
        """Goals worth approaching once mapped: a teammate's lock (a room's
        likely goal) never keeps a robot from a goal it has mapped itself; a
        teammate going for one it saw does, unless this robot said it first
        (the lower id wins when both said it in one round)."""
        taken = self.agent.my_found | self.agent.team.found()
        sighted = self.agent.team.sightings()
        return {g for g in self.agent.goals if g not in taken
                and not (g in sighted and sighted[g] != self.agent.id
                         and (g not in self.agent._sighted or sighted[g] < self.agent.id))}

    def _on_found(self, obs: AgentObservation) -> None:
        if obs.found:
            cat = obs.found_category
            log.info("robot %d found %s at step %d", self.agent.id, cat, obs.step)
            self.agent.my_found.add(cat)
            self.agent.team.report_found(cast("Agent", self.agent), cat)
            if cat in self.agent.locks:
                self.agent.locks.remove(cat)
        else:
            self.agent.stats.failed_found += 1
            inst = self._goal_instance()
            if inst is not None:
                self.agent.rejected[inst] = self.agent.rejected.get(inst, 0) + 1
                tried = self.agent._found_try
                if tried is not None and tried[0] == inst:
                    # The map put the object a little nearer than it is (seed
                    # 44 at 6 robots: mapped 0.95 m away, 1.01 m in truth, and
                    # two robots gave it up): come nearer before calling again.
                    self.agent.reach[inst] = max(REACH_MIN_M, min(self.agent.reach.get(inst, REACH_M), tried[1] - 0.15))
        self.agent._found_try = None

    def _goal_instance(self) -> int | None:
        best, best_d = None, math.inf
        wanted = self._to_approach()
        x, y, _ = self.agent.pose
        usable: set[str] = set()
        for inst in self.agent.map.instances.values():
            if inst.category not in wanted or not self._usable(inst):
                continue
            usable.add(inst.category)
            px, py = inst.position()
            d = math.dist((px, py), (x, y))
            if d < best_d:
                best, best_d = inst.instance, d
        # Tell the team what this robot goes for, and what it gave up on.
        for g in sorted(self.agent._sighted - usable):
            self.agent._sighted.discard(g)
            if g not in self.agent.my_found | self.agent.team.found():
                self.agent.team.report_sighting(cast("Agent", self.agent), g, None, gave_up=True)
        if best is not None and self.agent.map.instances[best].category not in self.agent._sighted:
            inst = self.agent.map.instances[best]
            self.agent._sighted.add(inst.category)
            px, py = inst.position()
            self.agent.team.report_sighting(cast("Agent", self.agent), inst.category, (round(px, 2), round(py, 2)))
        return best

    def _usable(self, inst) -> bool:
        """Not given up on; one given up on (rejected twice) is tried again
        once the map around it has changed (seen from elsewhere, a way found)."""
        if self.agent.rejected.get(inst.instance, 0) < 2:
            return True
        around = self._known_around(inst)
        was = self.agent._rejected_view.setdefault(inst.instance, around)
        if around - was >= RETRY_NEW_CELLS:
            self.agent.rejected[inst.instance] = 0
            del self.agent._rejected_view[inst.instance]
            return True
        return False

    def _known_around(self, inst) -> int:
        """Known cells of the map within 1.5 m of the instance."""
        px, py = inst.position()
        r, c = self.agent.map.world_to_cell(px, py)
        k = int(1.5 / self.agent.map.res)
        r0, c0 = max(0, int(r) - k), max(0, int(c) - k)
        return int(self.agent.map.explored[r0:int(r) + k + 1, c0:int(c) + k + 1].sum()
                   + self.agent.map.obstacle[r0:int(r) + k + 1, c0:int(c) + k + 1].sum())

    def _goal_action(self, obs: AgentObservation) -> tuple[str, str] | None:
        inst_id = self._goal_instance()
        if inst_id is None:
            return None
        inst = self.agent.map.instances[inst_id]
        cells = inst.cell_array()
        res = self.agent.map.res
        wx, wy = (cells[:, 1] + 0.5) * res, (cells[:, 0] + 0.5) * res
        x, y, yaw = self.agent.pose
        dists = np.hypot(wx - x, wy - y)
        d = float(dists.min())
        reach = self.agent.reach.get(inst_id, REACH_M)
        if d <= reach:
            visible = int((obs.instance == inst_id).sum()) if obs.instance is not None else 0
            if visible >= VISIBLE_PX:
                self.agent.stats.found_calls += 1
                self.agent._found_try = (inst_id, d)
                return "found", "found"
            near = dists <= d + 0.3
            heading = math.atan2(float(wy[near].mean()) - y, float(wx[near].mean()) - x)
            turn = turn_towards(yaw, heading)
            if turn is not None:
                return turn, "face_object"
            # Facing it and still not in view: too near for a level camera
            # to see a low object, or hidden. Step back and come again, twice.
            self.agent.rejected[inst_id] = self.agent.rejected.get(inst_id, 0) + 1
            if d < 0.75:
                self.agent.queue = [("left", "back_off")] * 5 + [("forward", "back_off")] * 2
                return "left", "back_off"
            return None
        grid = self.agent.exploration._grid()
        goal = np.zeros(grid.traversable.shape, bool)
        rr = np.floor((wy - grid.oy) / grid.res).astype(int)
        cc = np.floor((wx - grid.ox) / grid.res).astype(int)
        ok = (rr >= 0) & (rr < goal.shape[0]) & (cc >= 0) & (cc < goal.shape[1])  # type: ignore[misc]
        goal[rr[ok], cc[ok]] = True
        src = goal.astype(np.uint8)

        def disk(radius_m: float) -> np.ndarray:
            k = int(2 * radius_m / grid.res) | 1
            return cv2.dilate(src, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (k, k))).astype(bool)

        # A ring 0.6-0.85 m from the object: near enough for `found`, far
        # enough to have it in view.
        target = disk(reach - 0.1) & ~disk(min(0.6, reach - 0.2)) & grid.traversable
        if not target.any():
            target = disk(reach - 0.1) & grid.traversable
        if not target.any():
            if self.agent.exploration._coarse_failed():
                return self._goal_action(obs)
            self.agent.rejected[inst_id] = self.agent.rejected.get(inst_id, 0) + 1
            return None
        step = self.agent.exploration._follow(
            next_action(grid, cost_field(grid, target, (x, y)), x, y, yaw, tolerance_m=0.05), "goto_object")
        if step.reached:
            near = dists <= d + 0.3
            turn = turn_towards(yaw, math.atan2(float(wy[near].mean()) - y, float(wx[near].mean()) - x))
            if turn is not None:
                return turn, "face_object"
            self.agent.rejected[inst_id] = self.agent.rejected.get(inst_id, 0) + 1
            return None
        if not step.reachable:
            if self.agent.exploration._coarse_failed():
                return self._goal_action(obs)
            self.agent.rejected[inst_id] = self.agent.rejected.get(inst_id, 0) + 1
            return None
        return step.action, "goto_object"
