"""Perception on simulator-rendered frames: the map, the waypoint graph, the
rooms, the describer; and over 20 seeds against the ground truth."""

import asyncio
import json
import math

import networkx as nx
import numpy as np
import pytest

from camon.robot.describe import Describer, jpeg_data_url, semantic_description
from camon.robot.perception.mapping import DetectionNoise, SemanticMap
from camon.robot.perception.panorama import RoomViews
from camon.robot.perception.rooms import RoomSegmenter, guess_room_type
from camon.robot.perception.topology import Topology, skeleton_graph
from camon.robot.perception.tour import record_tour, score_tour
from sim_server.world import InvalidAction, World, WorldConfig
from tests.helpers import on_both_cores, sweep


@pytest.fixture(scope="module")
def world():
    with World(WorldConfig(num_robots=1)) as w:
        yield w


def spin(world, smap, x=None, y=None):
    r = world.robots[0]
    x = r.pose.x if x is None else x
    y = r.pose.y if y is None else y
    for k in range(12):
        o = world.teleport(0, x, y, k * math.pi / 6)
        smap.update(o.depth, o.pose.x, o.pose.y, o.pose.yaw, o.semantic, o.instance)
    return o


def test_map_of_one_panorama_matches_the_truth(world):
    world.reset(seed=3)
    smap = SemanticMap()
    spin(world, smap)
    assert smap.explored.sum() > 2000 and smap.obstacle.sum() > 100 and smap.wall.sum() > 50
    assert smap.explored_cells == smap.explored.sum()
    # Every obstacle cell is within one cell of a true obstacle.
    spec = world.house.grid_spec()
    occ = spec.rasterize(world.house.floor_obstacles())
    import cv2

    near = cv2.dilate(occ.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)
    r, c = np.nonzero(smap.obstacle)
    x, y = smap.cell_to_world(r, c)
    gr, gc = np.floor((y - spec.oy) / spec.res).astype(int), np.floor((x - spec.ox) / spec.res).astype(int)
    assert near[gr, gc].mean() > 0.99
    # Objects seen are remembered with the right category, near their footprint.
    assert smap.instances
    for inst in smap.instances.values():
        obj = next(o for o in world.house.objects if o.instance == inst.instance)
        assert inst.category == obj.category
        px, py = inst.position()
        assert obj.footprint.distance(px, py) < 0.3
        assert inst.frames


def test_the_map_grows_as_the_robot_sees_farther(world):
    world.reset(seed=7)
    smap = SemanticMap()
    o = world.observation(0)
    smap.update(o.depth, o.pose.x, o.pose.y, o.pose.yaw, o.semantic, o.instance)
    first_shape, first_origin = smap.shape, smap.origin
    explored_before = smap.explored.copy()
    # Go to the far end of the house: the arrays grow, old cells keep their place.
    far = max(world.house.rooms, key=lambda rm: math.dist((rm.interior.cx, rm.interior.cy), (o.pose.x, o.pose.y)))
    from camon.robot.perception.tour import _free_near

    fx, fy = _free_near(world, far.interior.cx, far.interior.cy)
    spin(world, smap, fx, fy)
    assert smap.shape != first_shape
    dr, dc = first_origin[0] - smap.origin[0], first_origin[1] - smap.origin[1]
    h, w = explored_before.shape
    assert (smap.explored[dr:dr + h, dc:dc + w] | smap.obstacle[dr:dr + h, dc:dc + w])[explored_before].all()


def test_a_robot_against_a_wall(world):
    world.reset(seed=1)  # (straight ahead of the start: a wall)
    r = world.robots[0]
    # Drive forward until the wall stops us; the wall is then < 0.5 m: depth 0.
    for _ in range(100):
        o = world.step({0: "forward"}).observations[0]
        if o.collided:
            break
    assert o.collided
    smap = SemanticMap()
    smap.update(o.depth, r.pose.x, r.pose.y, r.pose.yaw, o.semantic, o.instance)
    assert (o.depth == 0).mean() > 0.3
    # No return is not an obstacle far away, and no free space is invented through the wall.
    ahead_x = r.pose.x + 0.6 * math.cos(r.pose.yaw)
    ahead_y = r.pose.y + 0.6 * math.sin(r.pose.yaw)
    rr, cc = smap.world_to_cell(ahead_x, ahead_y)
    assert not smap.explored[rr, cc]


