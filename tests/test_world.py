"""The simulator as a plain Python object (no Zenoh): observations, motion,
collisions, `found`, determinism."""

import math

import numpy as np
import pytest

from camon.protocol import Camera
from camon.protocol.categories import CATEGORY_ID, FLOOR, WALL
from sim_server.world import FORWARD_STEP, TURN_ANGLE, InvalidAction, World, WorldConfig


@pytest.fixture(scope="module")
def world():
    with World(WorldConfig(num_robots=2, num_goals=3, max_steps=400)) as w:
        yield w


def test_observation_shapes_and_ranges(world):
    obs = world.reset(seed=4)
    assert sorted(obs) == [0, 1]
    for o in obs.values():
        assert o.rgb.shape == (240, 320, 3) and o.rgb.dtype == np.uint8
        assert o.depth.shape == (240, 320) and o.depth.dtype == np.float32
        assert o.semantic.shape == (240, 320) and o.semantic.dtype == np.uint8
        assert o.instance.shape == (240, 320) and o.instance.dtype == np.uint16
        valid = o.depth[o.depth > 0]
        assert valid.size > 0 and valid.min() >= 0.5 and valid.max() <= 5.0
        assert o.step == 0
        # A robot sees walls and floor, and the image is not blank.
        assert (o.semantic == WALL).any() and (o.semantic == FLOOR).any()
        assert o.rgb.std() > 5


def test_semantic_and_instance_agree(world):
    world.reset(seed=4)
    by_inst = {o.instance: CATEGORY_ID[o.category] for o in world.house.objects}
    checked = 0
    for _ in range(12):
        o = world.step({0: "left"}).observations[0]
        for inst in np.unique(o.instance):
            if inst == 0:
                continue
            cats = np.unique(o.semantic[o.instance == inst])
            assert list(cats) == [by_inst[int(inst)]]
            checked += 1
    assert checked > 0


def test_without_colour_the_same_depth_and_labels():
    # One pass instead of two: the label pass's depth buffer must be the lit
    # pass's, bit for bit, or an episode without colour would be another episode.
    with World(WorldConfig(num_robots=2, house="medium")) as w:
        for rgb in (True, False):
            w.reset(seed=2, rgb=rgb)
            rng = np.random.default_rng(5)
            frames = []
            for _ in range(25):
                res = w.step({0: str(rng.choice(["forward", "left", "right"])), 1: "left"})
                frames += [(o.rgb, o.depth, o.semantic, o.instance) for o in res.observations.values()]
            if rgb:
                lit = frames
        assert all(f[0] is None for f in frames) and all(f[0].std() > 5 for f in lit)
        for a, b in zip(lit, frames, strict=True):
            assert np.array_equal(a[1], b[1]) and np.array_equal(a[2], b[2]) and np.array_equal(a[3], b[3])
        w.reset(seed=2)
        assert w.observation(0).rgb is None  # the choice holds until a reset says otherwise


def test_frustum_culling_changes_no_pixel():
    # The renderer leaves out geoms whose bounding sphere misses the camera's
    # frustum: colour, depth and labels must be what drawing everything gives.
    with World(WorldConfig(num_robots=2, house="medium")) as w:
        runs = []
        for cull in (True, False):
            w.reset(seed=5, rgb=True)
            w.render(0)
            assert w._renderer._cull is True  # decided on the first frame: this scene can be culled
            w._renderer._cull = cull
            rng = np.random.default_rng(2)
            frames = []
            for _ in range(25):
                res = w.step({0: str(rng.choice(["forward", "left", "right"])), 1: "right"})
                frames += [(o.rgb, o.depth, o.semantic, o.instance) for o in res.observations.values()]
            runs.append(frames)
        for a, b in zip(*runs, strict=True):
            assert all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))


def test_deterministic_by_seed():
    def run():
        with World(WorldConfig(num_robots=2, camera=Camera(width=64, height=48))) as w:
            w.reset(seed=11)
            rng = np.random.default_rng(0)
            out = []
            for _ in range(40):
                res = w.step({0: str(rng.choice(["forward", "left", "right"])), 1: "forward"})
                out.append([(o.pose.x, o.pose.y, o.pose.yaw, o.collided, o.rgb.sum()) for o in
                            res.observations.values()])
            return w.goals, out

    assert run() == run()


def test_forward_turn_and_wall_collision(world):
    obs = world.reset(seed=4)
    p0 = obs[0].pose
    o = world.step({0: "left"}).observations[0]
    assert (o.pose.x, o.pose.y) == (p0.x, p0.y)
    assert math.isclose(math.remainder(o.pose.yaw - p0.yaw, 2 * math.pi), TURN_ANGLE, abs_tol=1e-9)
    o = world.step({0: "right"}).observations[0]
    assert math.isclose(math.remainder(o.pose.yaw - p0.yaw, 2 * math.pi), 0.0, abs_tol=1e-9)
    # Drive straight until something stops the robot: it must stop, never pass through.
    collided = False
    for _ in range(200):
        before = world.robots[0].pose
        o = world.step({0: "forward"}).observations[0]
        moved = math.hypot(o.pose.x - before.x, o.pose.y - before.y)
        if o.collided:
            assert moved == 0.0
            collided = True
            break
        assert moved == pytest.approx(FORWARD_STEP)
        assert not world._blocked_static(o.pose.x, o.pose.y)
    assert collided
    assert world.robots[0].collisions == 1
    assert world.score()["collisions"] == 1


