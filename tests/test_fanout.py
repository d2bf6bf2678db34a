"""A team that fans out (camon.robot.fanout): the rules on hand-computed
cases, a frontier choice they change, what a robot believes of a
teammate's heading, and a real episode where a robot started between
chairs and a wall gets out."""

import math
from types import SimpleNamespace

import numpy as np
import pytest

from camon.bus import Sample
from camon.protocol import Traffic, encode
from camon.robot.explore import Exploration
from camon.robot.fanout import (
    HEADING_COST_M,
    HEADING_NEAR_M,
    PATH_NEARER_COST_M,
    heading_cost,
    nearer_by_path,
    taken_by_lower_id,
    teammate_fields,
)
from camon.robot.motion import PlanGrid, distance_field
from camon.robot.traffic import Teammate
from camon.robot.tuning import TURN_COST_M
from camon.team.checks import House
from camon.team.traffic import TrafficView


def _grid(w: float = 10.0, h: float = 6.0, wall_x: float | None = None) -> PlanGrid:
    a = np.ones((int(h / 0.1), int(w / 0.1)), bool)
    if wall_x is not None:  # a wall across the floor at x, open for its top metre
        c = int(wall_x / 0.1)
        a[: int((h - 1.0) / 0.1), c:c + 2] = False
    return PlanGrid(a, 0.1, 0.0, 0.0, a.copy(), None)


def _mate(rid, x, y, goal=None):
    return Teammate(rid, x, y, (), 0.0, False, goal)


def test_a_frontier_near_a_teammates_heading_costs_more_the_nearer_the_more():
    assert heading_cost((3.0, 3.0), []) == 0.0
    assert heading_cost((3.0, 3.0), [(3.0, 3.0)]) == HEADING_COST_M
    assert heading_cost((3.0, 3.0), [(3.0, 3.0 + HEADING_NEAR_M / 2)]) == pytest.approx(HEADING_COST_M / 2)
    assert heading_cost((0.0, 0.0), [(HEADING_NEAR_M, 0.0)]) == 0.0
    # The nearest heading counts: 6 m * (1 - 2/8) = 4.5.
    assert heading_cost((0.0, 0.0), [(7.0, 0.0), (0.0, 2.0)]) == pytest.approx(4.5)


def test_a_kept_frontier_goes_to_the_lower_id_only():
    mates = [_mate(1, 0.0, 0.0, goal=(5.0, 5.0)), _mate(3, 0.0, 0.0, goal=(9.0, 9.0)), _mate(0, 0.0, 0.0)]
    assert taken_by_lower_id((5.5, 5.5), 2, mates)  # robot 1 heads 0.7 m from it
    assert not taken_by_lower_id((5.5, 5.5), 0, mates)  # robot 0 keeps its own
    assert not taken_by_lower_id((9.0, 9.0), 2, mates)  # robot 3 is higher: robot 2 keeps it
    assert not taken_by_lower_id((0.0, 0.0), 2, mates)  # robot 0 heads nowhere


def test_nearer_by_the_way_there_not_by_a_straight_line():
    grid = _grid(wall_x=5.0)
    me = np.zeros(grid.traversable.shape, bool)
    me[30, 20] = True  # (2.0, 3.0)
    mine = distance_field(grid.traversable, me, grid.res)
    frontier = grid.cell(4.0, 3.0)  # 2 m from this robot, west of the wall
    beyond = [_mate(1, 6.0, 3.0)]  # 2 m east of it in a straight line, behind the wall
    beside = [_mate(1, 3.5, 3.0)]  # 0.5 m from it, this side
    d = float(mine[frontier])
    assert d == pytest.approx(2.0, abs=0.1)
    assert not nearer_by_path(frontier, d, teammate_fields(grid, beyond))
    assert nearer_by_path(frontier, d, teammate_fields(grid, beside))
    assert teammate_fields(grid, [_mate(1, 50.0, 50.0)]) == []  # off this robot's map: no field


def _explorer(heard, yaw=math.pi / 2):
    """Facing north by default: frontiers east and west are as many turns away."""
    agent = SimpleNamespace(id=1, pose=(5.0, 3.0, yaw), explorer="camon", _bad_frontiers=[], teammates_seen=[],
                            team=SimpleNamespace(traffic=lambda: heard, unknown_rooms=lambda: []))
    return Exploration(agent)