def test_nothing_in_view_and_depth_at_the_clip_limits():
    smap = SemanticMap()
    # Nothing within range anywhere: all readings saturate at 5 m.
    far = np.full((240, 320), 5.0, np.float32)
    smap.update(far, 0.0, 0.0, 0.0, np.zeros((240, 320), np.uint8), np.zeros((240, 320), np.uint16))
    assert smap.obstacle.sum() == 0 and not smap.instances
    r, c = smap.world_to_cell(4.5, 0.0)
    assert smap.explored[r, c]  # free out to the range
    r, c = smap.world_to_cell(5.6, 0.0)
    assert not smap.explored[r, c]  # and not beyond
    # Everything too near: nothing is known but the floor under the robot.
    smap2 = SemanticMap()
    smap2.update(np.zeros((240, 320), np.float32), 0.0, 0.0, 0.0)
    assert 0 < smap2.explored.sum() <= math.pi * (0.18 / 0.05 + 1) ** 2 and smap2.obstacle.sum() == 0
    # A flat wall exactly at the near limit, 0.5 m ahead: obstacles there, free before it.
    smap3 = SemanticMap()
    smap3.update(np.full((240, 320), 0.5, np.float32), 0.0, 0.0, 0.0)
    r, c = smap3.world_to_cell(0.52, 0.0)
    assert smap3.obstacle[r - 1:r + 2, c - 1:c + 2].any()
    r, c = smap3.world_to_cell(0.3, 0.0)
    assert smap3.explored[r, c]


def test_a_teammate_hides_what_is_behind_it_but_is_no_obstacle():
    from camon.protocol.categories import ROBOT, WALL

    # A wall 3 m ahead, and something 1 m ahead filling the middle columns.
    depth = np.full((240, 320), 3.0, np.float32)
    depth[:, 140:180] = 1.0
    for label, mapped in ((WALL, True), (ROBOT, False)):
        sem = np.full((240, 320), WALL, np.uint8)
        sem[:, 140:180] = label
        smap = SemanticMap()
        smap.update(depth, 0.0, 0.0, 0.0, sem, np.zeros((240, 320), np.uint16))
        r, c = smap.world_to_cell(1.0, 0.0)
        assert smap.obstacle[r - 2:r + 3, c - 2:c + 3].any() == mapped, label
        r, c = smap.world_to_cell(2.0, 0.0)
        assert not smap.explored[r, c]  # behind it: unknown either way
        r, c = smap.world_to_cell(0.6, 0.0)
        assert smap.explored[r, c]
        r, c = smap.world_to_cell(3.0, 1.5)
        assert smap.obstacle[r - 2:r + 3, c - 2:c + 3].any()  # the wall beside it is mapped


def test_detection_noise_misses_and_confuses(world):
    world.reset(seed=3)
    clean, noisy = SemanticMap(), SemanticMap(noise=DetectionNoise(miss_rate=0.0, confuse_rate=1.0, seed=1))
    spin(world, clean)
    spin(world, noisy)
    assert clean.instances and noisy.instances
    wrong = [i for i in noisy.instances if noisy.instances[i].category != clean.instances[i].category]
    assert len(wrong) == len(noisy.instances)
    missing = SemanticMap(noise=DetectionNoise(miss_rate=1.0))
    spin(world, missing)
    assert not missing.instances
    with pytest.raises(ValueError):
        DetectionNoise(miss_rate=1.5)


def test_skeleton_graph_on_a_hand_made_grid():
    # A plus-shaped corridor: one junction, four ends; lengths about 1 m each.
    nav = np.zeros((61, 61), bool)
    nav[28:33, 5:56] = True
    nav[5:56, 28:33] = True
    g = skeleton_graph(nav, 0.05)
    kinds = sorted(d["kind"] for _, d in g.nodes(data=True))
    assert kinds == ["end", "end", "end", "end", "junction"]
    for _, _, d in g.edges(data=True):
        assert 0.9 < d["length"] < 1.35
    # Short spurs are pruned: a 0.3 m stub off a long corridor leaves one edge.
    nav = np.zeros((40, 100), bool)
    nav[18:23, 5:95] = True
    nav[12:23, 48:53] = True
    g = skeleton_graph(nav, 0.05)
    assert g.number_of_edges() == 1 and nx.number_connected_components(g) == 1


