"""Motion on small hand-made grids with known answers, the robot's loop on
real episodes, and its trajectories."""

import asyncio
import math

import networkx as nx
import numpy as np
import pytest

from camon.planning import Option, RobotRecord
from camon.robot.agent import Agent, AgentObservation
from camon.robot.motion import (
    PlanGrid,
    StuckDetector,
    back_out,
    cost_field,
    descend,
    distance_field,
    escape_plan,
    midterm_goal,
    nearest_room_point,
    next_action,
)
from camon.robot.perception.mapping import SemanticMap
from camon.robot.team_link import Assignment, IndependentTeam
from camon.tools.solo import run_solo
from sim_server.world import World, WorldConfig
from tests.helpers import on_both_cores, sweep
from tests.helpers.bench import bench_rows


def grid_of(rows: list[str], res=0.1) -> PlanGrid:
    """'#' blocked, '.' free; row 0 at the bottom (y grows upwards)."""
    a = np.array([[ch != "#" for ch in r] for r in reversed(rows)])
    return PlanGrid(a, res, 0.0, 0.0, a.copy(), None)


def test_distance_field_straight_and_around():
    g = grid_of(["..........",
                 "..........",
                 ".....#....",
                 ".....#....",
                 ".....#...."])
    goal = np.zeros_like(g.traversable)
    goal[0, 9] = True
    d = distance_field(g.traversable, goal, g.res)
    assert d[0, 9] == 0.0
    assert d[0, 6] == pytest.approx(0.3, abs=0.02)  # straight along the row
    # Blocked straight on: around the wall top (up 3 rows, over, down).
    assert d[0, 4] > 0.5 + 0.4
    assert np.isinf(d[1, 5])


def test_next_action_turns_then_goes():
    g = grid_of(["." * 20] * 20)
    goal = np.zeros_like(g.traversable)
    goal[10, 18] = True  # east of the robot
    d = distance_field(g.traversable, goal, g.res)
    x, y = g.world(10, 3)
    assert next_action(g, d, x, y, 0.0).action == "forward"
    assert next_action(g, d, x, y, math.pi / 2).action == "right"
    assert next_action(g, d, x, y, -math.pi / 2).action == "left"
    # Within a little over half a turn (16 degrees) it goes straight: no see-saw.
    assert next_action(g, d, x, y, math.radians(15)).action == "forward"
    gx, gy = g.world(10, 18)
    assert next_action(g, d, gx, gy, 0.0).reached


def test_next_action_unreachable():
    g = grid_of(["....#....", "....#....", "....#...."])
    goal = np.zeros_like(g.traversable)
    goal[1, 8] = True
    d = distance_field(g.traversable, goal, g.res)
    x, y = g.world(1, 1)
    assert not next_action(g, d, x, y, 0.0).reachable


def test_descend_follows_the_gradient():
    g = grid_of(["......", "......", "......"])
    goal = np.zeros_like(g.traversable)
    goal[1, 5] = True
    d = distance_field(g.traversable, goal, g.res)
    path = descend(d, (1, 0), 20)
    assert path[-1] == (1, 5) and all(d[a] >= d[b] for a, b in zip(path, path[1:], strict=False))


def test_cost_field_keeps_off_walls():
    # A wide corridor: the slow-near-walls cost makes the middle the fastest way.
    g = grid_of(["#" * 30] + ["." * 30] * 9 + ["#" * 30])
    import cv2

    from camon.robot.motion import ROBOT_RADIUS

    free = g.traversable.astype(np.uint8)
    g.clearance = cv2.distanceTransform(free, cv2.DIST_L2, 5) * g.res
    g.traversable = g.clearance > ROBOT_RADIUS
    goal = np.zeros_like(g.traversable)
    goal[:, 28] = g.traversable[:, 28]
    t = cost_field(g, goal)
    mid = t[5, 2]
    edge = t[2, 2]
    assert np.isfinite(mid) and mid < edge


