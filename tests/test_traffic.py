"""Teammates as moving obstacles (camon.robot.traffic, camon.team.traffic):
the rules on hand-made poses, what a robot believes of a traffic message,
and real robot processes leaving one room with no teammate collision."""

import json
import math
import os
import subprocess
import sys
from types import SimpleNamespace

import numpy as np
import pytest

from camon.bus import Sample
from camon.protocol import Traffic, encode
from camon.robot.motion import PlanGrid
from camon.robot.traffic import (
    AFTER_GIVE_WAY_STEPS,
    CLEAR_M,
    GIVE_WAY_WAITS,
    RIGHT_OF_WAY_WAITS,
    YIELDING_WAITS,
    Avoidance,
    Teammate,
    path_ahead,
    step_aside,
)
from camon.team.checks import House
from camon.team.traffic import TrafficView

CAMON = os.path.join(os.path.dirname(sys.executable), "camon")


def _open_grid(w: float = 6.0, h: float = 6.0) -> PlanGrid:
    a = np.ones((int(h / 0.1), int(w / 0.1)), bool)
    return PlanGrid(a, 0.1, 0.0, 0.0, a.copy(), None)


def _robot(rid, pose, heard, grid=None):
    """What Avoidance reads of a robot: its id, pose, team, queue, stats and grid."""
    agent = SimpleNamespace(id=rid, pose=pose, queue=[], step=10, stats=SimpleNamespace(traffic_waits=0, gave_way=0),
                            rng=np.random.default_rng(0), team=SimpleNamespace(traffic=lambda: heard),
                            exploration=SimpleNamespace(_grid=lambda: grid or _open_grid()))
    return Avoidance(agent), agent


def test_path_ahead_is_the_next_forward_steps():
    assert path_ahead(1.0, 1.0, 0.0, "left", True) == []
    assert path_ahead(1.0, 1.0, 0.0, "forward", False) == [(1.25, 1.0)]
    assert path_ahead(1.0, 1.0, math.pi / 2, "forward", True) == [(1.0, 1.25), (1.0, 1.5), (1.0, 1.75)]


def test_a_step_into_a_teammates_place_or_next_place_is_not_taken():
    ahead = Teammate(1, 3.5, 3.0, (), 0.0)  # 0.25 m beyond the step's end
    av, _ = _robot(0, (3.0, 3.0, 0.0), [ahead])
    assert av.blocker(3.0, 3.0, 0.0) is ahead
    assert av.blocker(3.0, 3.0, math.pi) is None  # turned away: free
    # A teammate that stands clear now but steps into the way next.
    crossing = Teammate(1, 3.25, 3.6, ((3.25, 3.3),), 0.0)
    av, _ = _robot(0, (3.0, 3.0, 0.0), [crossing])
    assert av.blocker(3.0, 3.0, 0.0) is crossing
    assert CLEAR_M > 0.36  # two bodies' width: the simulator's test


@pytest.mark.parametrize("me,other,waits", [(0, 1, RIGHT_OF_WAY_WAITS), (1, 0, GIVE_WAY_WAITS)])
def test_the_lower_id_has_the_way_and_the_other_steps_aside(me, other, waits):
    """Head-on, 0.5 m apart: each waits; the higher id first steps aside,
    the lower only if the way stays shut; neither waits for ever."""
    av, agent = _robot(me, (3.0, 3.0, 0.0), [Teammate(other, 3.5, 3.0, (), 0.0)])
    for _ in range(waits):
        assert av.filter("forward", "frontier") == ("noop", "yield")
    action, mode = av.filter("forward", "frontier")
    assert mode == "give_way" and action in ("left", "right") and agent.stats.gave_way == 1
    plan = [action] + [a for a, _ in agent.queue]
    assert plan[-2:] == ["forward", "forward"]
    # Where the plan ends is clear of the teammate.
    yaw = sum({"left": 1, "right": -1}.get(a, 0) for a in plan) * math.radians(30)
    end = (3.0 + 0.5 * math.cos(yaw), 3.0 + 0.5 * math.sin(yaw))
    assert math.dist(end, (3.5, 3.0)) >= CLEAR_M
    assert av.filter("left", "frontier") == ("left", "frontier") and av.waits == 0
    if me == 1:
        # Aside, it waits while the one it made way for is near, and walks on once that one has gone.
        assert av.made_way == (0, 10 + len(plan) + AFTER_GIVE_WAY_STEPS)
        agent.queue.clear()
        assert av.filter("forward", "frontier") == ("noop", "yield")
        agent.team.traffic = lambda: [Teammate(0, 5.5, 3.0, (), 0.0)]
        assert av.filter("forward", "frontier") == ("forward", "frontier") and av.made_way is None