def test_topology_is_lazy_and_connected_per_free_region(world):
    world.reset(seed=5)
    smap = SemanticMap()
    topo = Topology()
    spin(world, smap)
    assert topo.update(smap)
    assert not topo.update(smap)  # nothing changed: no rebuild
    import cv2

    n, _ = cv2.connectedComponents(topo.nav.astype(np.uint8), connectivity=8)
    assert topo.components() == n - 1
    node = topo.nearest_node(world.robots[0].pose.x, world.robots[0].pose.y)
    assert node is not None and topo.graph.nodes[node]["kind"] in ("end", "junction", "loop")


def test_a_deferred_rebuild_is_the_graph_of_the_map_it_was_decided_on(world):
    """`update` decides, the first read builds: from the map as it was at
    `update`, even when the map has grown (and its origin moved) since."""
    world.reset(seed=5)
    smap = SemanticMap()
    o = spin(world, smap)
    now, later = Topology(), Topology()
    assert now.update(smap) and later.update(smap)
    now.build()
    assert (now.built, later.built) == (1, 0)
    origin = smap.origin
    for dx, dy in [(s * d, 0.0) for s in (-1, 1) for d in (4.0, 3.0, 2.0)] + \
            [(0.0, s * d) for s in (-1, 1) for d in (4.0, 3.0, 2.0)]:
        try:  # looks around elsewhere grow the map (to the west or south: a new origin)
            spin(world, smap, o.pose.x + dx, o.pose.y + dy)
        except InvalidAction:
            continue  # inside furniture or out of the house
    assert smap.origin != origin
    assert sorted(later.graph.nodes(data=True)) == sorted(now.graph.nodes(data=True))
    assert sorted(later.graph.edges(data="length")) == sorted(now.graph.edges(data="length"))
    assert (later.nav == now.nav).all() and later.built == 1
    assert later.update(smap) and later.built == 1  # decided, not yet read
    assert later.graph.number_of_nodes() > now.graph.number_of_nodes() and later.built == 2


def test_room_ids_stay_stable_as_the_map_grows(world):
    world.reset(seed=4)
    tour = record_tour(world, 4)
    smap, seg = SemanticMap(), RoomSegmenter()
    half = len(tour.frames) // 2
    for f in tour.frames[:half]:
        smap.update(f.depth, *f.pose, f.semantic, f.instance)
    first = {rid: r.centroid for rid, r in seg.update(smap).items()}
    for f in tour.frames[half:]:
        smap.update(f.depth, *f.pose, f.semantic, f.instance)
    second = seg.update(smap)
    kept = [rid for rid in first if rid in second and math.dist(first[rid], second[rid].centroid) < 1.0]
    assert len(kept) >= 0.8 * len(first)
    for r in second.values():
        assert r.outline and 0.0 < r.explored <= 1.0 and r.area_m2 > 1.0


def test_room_type_guess():
    assert guess_room_type(["bed", "nightstand"]) == "bedroom"
    assert guess_room_type(["toilet"]) == "bathroom"
    assert guess_room_type(["refrigerator", "oven"]) == "kitchen"
    assert guess_room_type(["dining_table", "chair"]) == "dining_room"
    assert guess_room_type(["desk", "laptop"]) == "office"
    assert guess_room_type(["sofa", "tv_monitor"]) == "living_room"
    assert guess_room_type([], explored=1.0) == "hallway"
    assert guess_room_type([], explored=0.1) == "unknown"


def test_best_views_and_the_semantic_describer(world):
    world.reset(seed=4)
    tour = record_tour(world, 4)
    smap, seg, views = SemanticMap(), RoomSegmenter(), RoomViews()
    for f in tour.frames:
        smap.update(f.depth, *f.pose, f.semantic, f.instance)
    rooms = seg.update(smap)
    labels = seg.labels(smap)
    for f in tour.frames:
        views.add(smap, labels, f.depth, f.pose, f.semantic, f.rgb)
    assert set(views.best) == set(rooms)
    room = max(rooms.values(), key=lambda r: len(r.categories))
    d = semantic_description(views.best[room.id].semantic, room.categories, room.explored)
    assert d.room_type == room.type and set(room.categories) <= set(d.objects)
    assert d.description.startswith("A ") and d.description.endswith(".")