def test_banded_cost_field_gives_the_same_steps_as_the_whole_field():
    # A room with walls and pillars; goals near and far, robots all over it.
    import cv2

    from camon.robot.motion import ROBOT_RADIUS

    rng = np.random.default_rng(4)
    rows = ["#" * 80] + ["#" + "." * 78 + "#"] * 58 + ["#" * 80]
    a = np.array([[ch != "#" for ch in r] for r in rows])
    a[10:50, 40] = False  # a wall with a way round it
    for _ in range(25):
        r, c = rng.integers(3, 57), rng.integers(3, 77)
        a[r:r + 3, c:c + 3] = False
    g = PlanGrid(a, 0.1, 0.0, 0.0, a.copy(), None)
    g.clearance = cv2.distanceTransform(a.astype(np.uint8), cv2.DIST_L2, 5) * g.res
    g.traversable = g.clearance > ROBOT_RADIUS
    same = narrower = 0
    for _ in range(60):
        goal = np.zeros_like(g.traversable)
        gr, gc = rng.integers(2, 58), rng.integers(2, 78)
        goal[gr - 1:gr + 2, gc - 1:gc + 2] = True
        goal &= g.traversable
        x, y, yaw = rng.uniform(0.3, 7.7), rng.uniform(0.3, 5.7), rng.uniform(-3.1, 3.1)
        full, banded = cost_field(g, goal), cost_field(g, goal, (x, y))
        inside = np.isfinite(banded)
        assert np.array_equal(full[inside], banded[inside])  # exact where it reached
        narrower += int(inside.sum() < np.isfinite(full).sum())
        same += next_action(g, full, x, y, yaw) == next_action(g, banded, x, y, yaw)
    assert same == 60
    assert narrower >= 30  # the band did cut the work


def test_nearest_room_point_and_midterm_goal():
    smap = SemanticMap()
    smap.update(np.full((240, 320), 5.0, np.float32), 0.0, 0.0, 0.0)
    labels = np.zeros(smap.shape, np.int32)
    r, c = smap.world_to_cell(np.array([3.0, 4.0]), np.array([-1.0, 1.0]))
    labels[r[0]:r[1], c[0]:c[1]] = 8  # room 7 spans x 3..4, y -1..1
    g = nx.Graph()
    for n in [(0.0, 0.0), (1.5, 0.0), (3.2, 0.5), (3.8, -0.5), (-2.0, 0.0)]:
        g.add_node(n, cell=tuple(int(v) for v in smap.world_to_cell(*n)))
    g.add_edge((0.0, 0.0), (1.5, 0.0), length=1.5)
    g.add_edge((1.5, 0.0), (3.2, 0.5), length=1.8)
    g.add_edge((3.2, 0.5), (3.8, -0.5), length=1.2)
    g.add_edge((0.0, 0.0), (-2.0, 0.0), length=2.0)
    # Of the two nodes inside the room, the nearer to the robot.
    assert nearest_room_point(g, labels, 7, smap, 0.0, 0.0) == (3.2, 0.5)
    # Dijkstra: the first waypoint 0.6 m or more along the way.
    assert midterm_goal(g, 0.1, 0.0, (3.2, 0.5)) == (1.5, 0.0)
    assert midterm_goal(g, 1.4, 0.0, (3.2, 0.5)) == (3.2, 0.5)
    # No graph: the target itself.
    assert midterm_goal(nx.Graph(), 0.0, 0.0, (3.0, 0.0)) == (3.0, 0.0)


def test_stuck_detection_and_escape():
    s = StuckDetector(window=8, min_move_m=0.3, collisions=3)
    assert not s.update(0, 0, True, True)
    assert not s.update(0, 0, True, True)
    assert s.update(0, 0, True, True)  # three bumps in a row
    s.reset()
    for i in range(7):
        assert not s.update(0.01 * i, 0, False, True)
    assert s.update(0.08, 0, False, True)  # eight steps, 8 cm: no progress
    # The way out turns to the open side.
    g = grid_of(["." * 20] * 10 + ["#" * 20] * 10)  # open to the north (+y), blocked south
    x, y = g.world(9, 10)
    plan = escape_plan(np.random.default_rng(0), g, x, y, -math.pi / 2)  # facing the blocked side
    assert plan[-2:] == ["forward", "forward"] and len(plan) - 2 in (5, 6, 7)


def test_a_way_out_leaves_out_the_headings_that_ran_into_something_here():
    g = grid_of(["." * 20] * 20)  # open all round: any heading would do
    x, y = g.world(10, 10)
    every_but_west = [k * math.pi / 6 for k in range(12) if k != 6]
    assert escape_plan(np.random.default_rng(0), g, x, y, 0.0, every_but_west) == ["left"] * 6 + ["forward"] * 2
    south_west = [k * math.pi / 6 for k in range(12) if k != 8]  # 240 degrees: four rights from facing east
    assert escape_plan(np.random.default_rng(0), g, x, y, 0.0, south_west) == ["right"] * 4 + ["forward"] * 2


