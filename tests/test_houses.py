import time

import cv2
import numpy as np
import pytest

from camon.categories import HM3D_CATEGORIES, OBJECT_CATEGORIES
from sim_server.houses import ROBOT_RADIUS, generate_house
from sim_server.world import World, WorldConfig

SEEDS = range(50)
ROOM_TYPES = {"living_room", "kitchen", "dining_room", "bedroom", "bathroom", "office", "hallway"}


@pytest.fixture(scope="module")
def houses():
    out = {}
    for s in SEEDS:
        t0 = time.perf_counter()
        out[s] = (generate_house(s), time.perf_counter() - t0)
    return out


def test_generation_is_fast(houses):
    # The bound is 1 s per house; a loaded CI box keeps well within it.
    worst = max(dt for _, dt in houses.values())
    assert worst < 1.0, f"slowest house took {worst:.3f} s"


def test_rooms_are_real_and_do_not_overlap(houses):
    for s, (h, _) in houses.items():
        assert 4 <= len(h.rooms) <= 10, s
        assert {r.type for r in h.rooms} <= ROOM_TYPES
        for a in h.rooms:
            for b in h.rooms:
                if a.id < b.id:
                    assert not a.interior.overlaps(b.interior), (s, a.id, b.id)
        assert 0.1 <= h.wall_thickness <= 0.2
        for d in h.doors:
            assert 0.9 <= d.width <= 1.2


def test_every_house_is_one_connected_free_region(houses):
    for s, (h, _) in houses.items():
        spec = h.grid_spec()
        free = h.traversable(ROBOT_RADIUS)
        inside = np.zeros_like(free)
        inside[spec.rect_slice(h.bounds)] = True
        n, _ = cv2.connectedComponents((free & inside).astype(np.uint8), connectivity=8)
        assert n - 1 == 1, f"seed {s}: {n - 1} free regions inside the house"
        reach = h.reachable()
        for room in h.rooms:
            assert reach[spec.rect_slice(room.interior)].any(), f"seed {s}: room {room.id} unreachable"
        for d in h.doors:
            assert reach[spec.to_cell(d.x, d.y)], f"seed {s}: door {d.id} blocked"


def test_objects_are_clear_of_walls_and_doors(houses):
    for s, (h, _) in houses.items():
        for o in h.objects:
            if o.support is not None:
                continue
            for w in h.walls:
                # Furniture may stand against a wall, never inside one.
                assert not o.footprint.inflate(-0.011).overlaps(w), (s, o.category, o.instance)
            for d in h.doors:
                assert not o.footprint.overlaps(d.gap), (s, o.category, d.id)


def test_categories_and_goals(houses):
    seen = set()
    with World(WorldConfig(num_robots=1, width=32, height=24)) as world:
        for s, (h, _) in houses.items():
            seen |= set(h.categories())
            # Every category sampled as a goal has a reachable instance.
            goals = world._sample_goals(h, 3, np.random.default_rng([s, 7919]))
            assert len(goals) == 3 and len(set(goals)) == 3
            for g in goals:
                assert any(h.is_reachable(o) for o in h.objects_of(g)), (s, g)
    assert len(seen) >= 18, sorted(seen)
    assert set(HM3D_CATEGORIES) <= seen
    assert seen <= set(OBJECT_CATEGORIES)


def test_same_seed_same_house():
    a, b = generate_house(17), generate_house(17)
    assert a.summary() == b.summary()
    assert [o.parts for o in a.objects] == [o.parts for o in b.objects]
    assert generate_house(18).summary() != a.summary()


def test_bad_seed_is_rejected():
    with pytest.raises(ValueError):
        generate_house(-1)