@pytest.mark.slow
def test_seeds_against_the_ground_truth():
    parts = on_both_cores(_tour_scores, seeds=sweep(10, 20))
    agreements = [a for part in parts for a in part[0]]
    ok, total, types = (sum(part[i] for part in parts) for i in (1, 2, 3))
    assert min(agreements) >= 0.95, agreements
    assert ok >= 0.9 * total, (ok, total)
    assert types >= 0.8 * total, (types, total)


def _tour_scores(seeds: list[int]) -> tuple[list[float], int, int, int]:
    agreements, ok, total, types = [], 0, 0, 0
    with World(WorldConfig(num_robots=1)) as world:
        for seed in seeds:
            s = score_tour(world, record_tour(world, seed))
            agreements.append(s.obstacle_agreement)
            ok += s.rooms_iou_ok
            total += s.rooms_total
            types += s.types_ok
            assert s.graph_components == s.free_components, seed
    return agreements, ok, total, types


def test_openai_describer_over_http(world):
    from camon.planning.chat import ChatClient
    from tests.helpers.chat_server import ChatServer

    world.reset(seed=4)
    o = world.observation(0)
    answer = json.dumps({"room_type": "bedroom", "objects": ["bed", "nightstand"], "description": "A bedroom."})
    with ChatServer([("content", answer), ("content", "it is a bedroom"),
                     ("content", json.dumps({"room_type": "garage", "objects": [], "description": ""}))]) as srv:
        chat = ChatClient(srv.base_url, "vision-model", timeout_s=5, max_retries=0)
        desc = Describer("openai", chat)
        d, source = asyncio.run(desc.describe(o.rgb, o.semantic, ["sofa"]))
        assert source == "openai" and d.room_type == "bedroom" and d.objects == ["bed", "nightstand"]
        req = srv.requests[0]
        parts = req["messages"][0]["content"]
        image = next(p for p in parts if p["type"] == "image_url")["image_url"]["url"]
        assert image.startswith("data:image/jpeg;base64,") and len(image) > 2000
        import base64

        import cv2

        jpeg = cv2.imdecode(np.frombuffer(base64.b64decode(image.split(",", 1)[1]), np.uint8), cv2.IMREAD_COLOR)
        assert jpeg.shape == (240, 320, 3)
        schema = req["response_format"]["json_schema"]["schema"]
        assert set(schema["required"]) == {"room_type", "objects", "description"}
        # A malformed answer and a made-up room type both fall back, counted.
        d2, s2 = asyncio.run(desc.describe(o.rgb, o.semantic, ["sofa"]))
        d3, s3 = asyncio.run(desc.describe(o.rgb, o.semantic, ["sofa"]))
        assert s2 == s3 == "semantic" and "sofa" in d2.objects
        assert desc.stats.fallbacks == {"not_json": 1, "schema": 1}
    assert jpeg_data_url(o.rgb).startswith("data:image/jpeg")


def test_bench_perception_json():
    from tests.helpers.bench import bench_rows

    rows = bench_rows("perception", "--seeds", "11")
    figures = {(x["figure"], x["params"]["stat"]) for x in rows}
    assert figures == {(f, s) for f in ("map_update_ms", "topology_update_ms", "room_segmentation_ms")
                       for s in ("p50", "p95")}
    for x in rows:
        # (the ratio is rounded to 3 places, so a small one is off by more than 1%)
        assert x["value"] > 0 and x["limit"] > 0 \
            and x["ratio"] == pytest.approx(x["value"] / x["limit"], rel=0.01, abs=1e-3)


def test_cells_by_label_is_argwhere_of_each_label_in_one_pass():
    import cv2

    from camon.robot.perception.mapping import cells_by_label

    rng = np.random.default_rng(0)
    for _ in range(20):
        n, lab = cv2.connectedComponents((rng.random((60, 80)) < 0.3).astype(np.uint8), connectivity=8)
        got = cells_by_label(lab, n)
        assert len(got) == n - 1
        for k in range(1, n):
            assert np.array_equal(got[k - 1], np.argwhere(lab == k))
    assert cells_by_label(np.zeros((4, 4), np.int32), 1) == []