@pytest.mark.parametrize("yaw,came,plan", [
    (0.0, 0.0, ["left"] * 6 + ["forward"]),  # came east, facing east: about turn
    (0.0, -math.pi / 2, ["left"] * 3 + ["forward"]),  # came south: back north
    (math.pi / 2, 0.0, ["left"] * 3 + ["forward"]),  # came east, facing north: west
    (math.pi, math.pi / 3, ["left"] * 2 + ["forward"]),  # came at 60 degrees, facing west: 240
    (math.pi / 2, math.pi / 2 + 0.01, ["left"] * 6 + ["forward"]),  # yaws off the lattice by a little
])
def test_backing_out_faces_back_along_the_last_step(yaw, came, plan):
    assert back_out(yaw, came) == plan


@pytest.fixture(scope="module")
def world():
    with World(WorldConfig(num_robots=1, num_goals=3, max_steps=1000)) as w:
        yield w


def _goal_pose(world, dist):
    """A free pose at `dist` from a goal's footprint that sees it."""
    from tests.test_world import _view_pose

    for obj in world.house.objects_of(world.goals[0]):
        if obj.support is None and _view_pose(world, obj, dist) is not None:
            return obj
    return None


@pytest.mark.parametrize("dist,calls", [(0.85, True), (1.06, False), (1.3, False)])
def test_the_robot_calls_found_only_within_reach(world, dist, calls):
    for seed in range(6):
        world.reset(seed=seed, num_goals=1)
        obj = _goal_pose(world, dist)
        if obj is None:
            continue
        agent = Agent(0, world.goals)
        o = world.observation(0)
        agent.map.update(o.depth, o.pose.x, o.pose.y, o.pose.yaw, o.semantic, o.instance)
        agent.step = 20  # past the start panorama
        obs = AgentObservation.from_world(o)
        obs.step = 20
        action = asyncio.run(agent.act(obs))
        assert (action == "found") is calls, (dist, action, agent.mode)
        if calls:
            res = world.step({0: action})
            assert res.observations[0].found.success
        return
    pytest.fail("no seed with a pose seeing a goal")


def _runs(traj, pred):
    best = cur = 0
    for t in traj:
        cur = cur + 1 if pred(t) else 0
        best = max(best, cur)
    return best


def check_trajectory(traj):
    """No pushing into a wall or see-sawing for more than 20 steps in a row."""
    pushing = _runs(traj, lambda t: t.collided)
    assert pushing <= 20, f"{pushing} collisions in a row"
    alternating = 0
    cur = 0
    for a, b in zip(traj, traj[1:], strict=False):
        see_saw = {a.action, b.action} == {"left", "right"}
        cur = cur + 1 if see_saw else 0
        alternating = max(alternating, cur)
    assert alternating <= 20, f"{alternating} left/right alternations in a row"
    # Standing on one spot for more than 20 steps, other than a panorama.
    still = 0
    cur = 0
    for a, b in zip(traj, traj[1:], strict=False):
        moved = math.hypot(b.x - a.x, b.y - a.y) > 1e-6
        cur = 0 if moved or b.mode == "panorama" else cur + 1
        still = max(still, cur)
    assert still <= 20, f"{still} steps without moving"


@pytest.mark.slow
def test_one_robot_trajectories_over_seeds():
    progress = [p for part in on_both_cores(_solo_progress, seeds=sweep(10, 20)) for p in part]
    assert np.mean(progress) >= 0.8, progress


def _solo_progress(seeds: list[int]) -> list[float]:
    progress = []
    with World(WorldConfig(num_robots=1, num_goals=3, max_steps=1000)) as world:
        for seed in seeds:
            r = run_solo(seed, goals=3, max_steps=1000, world=world)
            progress.append(r.metrics["progress"])
            check_trajectory(r.trajectories[0])
            assert 0.0 <= r.metrics["spl"] <= r.metrics["ppl"] + 1e-9 <= 1.0 + 1e-9
    return progress