def test_the_one_with_the_way_waits_longer_for_a_teammate_making_way():
    av, agent = _robot(0, (3.0, 3.0, 0.0), [Teammate(1, 3.5, 3.0, (), 0.0, yielding=True)])
    for _ in range(YIELDING_WAITS):
        assert av.filter("forward", "frontier") == ("noop", "yield")
    assert av.filter("forward", "frontier")[1] == "give_way"


def test_a_robot_holding_on_a_teammates_path_steps_aside():
    coming = Teammate(1, 2.5, 3.0, ((2.75, 3.0), (3.0, 3.0), (3.25, 3.0)), 0.0)
    av, _ = _robot(0, (3.0, 3.0, 0.0), [coming])
    assert av.give_way() is not None
    av, _ = _robot(0, (3.0, 4.5, 0.0), [coming])  # well off its path
    assert av.give_way() is None


def test_no_aside_where_walls_and_teammates_leave_none():
    a = np.zeros((60, 60), bool)
    a[28:33, 20:40] = True  # a corridor 0.5 m wide, 2 m long
    grid = PlanGrid(a, 0.1, 0.0, 0.0, a.copy(), None)
    mates = [Teammate(1, 3.5, 3.05, (), 0.0), Teammate(2, 2.5, 3.05, (), 0.0)]
    assert step_aside(grid, 3.0, 3.05, 0.0, mates) == []


def _view(me=0, clock=lambda: 5.0):
    drops = []
    house = House(("bed",), 3, (0.0, 0.0, 10.0, 8.0))
    view = TrafficView(SimpleNamespace(put=lambda *a, **kw: None), me, lambda: house, clock, 2.0,
                       lambda reason, *a: drops.append(reason))
    return view, drops


def _sample(robot, key_robot=None, **kw):
    t = Traffic(robot=robot, round=kw.pop("round", 5), x=kw.pop("x", 1.0), y=kw.pop("y", 1.0), yaw=0.0, **kw)
    return Sample(f"team/traffic/{robot if key_robot is None else key_robot}", encode(t))


def test_what_a_robot_believes_of_traffic():
    view, drops = _view()
    view.on_traffic(_sample(1, path=[(1.25, 1.0)]))
    assert [(t.robot, t.x, t.path) for t in view.teammates({0, 1})] == [(1, 1.0, ((1.25, 1.0),))]
    assert view.teammates({0}) == []  # a robot whose token went is no obstacle
    view.on_traffic(_sample(2, key_robot=1))  # in another's name
    view.on_traffic(_sample(2, x=-50.0))  # out of the house
    view.on_traffic(_sample(7))  # no such robot
    view.on_traffic(_sample(0))  # ours, never put by us
    view.on_traffic(Sample("team/traffic/1", b"\x93garbage"))
    assert drops == ["traffic_not_from_sender", "traffic_out_of_house", "traffic_out_of_house", "traffic_forged",
                     "malformed_traffic"]
    view.tell(5, 2.0, 2.0, 0.0, [])
    view.on_traffic(Sample("team/traffic/0", view._mine))  # our own, back from the bus
    assert len(drops) == 5 and view.sent == 1


