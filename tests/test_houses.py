import cv2
import numpy as np
import pytest

from camon.protocol.categories import HM3D_CATEGORIES, OBJECT_CATEGORIES
from sim_server.episodes import sample_episode
from sim_server.houses import HOUSE_SIZES, ROBOT_RADIUS, generate_house
from tests.helpers.bench import bench_rows

SEEDS = range(50)
ROOM_TYPES = {"living_room", "kitchen", "dining_room", "bedroom", "bathroom", "office", "hallway"}
ROOMS = {"small": (4, 10), "medium": (10, 16), "large": (16, 24)}


@pytest.fixture(scope="module", params=HOUSE_SIZES)
def houses(request):
    return {s: generate_house(s, request.param) for s in SEEDS}


def test_bench_houses_reports_each_size_against_the_bound():
    # Generation time is a benchmark figure (a loaded machine would break a
    # wall-clock assertion); here only that the figures are there and sane.
    rows = bench_rows("houses", "--seeds", "0-2")
    assert {(x["params"]["size"], x["params"]["stat"]) for x in rows} == {(s, st) for s in HOUSE_SIZES
                                                                         for st in ("p50", "max")}
    for x in rows:
        assert x["figure"] == "house_generation_ms" and x["params"]["samples"] == 3
        assert 0 < x["value"] and x["limit"] == 1000.0
        assert x["ratio"] == pytest.approx(x["value"] / x["limit"], rel=0.01, abs=1e-3)


def test_rooms_are_real_and_do_not_overlap(houses, request):
    lo, hi = ROOMS[request.node.callspec.params["houses"]]
    for s, h in houses.items():
        assert lo <= len(h.rooms) <= hi, s
        assert {r.type for r in h.rooms} <= ROOM_TYPES
        for a in h.rooms:
            for b in h.rooms:
                if a.id < b.id:
                    assert not a.interior.overlaps(b.interior), (s, a.id, b.id)
        assert 0.1 <= h.wall_thickness <= 0.2
        for d in h.doors:
            assert 0.9 <= d.width <= 1.2


def test_every_house_is_one_connected_free_region(houses):
    for s, h in houses.items():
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
    for s, h in houses.items():
        for o in h.objects:
            if o.support is not None:
                continue
            for w in h.walls:
                # Furniture may stand against a wall, never inside one.
                assert not o.footprint.inflate(-0.011).overlaps(w), (s, o.category, o.instance)
            for d in h.doors:
                assert not o.footprint.overlaps(d.gap), (s, o.category, d.id)


def test_corridors_in_the_larger_houses(houses, request):
    size = request.node.callspec.params["houses"]
    if size == "small":
        pytest.skip("small houses have no corridor, as in the first rounds")
    for s, h in houses.items():
        corridors = [r for r in h.rooms
                     if r.type == "hallway" and max(r.rect.w, r.rect.h) >= 4 * min(r.rect.w, r.rect.h)]
        assert len(corridors) == (1 if size == "medium" else 2), s
        # Every room but the corridors opens onto a corridor or a neighbour.
        doors_of = {r.id: 0 for r in h.rooms}
        for d in h.doors:
            for r in d.rooms:
                doors_of[r] += 1
        assert min(doors_of.values()) >= 1, s


def test_categories_and_goals(houses):
    seen = set()
    for s, h in houses.items():
        seen |= set(h.categories())
        # Every category sampled as a goal has a reachable instance.
        goals = sample_episode(h, 1, 3, np.random.default_rng([s, 7919])).goals
        assert len(goals) == 3 and len(set(goals)) == 3
        for g in goals:
            assert any(h.is_reachable(o) for o in h.objects_of(g)), (s, g)
    assert len(seen) >= 18, sorted(seen)
    assert set(HM3D_CATEGORIES) <= seen
    assert seen <= set(OBJECT_CATEGORIES)


def test_same_seed_same_house():
    a, b = generate_house(17), generate_house(17)
    assert a.summary() == b.summary()
    assert generate_house(17, "medium").summary() == generate_house(17, "medium").summary()
    assert generate_house(17, "medium").summary() != generate_house(17, "large").summary()
    assert [o.parts for o in a.objects] == [o.parts for o in b.objects]
    assert generate_house(18).summary() != a.summary()


def test_bad_seed_or_size_is_rejected():
    with pytest.raises(ValueError):
        generate_house(-1)
    with pytest.raises(ValueError, match="small, medium, large"):
        generate_house(1, "huge")