def test_a_teammates_heading_turns_the_choice_the_other_way():
    grid = _grid()
    here = np.zeros(grid.traversable.shape, bool)
    here[30, 50] = True  # (5.0, 3.0)
    dist = distance_field(grid.traversable, here, grid.res)
    west, east = (2.0, 3.0, 10), (8.0, 3.0, 10)  # the same size, the same way off
    assert _explorer([])._pick_frontier(grid, [west, east], dist, []) == (2.0, 3.0)  # a tie: the first
    going_west = [_mate(0, 5.0, 3.5, goal=(2.5, 3.0))]
    assert _explorer(going_west)._pick_frontier(grid, [west, east], dist, going_west) == (8.0, 3.0)
    # A teammate standing nearer the west one (by 3 m, by path) leaves it too.
    standing = [_mate(0, 2.5, 3.0)]
    assert _explorer(standing)._pick_frontier(grid, [west, east], dist, standing) == (8.0, 3.0)
    assert PATH_NEARER_COST_M > 0


def test_a_frontier_behind_costs_the_turns_to_face_it():
    grid = _grid()
    here = np.zeros(grid.traversable.shape, bool)
    here[30, 50] = True  # (5.0, 3.0)
    dist = distance_field(grid.traversable, here, grid.res)
    behind, ahead = (2.5, 3.0, 10), (8.0, 3.0, 10)  # 2.5 m west, 3 m east
    facing_east = _explorer([], yaw=0.0)
    # West: 2.5 m and six turns (4.5 m); east: 3 m and none.
    assert facing_east._pick_frontier(grid, [behind, ahead], dist, []) == (8.0, 3.0)
    assert _explorer([], yaw=math.pi)._pick_frontier(grid, [behind, ahead], dist, []) == (2.5, 3.0)
    # Facing north both are three turns off: the nearer wins, as before.
    assert _explorer([])._pick_frontier(grid, [behind, ahead], dist, []) == (2.5, 3.0)
    assert TURN_COST_M * 6 > 0.5


def test_a_heading_from_numpy_goes_on_the_wire():
    """A point from the grid is numpy's; the heading the traffic carries is
    plain floats (seed 417 alone: the encoder refused a numpy.float64 and the
    robot's episode ended)."""
    from camon.robot.agent import Agent

    a = Agent(0, ["bed"])
    grid = _grid()
    a.pose = (1.0, 1.0, 0.0)
    a.exploration._go(grid, (np.float64(4.123), np.float64(2.0)))
    assert a.heading == (4.12, 2.0) and all(type(v) is float for v in a.heading)
    put = []
    view = TrafficView(SimpleNamespace(put=lambda *args, **kw: put.append(args)), 0,
                       lambda: House(("bed",), 3, (0.0, 0.0, 10.0, 8.0)), lambda: 5.0, 2.0, lambda *a: None)
    view.tell(5, 1.0, 1.0, 0.0, [], goal=a.heading)
    assert len(put) == 1


def test_what_a_robot_believes_of_a_teammates_heading():
    drops = []
    house = House(("bed",), 3, (0.0, 0.0, 10.0, 8.0))
    view = TrafficView(SimpleNamespace(put=lambda *a, **kw: None), 0, lambda: house, lambda: 5.0, 2.0,
                       lambda reason, *a: drops.append(reason))

    def said(**kw):
        t = Traffic(robot=1, round=5, x=1.0, y=1.0, yaw=0.0, **kw)
        view.on_traffic(Sample("team/traffic/1", encode(t)))

    said(goal=(4.0, 5.0))
    assert [t.goal for t in view.teammates({0, 1})] == [(4.0, 5.0)]
    said(goal=(400.0, 5.0))  # a heading out of the house: dropped, the last one stands
    said(goal=(math.nan, 5.0))  # not a number: the codec refuses it
    assert drops == ["traffic_out_of_house", "malformed_traffic"]
    assert [t.goal for t in view.teammates({0, 1})] == [(4.0, 5.0)]
    said()
    assert [t.goal for t in view.teammates({0, 1})] == [None]


@pytest.mark.slow
def test_a_robot_started_between_chairs_and_a_wall_gets_out(tmp_path):
    """Seed 200 at 3 robots: robot 1 starts where every frontier's own cell
    is off its planning grid; it held still for the whole episode until the
    frontiers were measured from the free cells beside them."""
    from camon.tools.launcher import RunConfig
    from camon.tools.local_team import run_team

    res = run_team(RunConfig(agents=3, seed=200, goals=4, max_steps=40, house="medium", log_dir=str(tmp_path)))
    one = next(a for a in res["agents"] if a["id"] == 1)
    assert one["path_length"] > 1.0, one
    assert one["steps_by_cause"].get("hold", 0) == 0, one