def test_old_traffic_is_forgotten():
    now = [5.0]
    view, _ = _view(clock=lambda: now[0])
    view.on_traffic(_sample(1))
    now[0] = 7.0
    assert len(view.teammates({0, 1})) == 1
    now[0] = 7.5
    assert view.teammates({0, 1}) == []


@pytest.mark.slow
def test_six_robot_processes_leave_one_room_without_touching(tmp_path):
    """Six real robots over Zenoh start in one room: every one gets out and
    walks on, none walks into another, and every step each robot took it
    said where it stood (traffic, kept out of the team's messages)."""
    out = tmp_path / "r.json"
    r = subprocess.run([CAMON, "run", "--agents", "6", "--seed", "3", "--max-steps", "70", "--quiet",
                        "--team", f"traffic{os.getpid()}", "--out", str(out), "--log-dir", str(tmp_path / "logs")],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-3000:]
    res = json.loads(out.read_text())
    assert res["metrics"]["teammate_collisions"] == 0, res["steps_by_cause"]
    assert "collide_teammate" not in res["steps_by_cause"]
    assert all(a["path_length"] >= 2.0 for a in res["agents"]), [a["path_length"] for a in res["agents"]]
    comm = res["comm"]
    assert comm["traffic"] == sum(a["steps"] for a in res["agents"]) == comm["wire"]["messages"]["traffic"]
    from camon.tools.report import TEAM_KINDS

    assert comm["messages"] == sum(n for k, n in comm["by_kind"].items() if k in TEAM_KINDS) < comm["traffic"]
    # And every step each robot put what its map newly held, which every teammate took in.
    assert comm["maps"] == sum(a["steps"] for a in res["agents"]) == comm["wire"]["messages"]["map"]
    assert not any("map" in reason for reason in comm["dropped_by_robots"]), comm["dropped_by_robots"]


@pytest.mark.slow
def test_two_robot_processes_cross_a_doorway_head_on(tmp_path):
    """Two real robots either side of a bathroom's only door (seed 3's
    medium house: door 5, 0.91 m wide, at (20.38, 3.95)), each sent to the
    other's side: they meet in the doorway, neither walks into the other,
    and both get where they were going and hold there (no deadlock)."""
    out = tmp_path / "r.json"
    r = subprocess.run([CAMON, "run", "--agents", "2", "--seed", "3", "--max-steps", "90", "--quiet",
                        "--starts", "20.38,3.0,1.5708;20.38,4.9,-1.5708", "--goto", "20.38,5.0;20.38,2.6",
                        "--team", f"door{os.getpid()}", "--out", str(out), "--log-dir", str(tmp_path / "logs")],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-3000:]
    res = json.loads(out.read_text())
    assert res["metrics"]["collisions"] == 0, res["steps_by_cause"]
    assert res["steps_by_cause"]["yield"] > 0  # they met: one waited or stepped aside for the other
    for a, goal in zip(res["agents"], [(20.38, 5.0), (20.38, 2.6)], strict=True):
        assert math.dist(a["position"], goal) < 0.6, (a["id"], a["position"])
        assert a["steps_by_cause"].get("hold", 0) > 0  # arrived, then held


@pytest.mark.parametrize("lockstep", [True, False])
def test_traffic_is_held_in_turns_and_lossy_in_realtime(lockstep):
    """In the simulator's turns a teammate's latest must come before the next
    observation (one queue, in order); in realtime it is dropped for a peer
    that does not read, so a cut teammate cannot hold up the router."""
    from camon.bus import LocalBus
    from camon.planning import Planner
    from camon.team import TeamRuntime

    puts = []
    bus = LocalBus(LocalBus.Net())
    bus.put = lambda key, payload, kind, lossy=False: puts.append((kind, lossy))  # type: ignore[method-assign]
    rt = TeamRuntime(bus, 0, ["bed"], 2, "camon", Planner(robot=0), lockstep=lockstep)
    rt.traffic_view.tell(3, 1.0, 1.0, 0.0, [])
    assert puts == [("traffic", not lockstep)]