def test_solo_and_bench_motion_commands(tmp_path):
    import json
    import os
    import subprocess
    import sys

    camon = os.path.join(os.path.dirname(sys.executable), "camon")
    out = tmp_path / "solo.json"
    r = subprocess.run([camon, "solo", "--seeds", "5", "--max-steps", "150", "--json", str(out)],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert "camon" in r.stdout and "greedy" in r.stdout and "progress" in r.stdout
    res = json.loads(out.read_text())
    assert [x["explorer"] for x in res] == ["camon", "greedy"]
    rows = bench_rows("motion", "--seeds", "5", "--max-steps", "60")
    assert [x["params"]["stat"] for x in rows] == ["p50", "p95"]
    assert all(x["figure"] == "motion_step_ms" and x["value"] > 0 and x["limit"] > 0 for x in rows)
    r = subprocess.run([camon, "solo", "--seeds", "3-1"], capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "seeds" in r.stderr


class _Answers(IndependentTeam):
    """A team that answers every decision with a fixed room (or none)."""

    def __init__(self, room):
        super().__init__()
        self.room, self.asked = room, 0

    async def decide(self, agent, ctx, proposal):
        self.asked += 1
        return Assignment(self.room, [], "leader", "")


def _agent_with_options(team, rooms=(3, 5)):
    a = Agent(0, ["bed"], team=team)
    a.team_link.options = lambda: [Option(room=r, type="bedroom", distance=1.0 + r) for r in rooms]
    return a


def test_an_answer_naming_a_room_not_offered_is_replaced_by_the_own_proposal():
    team = _Answers(room=9)  # 9: not among the rooms this robot offered
    a = _agent_with_options(team)
    asyncio.run(a.team_link._decide_room())
    assert team.asked == 1
    assert a.target_room in (3, 5)  # its own proposal, one of the offered rooms
    assert a.stats.unusable_assignments == 1
    ok = _Answers(room=5)
    b = _agent_with_options(ok)
    asyncio.run(b.team_link._decide_room())
    assert b.target_room == 5 and b.stats.unusable_assignments == 0


def test_a_decision_with_nothing_to_go_for_is_not_asked_again_every_step():
    team = _Answers(room=None)
    a = _agent_with_options(team, rooms=())  # no rooms offered: the proposal has none either
    a.team_link.options = lambda: [Option(room=7, type="kitchen", distance=2.0)]
    a.rooms.rooms.clear()  # room 7 is offered but not (any longer) in the map
    for step in range(20):
        a.step = step
        asyncio.run(a.room_search._room_action())
    assert team.asked == 3  # steps 0, 8 and 16, not 20 times


def test_an_interrupt_to_a_room_already_searched_is_ignored_and_counted():
    import numpy as np

    from camon.robot.perception.rooms import Room

    a = Agent(0, ["bed"])
    a.rooms.rooms[4] = Room(id=4, mask=np.zeros((1, 1), bool), explored=0.95)  # searched
    a.rooms.rooms[6] = Room(id=6, mask=np.zeros((1, 1), bool), explored=0.2)
    a.target_room = 6
    a.assign(4, None, ["bed"])
    assert a.target_room == 6 and a.stats.ignored_interrupts == 1
    a.done_rooms.add(6)
    a.rooms.rooms[5] = Room(id=5, mask=np.zeros((1, 1), bool), explored=0.1)
    a.assign(5, None, ["bed"])
    assert a.target_room == 5 and a.locks == ["bed"] and a.stats.ignored_interrupts == 1


class _Teammates(IndependentTeam):
    """Another robot's locks and sightings, and what this robot tells the team."""

    def __init__(self, locks=(), sighted=None):
        super().__init__()
        self._locks, self._sighted, self.told = list(locks), dict(sighted or {}), []

    def others(self):
        return [RobotRecord(id=1, locks=self._locks)]

    def sightings(self):
        return dict(self._sighted)

    def report_sighting(self, agent, category, position, gave_up=False):
        self.told.append((category, "gave_up" if gave_up else "sighted"))


def _agent_seeing_a_bed(team, robot=0):
    from camon.robot.perception.mapping import ObjectInstance

    a = Agent(robot, ["bed", "sofa"], team=team)
    a.map.instances[7] = ObjectInstance(7, "bed", cells={(40, 40)})  # 2 m from the robot at the origin
    return a


def test_a_teammates_lock_never_keeps_a_robot_from_a_goal_it_mapped():
    team = _Teammates(locks=["bed"])
    a = _agent_seeing_a_bed(team)
    assert "bed" not in a.remaining()  # not searched for: robot 1 holds it
    assert a.goal_approach._goal_instance() == 7  # but approached once mapped, and the team is told
    assert team.told == [("bed", "sighted")]
    a.goal_approach._goal_instance()
    assert team.told == [("bed", "sighted")]  # once


def test_a_goal_a_teammate_goes_for_is_left_to_it_and_a_given_up_one_is_withdrawn():
    a = _agent_seeing_a_bed(_Teammates(sighted={"bed": 1}))
    assert a.goal_approach._goal_instance() is None
    # Both told the team in one round: the lower id keeps it.
    b = _agent_seeing_a_bed(_Teammates(sighted={"bed": 1}), robot=0)
    b._sighted.add("bed")
    assert b.goal_approach._goal_instance() == 7
    c = _agent_seeing_a_bed(_Teammates(sighted={"bed": 0}), robot=2)
    c._sighted.add("bed")
    assert c.goal_approach._goal_instance() is None and c.team.told == [("bed", "gave_up")]
    # Rejected twice: given up and withdrawn, then tried again once the map around it has grown.
    team = _Teammates()
    d = _agent_seeing_a_bed(team)
    assert d.goal_approach._goal_instance() == 7
    d.rejected[7] = 2
    d.map.update(np.full((240, 320), 5.0, np.float32), 0.0, 0.0, 3.14)  # looking away: nothing new near it
    assert d.goal_approach._goal_instance() is None and team.told == [("bed", "sighted"), ("bed", "gave_up")]
    d.map.update(np.full((240, 320), 5.0, np.float32), 0.0, 0.0, 0.0)  # the floor around it comes into view
    assert d.goal_approach._goal_instance() == 7 and d.rejected[7] == 0


def test_a_room_only_teammates_know_is_walked_to():
    class _Point(_Answers):
        async def decide(self, agent, ctx, proposal):
            self.asked += 1
            return Assignment(12, ["bed"], "leader", "", point=(4.0, 2.0))

    a = _agent_with_options(_Point(room=None))
    a.step = 10
    assert asyncio.run(a.team_link._decide_room()) is None
    assert a._frontier == (4.0, 2.0) and a.locks == ["bed"] and a.target_room is None
    assert a.stats.unusable_assignments == 0 and a._no_decision_until > 10


def test_with_nothing_left_a_camon_robot_holds_still_and_the_greedy_one_walks():
    depth = np.full((240, 320), 0.6, np.float32)  # boxed in: no frontier worth going to
    for explorer, team, mode in (("camon", _Teammates(), "hold"), ("greedy", _Teammates(), "wander"),
                                 ("camon", IndependentTeam(), "wander")):  # alone: nobody to leave it to
        a = Agent(0, ["bed"], explorer=explorer, team=team)
        a.map.update(depth, 0.0, 0.0, 0.0)
        a.exploration._sync_collisions()
        a.step = 30
        a.mode = "frontier"
        assert asyncio.run(a._plan_action(None))[1] == mode


def test_a_look_around_turns_only_towards_unknown_floor():
    a = Agent(0, ["bed"])
    a.map.update(np.full((240, 320), 5.0, np.float32), 0.0, 0.0, 0.0)  # open floor ahead, seen
    # Everything but the view ahead is unknown: the shorter way round covers it all.
    assert len(a.room_search._panorama_turns()) == 9
    for yaw in (math.pi / 2, math.pi, -math.pi / 2):  # seen all round
        a.map.update(np.full((240, 320), 5.0, np.float32), 0.0, 0.0, yaw)
    assert a.room_search._panorama_turns() == []
    # Seen ahead and to the right: it turns left only, and not all the way round.
    b = Agent(0, ["bed"])
    b.map.update(np.full((240, 320), 5.0, np.float32), 0.0, 0.0, 0.0)
    b.map.update(np.full((240, 320), 5.0, np.float32), 0.0, 0.0, -math.pi / 2)
    turns = b.room_search._panorama_turns()
    assert turns and set(turns) == {"left"} and len(turns) < 9


def _room_with_a_gap(offset_cells: int, gap_cells: int) -> Agent:
    """A known room x in [-1.5, 1] m, y in [-1.5, 1.5] m, walled, with a gap
    `gap_cells` map cells wide in its wall at x = 1 m, unknown beyond."""
    a = Agent(0, ["bed"])
    m = a.map
    m._ensure(-2.5, -2.5, 2.5, 2.5)
    h, w = m.shape
    wx, wy = m.cell_to_world(*np.mgrid[0:h, 0:w])
    inside = (wx > -1.5) & (wx < 1.0) & (np.abs(wy) < 1.5)
    wall = ((wx > -1.6) & (wx < 1.1) & (np.abs(wy) < 1.6)) & ~inside
    r0 = int(m.world_to_cell(0.0, 0.0)[0]) + offset_cells
    gap = (wx > 1.0) & (wx < 1.1) & (np.arange(h)[:, None] >= r0) & (np.arange(h)[:, None] < r0 + gap_cells)
    m.explored[:] = inside | gap
    m.obstacle[:] = wall & ~gap
    m._bbox = (m.origin[0], m.origin[0] + h, m.origin[1], m.origin[1] + w)
    a.exploration._sync_collisions()
    a.pose, a.step = (0.0, 0.0, 0.0), 30
    return a


def _beside_the_gap(a: Agent) -> None:
    """The robot stands where its walk to the frontier beyond the gap ends."""
    from camon.robot.motion import frontier_targets

    (tx, ty, _), = frontier_targets(a.map)
    a.pose, a._frontier = (tx - 0.35, ty, 0.0), None


def test_a_gap_the_coarse_grid_closes_is_found_on_the_fine_one():
    from camon.robot.motion import build_grid, frontier_targets

    def coarse_reaches(a: Agent) -> bool:
        g = build_grid(a.map, a.collisions)
        (tx, ty, _), = frontier_targets(a.map)
        return bool(np.isfinite(distance_field(g.traversable, a.exploration._here(g), g.res)[g.cell(tx, ty)]))

    # 0.5 m is wide enough for the robot (0.36 m across, 0.22 m planned
    # clearance each side at 5 cm), but pooled to 10 cm in one of the two
    # alignments it is not.
    closed = [a for a in (_room_with_a_gap(k, 10) for k in (-5, -4)) if not coarse_reaches(a)]
    assert closed, "pooling should close a 0.5 m gap in one alignment"
    a = closed[0]
    action, mode = a.exploration._frontier_action()
    assert mode == "frontier" and action != "noop" and a.stats.fine_plans == 1
    assert a.exploration._grid().res == pytest.approx(a.map.res)  # planning on the fine grid for a while
    a.step += 100
    assert a.exploration._grid().res == pytest.approx(2 * a.map.res)  # then coarse again
    # A gap too narrow for the robot on any grid: the fine grid tried once,
    # the robot walks up to the free cells beside the frontier (camon.robot.
    # explore: a start between chairs and a wall), and there finds nothing.
    b = _room_with_a_gap(-3, 6)
    assert b.exploration._frontier_action() == ("forward", "frontier") and b.stats.fine_plans == 1
    _beside_the_gap(b)
    assert b.exploration._frontier_action() == ("noop", "idle") and b.stats.fine_plans == 1


def test_collision_marks_that_shut_the_robot_in_are_forgotten():
    # A 0.7 m gap, open on any grid, with a bump marked in it (a teammate
    # passing out of view): no way out on either grid until the marks go.
    a = _room_with_a_gap(-7, 14)
    a.exploration._mark_collision(0.75, 0.0, 0.0)
    assert a.collisions.any()
    action, mode = a.exploration._frontier_action()
    assert mode == "frontier" and action != "noop"
    assert a.stats.fine_plans == 1 and a.stats.marks_cleared == 1 and not a.collisions.any()
    # Shut in by the walls themselves: the marks are dropped once, then nothing.
    b = _room_with_a_gap(-3, 6)
    b.exploration._mark_collision(0.0, 0.0, math.pi)
    assert b.exploration._frontier_action() == ("forward", "frontier") and b.stats.marks_cleared == 1
    _beside_the_gap(b)
    assert b.exploration._frontier_action() == ("noop", "idle") and b.stats.marks_cleared == 1
    assert b.exploration._frontier_action() == ("noop", "idle") and b.stats.marks_cleared == 1


def test_a_teammate_in_view_is_placed_where_it_stands():
    from camon.robot.perception.mapping import robots_in_view

    with World(WorldConfig(num_robots=2, num_goals=1)) as w:
        w.reset(seed=3)
        rng = np.random.default_rng(0)
        checked = 0
        for _ in range(4000):
            room = w.house.rooms[int(rng.integers(len(w.house.rooms)))].rect
            x, y = rng.uniform(room.x0, room.x1), rng.uniform(room.y0, room.y1)
            yaw, dist, off = rng.uniform(-math.pi, math.pi), rng.uniform(0.8, 3.5), rng.uniform(-0.5, 0.5)
            tx, ty = x + dist * math.cos(yaw + off), y + dist * math.sin(yaw + off)
            line = [(x + t * (tx - x), y + t * (ty - y)) for t in np.linspace(0, 1, 20)]
            if any(w._blocked_static(px, py, margin=0.05) for px, py in line):
                continue
            w.teleport(1, tx, ty, 0.0)
            o = w.teleport(0, x, y, yaw)
            seen = robots_in_view(w.config.camera, o.depth, o.semantic, x, y, yaw)
            assert len(seen) == 1, (x, y, yaw, tx, ty)
            assert math.dist(seen[0], (tx, ty)) < 0.25
            checked += 1
            if checked == 5:
                break
        assert checked == 5
        # No robot pixels: nobody placed.
        assert robots_in_view(w.config.camera, o.depth, np.zeros_like(o.semantic), x, y, yaw) == []


def test_a_frontier_a_teammate_is_nearer_to_is_left_to_it():
    def room() -> Agent:
        # Gaps east (x = 1 m) and west (x = -1.5 m), the robot nearer the east one.
        a = _room_with_a_gap(-7, 14)
        m = a.map
        h, w = m.shape
        wx, wy = m.cell_to_world(*np.mgrid[0:h, 0:w])
        west = (wx > -1.6) & (wx < -1.5) & (np.abs(wy) < 0.35)
        m.obstacle[west] = False
        m.explored[west] = True
        a.pose = (0.3, 0.0, math.pi / 2)  # facing north: both gaps as many turns away
        return a

    def heading(a: Agent) -> float:
        action, mode = a.exploration._frontier_action()
        assert mode == "frontier"
        return a._frontier[0]

    assert heading(room()) > 0.5  # alone: the nearer, east gap
    b = room()
    b.teammates_seen = [(b.step, 0.9, 0.0)]  # a teammate right at the east gap
    assert heading(b) < -1.0
    c = room()
    c.teammates_seen = [(c.step, -0.2, 0.8)]  # one farther from it than this robot
    assert heading(c) > 0.5


def test_the_way_into_a_target_room_is_kept_while_the_robot_walks():
    a = Agent(0, ["bed"])
    a.map.update(np.full((240, 320), 5.0, np.float32), 0.0, 0.0, 0.0)
    smap = a.map
    a._labels = np.zeros(smap.shape, np.int32)
    r, c = smap.world_to_cell(np.array([3.0, 4.0]), np.array([-1.0, 1.0]))
    a._labels[r[0]:r[1], c[0]:c[1]] = 8  # room 7 spans x 3..4, y -1..1
    g = a.topology.graph
    for n in [(3.2, 0.8), (3.2, -0.8)]:
        g.add_node(n, cell=tuple(int(v) for v in smap.world_to_cell(*n)))
    a.pose = (0.0, 0.5, 0.0)
    assert a.room_search._entry_point(7) == (3.2, 0.8)
    # Walked to where the other waypoint is the nearer: the first is kept.
    a.pose = (0.5, -0.6, 0.0)
    assert a.room_search._entry_point(7) == (3.2, 0.8)
    # The rooms segmented anew, the kept point no longer in the room: the
    # nearest is chosen again.
    a._labels[int(smap.world_to_cell(0.0, 0.0)[0]):, :] = 0  # the room's half at y > 0
    assert a.room_search._entry_point(7) == (3.2, -0.8)


def _teammate_frame(depth_m: float) -> AgentObservation:
    """A frame with a teammate's pixels in the middle of the view, `depth_m` away."""
    from camon.protocol.categories import ROBOT

    depth = np.full((60, 80), 3.0, np.float32)
    sem = np.zeros((60, 80), np.int32)
    depth[20:50, 30:50] = depth_m
    sem[20:50, 30:50] = ROBOT
    return AgentObservation(5, 0.0, 0.0, 0.0, None, depth, sem, np.zeros_like(sem))


def test_a_robot_waits_for_a_teammate_just_ahead_a_few_steps_at_most():
    a = Agent(0, ["bed"], seed=3)
    near = _teammate_frame(0.4)
    waited = 0
    while a._yield_to_teammate(near):
        waited += 1
        assert waited <= 4
    assert 1 <= waited and a.stats.yields == waited
    # Still there: it walks on (and bumps, and the usual recovery takes over).
    assert not a._yield_to_teammate(near)
    # Gone, and back again: a new wait.
    assert not a._yield_to_teammate(_teammate_frame(1.5))
    assert a._yield_to_teammate(near)
    # One farther off is no reason to wait.
    b = Agent(0, ["bed"], seed=3)
    assert not b._yield_to_teammate(_teammate_frame(1.0))


def test_a_room_is_searched_once_nothing_left_is_likely_in_what_is_unseen_of_it():
    from camon.robot.perception.rooms import Room

    def done(goals: list[str], kind: str, explored: float, seen: tuple[str, ...] = (), found: tuple[str, ...] = ()):
        a = Agent(0, goals)
        a.my_found = set(found)
        return a.room_search._room_done(Room(id=4, mask=np.zeros((1, 1), bool), explored=explored,
                                             categories=list(seen), type=kind))

    # Half a bedroom seen, only an oven left (prior 0.00): searched.
    assert done(["oven"], "bedroom", 0.5)
    # A bed left: not (0.98 x 0.5).
    assert not done(["oven", "bed"], "bedroom", 0.5)
    # ... unless the bed was found already.
    assert done(["oven", "bed"], "bedroom", 0.5, found=("bed",))
    # A plant (0.30 in a bedroom): searched only once 5/6 of it is seen, so at the usual 0.75.
    assert not done(["plant"], "bedroom", 0.7)
    assert done(["plant"], "bedroom", 0.75)
    # Of unknown type, or with a goal left seen in it: never by this rule.
    assert not done(["oven"], "unknown", 0.6)
    assert not done(["oven"], "bedroom", 0.5, seen=("oven",))


def test_a_found_that_fails_at_the_edge_of_reach_is_called_again_from_nearer():
    from camon.robot.tuning import REACH_M, REACH_MIN_M

    a = Agent(0, ["washing_machine"])
    a.goal_approach._goal_instance = lambda: 5
    fail = AgentObservation(step=1, x=0.0, y=0.0, yaw=0.0, rgb=None, depth=np.zeros((1, 1)),
                            semantic=np.zeros((1, 1), int), instance=np.zeros((1, 1), int), found=False)
    # Called with the map's nearest cell 0.95 m away, the object 1.01 m away in truth: refused.
    a._found_try = (5, 0.95)
    a.goal_approach._on_found(fail)
    assert a.reach[5] == pytest.approx(0.80) and a.rejected[5] == 1 and a._found_try is None
    # Failing again from nearer brings it nearer still, never under the floor.
    a._found_try = (5, 0.70)
    a.goal_approach._on_found(fail)
    assert a.reach[5] == REACH_MIN_M and a.rejected[5] == 2
    # A failure for another instance than the one tried leaves reach alone.
    b = Agent(0, ["washing_machine"])
    b.goal_approach._goal_instance = lambda: 6
    b._found_try = (5, 0.95)
    b.goal_approach._on_found(fail)
    assert b.reach == {} and b.rejected[6] == 1
    assert REACH_M > 0.80



def test_a_frontier_next_to_a_room_teammates_have_mostly_seen_costs_more():
    from camon.planning import RoomRecord
    from camon.robot.tuning import TEAMMATE_PENALTY_M

    class _TeamRooms(IndependentTeam):
        def __init__(self, rooms):
            super().__init__()
            self._rooms = rooms

        def unknown_rooms(self):
            return list(self._rooms)

    seen = RoomRecord(id=7, type="kitchen", explored=0.8, centroid=(4.0, 0.0))
    barely = RoomRecord(id=8, type="bedroom", explored=0.2, centroid=(-4.0, 0.0))
    a = Agent(0, ["bed"], team=_TeamRooms([seen, barely]))
    covered = a.exploration._covered_by_team()
    assert covered == [(4.0, 0.0)]
    assert Agent(0, ["bed"], team=_TeamRooms([seen]), explorer="greedy").exploration._covered_by_team() == []
    # Next to the room teammates have mostly seen: the teammate penalty.
    assert a.exploration._teammate_cost(3.0, 1.0, covered) == TEAMMATE_PENALTY_M
    # Next to the one they barely saw, or far from both: nothing.
    assert a.exploration._teammate_cost(-3.0, 1.0, covered) == 0.0
    assert a.exploration._teammate_cost(0.0, 8.0, covered) == 0.0
    # An independent robot's team knows no rooms.
    assert Agent(0, ["bed"]).team.unknown_rooms() == []


@pytest.mark.slow
def test_a_robot_in_a_gap_open_only_east_and_west_bumps_once_and_gets_out(tmp_path):
    """Seed 17 at 6 robots: robot 5 starts in a gap 0.48 m wide, free only
    to the east and the west, and its frontier lies at 150 degrees, where
    furniture too near for the camera stands. It walked into that again and
    again (15 times in the episode, 6 in its first 40 steps) until a step
    that ran into something from a place was no longer taken from there."""
    from camon.tools.launcher import RunConfig
    from camon.tools.local_team import run_team

    res = run_team(RunConfig(agents=6, seed=17, goals=4, max_steps=40, house="medium", log_dir=str(tmp_path)))
    five = next(a for a in res["agents"] if a["id"] == 5)
    assert five["collisions"] <= 1 and five["path_length"] > 1.0, five