def test_robots_collide_with_each_other(world):
    world.reset(seed=4)
    p = world.robots[0].pose
    # Put robot 1 just ahead of robot 0 (if that spot is free), facing it.
    for k in range(12):
        yaw = k * TURN_ANGLE
        x, y = p.x + 0.5 * math.cos(yaw), p.y + 0.5 * math.sin(yaw)
        if not world._blocked_static(x, y) and not world._blocked_static((p.x + x) / 2, (p.y + y) / 2):
            world.teleport(0, p.x, p.y, yaw)
            world.teleport(1, x, y, yaw + math.pi)
            break
    else:
        pytest.skip("no free spot beside robot 0")
    o = world.step({0: "forward"}).observations[0]
    assert o.collided
    # The other robot shows up in the camera as class `robot`.
    from camon.protocol.categories import ROBOT

    assert (o.semantic == ROBOT).sum() > 100


def _view_pose(world, obj, dist):
    """A free pose at `dist` from the object's footprint that sees it."""
    fp = obj.footprint
    for k in range(72):
        a = k * math.pi / 36
        dx, dy = math.cos(a), math.sin(a)
        # Step out from the centre until the footprint distance is `dist`.
        lo, hi = 0.0, 6.0
        for _ in range(60):  # bisection: the distance grows along the ray once outside
            t = 0.5 * (lo + hi)
            lo, hi = (t, hi) if fp.distance(fp.cx + t * dx, fp.cy + t * dy) < dist else (lo, t)
        x, y = fp.cx + hi * dx, fp.cy + hi * dy
        if world._blocked_static(x, y):
            continue
        yaw = math.atan2(fp.cy - y, fp.cx - x)
        o = world.teleport(0, x, y, yaw)
        if (o.instance == obj.instance).sum() >= 40:
            return x, y, yaw
    return None


@pytest.mark.parametrize("dist,ok", [(0.95, True), (1.0 - 1e-3, True), (1.06, False)])
def test_found_at_and_beyond_one_metre(dist, ok):
    with World(WorldConfig(num_robots=1, num_goals=1)) as w:
        for seed in range(10):
            w.reset(seed=seed, num_goals=1)
            for obj in w.house.objects_of(w.goals[0]):
                if obj.support is None and _view_pose(w, obj, dist) is not None:
                    res = w.step({0: "found"})
                    o = res.observations[0]
                    assert o.found is not None and o.found.success is ok
                    m = w.score()
                    assert m["progress"] == (1.0 if ok else 0.0)
                    assert m["failed_found"] == (0 if ok else 1)
                    if ok:
                        assert o.found.category == w.goals[0] and o.done
                    return
    pytest.fail("no seed gave a pose that sees a goal")


def test_found_needs_the_object_in_view():
    with World(WorldConfig(num_robots=1, num_goals=1)) as w:
        for seed in range(10):
            w.reset(seed=seed, num_goals=1)
            for obj in w.house.objects_of(w.goals[0]):
                pose = _view_pose(w, obj, 0.8) if obj.support is None else None
                if pose is None:
                    continue
                x, y, yaw = pose
                o = w.teleport(0, x, y, yaw + math.pi)  # back to the object
                if (o.instance == obj.instance).sum() > 0:
                    continue
                assert w.step({0: "found"}).observations[0].found.success is False
                return
    pytest.fail("no pose found")


def test_bad_actions_and_config():
    with World(WorldConfig(num_robots=1, camera=Camera(width=32, height=24))) as w:
        with pytest.raises(RuntimeError):
            w.step({0: "forward"})
        w.reset(seed=0)
        with pytest.raises(InvalidAction):
            w.step({0: "jump"})
        with pytest.raises(InvalidAction):
            w.step({5: "forward"})
        with pytest.raises(ValueError):
            w.reset(seed=0, goals=["unicorn"])
    with pytest.raises(ValueError):
        WorldConfig(num_robots=0)


def test_budget_ends_the_episode():
    with World(WorldConfig(num_robots=2, max_steps=5, camera=Camera(width=32, height=24))) as w:
        w.reset(seed=2)
        for _ in range(5):
            res = w.step({0: "left", 1: "left"})
        assert res.done and all(o.done for o in res.observations.values())
        res = w.step({0: "left"})
        assert res.events == [] and w.robots[0].steps == 5


def test_retired_robot_does_not_block_the_end():
    with World(WorldConfig(num_robots=2, max_steps=3, camera=Camera(width=32, height=24))) as w:
        w.reset(seed=2)
        w.retire(1)
        for _ in range(3):
            res = w.step({0: "noop"})
        assert res.done
