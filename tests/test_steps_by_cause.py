"""Where the steps go: every robot-step under one cause (the robot says why,
the simulator says whether it collided and into what), checked on episodes
built by hand, through the world, the score message, the result and the
eval's speed-up."""

import math

import pytest

from camon.protocol import STEP_CAUSES, Action, MalformedMessage, Score, decode, encode
from camon.robot.agent import step_cause
from camon.tools.scaling import speedup, speedups
from camon.tools.steps import ordered_causes, steps_table, team_causes
from sim_server.wire import score_message
from sim_server.world import TURN_ANGLE, InvalidAction, World, WorldConfig


@pytest.fixture(scope="module")
def world():
    with World(WorldConfig(num_robots=2, num_goals=3, max_steps=400)) as w:
        yield w


def _face_free_spot(world, rid, d=0.75):
    """Turn robot `rid` (by teleport) towards a free spot d metres away, with
    free floor between; the spot and the yaw."""
    p = world.robots[rid].pose
    for k in range(12):
        yaw = k * TURN_ANGLE
        x, y = p.x + d * math.cos(yaw), p.y + d * math.sin(yaw)
        if not any(world._blocked_static(p.x + t * (x - p.x), p.y + t * (y - p.y)) for t in (0.25, 0.5, 0.75, 1)):
            world.teleport(rid, p.x, p.y, yaw)
            return (x, y), yaw
    pytest.skip("no free spot beside the robot")


def test_a_hand_built_episode_counts_every_step_under_its_cause(world):
    world.reset(seed=4)
    (x, y), yaw = _face_free_spot(world, 0)
    world.teleport(1, x, y, yaw + math.pi)  # robot 1 faces robot 0, 0.75 m ahead of it
    # Robot 0 walks into robot 1 (its cause "path" is overruled), robot 1
    # turns away; then robot 0 holds, looks, and calls found with nothing there.
    world.step({0: "forward", 1: "left"}, causes={0: "path", 1: "turn"})  # 0.5 m apart: still free
    r = world.step({0: "forward", 1: "noop"}, causes={0: "path", 1: "hold"})
    assert r.observations[0].collided
    world.step({0: "noop", 1: "noop"}, causes={0: "hold", 1: "yield"})
    world.step({0: "left", 1: "noop"}, causes={0: "look"})  # robot 1 says nothing: "other"
    world.step({0: "found", 1: "noop"}, causes={0: "approach", 1: "idle"})
    assert world.robots[0].by_cause == {"path": 1, "collide_teammate": 1, "hold": 1, "look": 1, "approach": 1}
    assert world.robots[1].by_cause == {"turn": 1, "hold": 1, "yield": 1, "other": 1, "idle": 1}
    assert world.robots[0].teammate_collisions == 1 and world.robots[0].collisions == 1
    for rob in world.robots.values():
        assert sum(rob.by_cause.values()) == rob.steps == 5
    score = world.score()
    assert score["collisions"] == 1 and score["teammate_collisions"] == 1
    # The score message carries it, and it survives the wire.
    msg = decode(encode(score_message(world, 1, 5, False, {})), Score)
    assert msg.robots[0].steps_by_cause == world.robots[0].by_cause and msg.robots[0].teammate_collisions == 1


def test_a_wall_is_not_a_teammate(world):
    world.reset(seed=2)  # (seven steps from a wall, no teammate on the way)
    for _ in range(200):  # straight on until something stops it
        if world.step({0: "forward"}, causes={0: "path"}).observations[0].collided:
            break
    rob = world.robots[0]
    assert rob.by_cause["collide_wall"] == 1 == rob.collisions and rob.teammate_collisions == 0
    assert rob.by_cause["path"] == rob.steps - 1 and world.score()["teammate_collisions"] == 0


def test_a_step_without_a_cause_is_other_and_a_bad_cause_is_refused(world):
    world.reset(seed=4)
    world.step({0: "left", 1: "left"})  # an environment's client gives no cause
    assert world.robots[0].by_cause == {"other": 1} == world.robots[1].by_cause
    for bad in ("collide_wall", "teleport"):  # a robot may not claim a collision, nor invent a cause
        with pytest.raises(InvalidAction, match="step cause"):
            world.step({0: "left"}, causes={0: bad})
    with pytest.raises(MalformedMessage):
        decode(encode(Action(episode=1, robot=0, step=0, action="left", cause="collide_teammate")), Action)
    assert decode(encode(Action(episode=1, robot=0, step=0, action="left")), Action).cause == "other"


@pytest.mark.parametrize("action,mode,cause", [
    ("forward", "frontier", "path"), ("right", "goto_room", "turn"), ("left", "panorama", "look"),
    ("forward", "goto_object", "approach"), ("found", "found", "approach"), ("left", "face_object", "approach"),
    ("noop", "yield", "yield"), ("forward", "recover", "recover"), ("left", "back_off", "recover"),
    ("noop", "hold", "hold"), ("noop", "idle", "idle"), ("forward", "wander", "path"), ("left", "start", "turn"),
])
def test_a_robots_mode_names_its_cause(action, mode, cause):
    assert step_cause(action, mode) == cause and cause in STEP_CAUSES


def test_the_team_adds_its_robots_up_and_the_table_shows_shares():
    a, b = {"turn": 2, "path": 6, "collide_teammate": 2}, {"path": 4, "hold": 6}
    assert list(ordered_causes(a)) == ["path", "turn", "collide_teammate"]
    team = team_causes([a, b])
    assert team == {"path": 10, "turn": 2, "hold": 6, "collide_teammate": 2}
    lines = steps_table({"agents": [{"id": 0, "steps_by_cause": a}, {"id": 1, "steps_by_cause": b}],
                         "steps_by_cause": team})
    assert lines[2].split() == ["robot", "steps", "path", "turn", "hold", "collide_teammate"]
    assert lines[3].split() == ["0", "10", "60.0", "20.0", "0.0", "20.0"]
    assert lines[5].split() == ["team", "20", "50.0", "10.0", "30.0", "10.0"]
    assert steps_table({"agents": [], "steps_by_cause": {}}) == []


def test_speedup_is_a_ratio_of_means_paired_by_seed():
    one = {0: 300.0, 1: 200.0, 2: 100.0, 9: 50.0}  # seed 9 has no pair: left out
    three = {0: 150.0, 1: 100.0, 2: 50.0}
    s = speedup(one, three)
    assert s["n"] == 3 and s["speedup"] == 2.0  # 200 / 100
    assert s["ci95"][0] <= 2.0 <= s["ci95"][1]
    assert s["difference"]["delta"] == -100.0 and s["difference"]["ci95"][1] < 0
    data = {("camon", 1): ([0, 1, 2, 9], {"makespan": one}), ("camon", 3): ([0, 1, 2], {"makespan": three})}
    assert [(r["agents"], r["reference"], r["ideal"], r["speedup"]) for r in speedups(data)] == [(3, 1, 3.0, 2.0)]
    assert speedup({0: 1.0}, {1: 1.0}) is None
