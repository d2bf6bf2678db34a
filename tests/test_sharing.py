"""A team's maps (camon.robot.perception.sharing, camon.team.mapshare): a
robot's own patch, what a teammate takes in and what it leaves alone, its
own view winning over a teammate's word, and what a receiver refuses."""

import asyncio
import zlib
from types import SimpleNamespace

import numpy as np

from camon.bus import Sample
from camon.bus.local import LocalBus
from camon.protocol import MapPatch, MapRefutation, TeamKeys, encode
from camon.robot.motion import frontier_cells
from camon.robot.perception.mapping import SemanticMap
from camon.robot.perception.sharing import (
    LAYERS,
    forget_borrowed,
    forget_lent,
    own_cells,
    own_patch,
    take_in,
    unpack,
)
from camon.team.checks import House
from camon.team.mapshare import PENDING_MAX, REFUTE_MAX, MapView

WALL_AHEAD = np.full((240, 320), 2.0, np.float32)  # a wall 2 m ahead across the whole view


def _seen(x: float = 0.0, y: float = 0.0, yaw: float = 0.0) -> SemanticMap:
    m = SemanticMap()
    m.update(WALL_AHEAD, x, y, yaw)
    return m


def _layers(m: SemanticMap, row: int, col: int, rows: int, cols: int) -> np.ndarray:
    o = m.origin
    sl = (slice(row - o[0], row - o[0] + rows), slice(col - o[1], col - o[1] + cols))
    return np.stack([m.free()[sl], m.obstacle[sl], m.wall[sl]])


def test_a_robots_patch_is_its_last_frames_window_of_its_own_map():
    m = _seen()
    row, col, rows, cols, cells = own_patch(m)
    layers = unpack(rows, cols, cells)
    assert layers is not None and layers.shape == (LAYERS, rows, cols)
    assert np.array_equal(layers, _layers(m, row, col, rows, cols))
    assert layers[0].sum() > 1000 and layers[1].sum() > 50  # the floor up to the wall, and the wall
    assert len(cells) < 2000  # compressed: a frame's window is mostly runs


def test_a_teammate_takes_in_what_it_does_not_know_and_plans_to_the_teams_frontiers():
    mate = _seen(0.0, 0.0, 0.0)  # looks east
    me = _seen(0.0, 0.0, np.pi)  # looks west from the same spot
    before = frontier_cells(me).sum()
    known_before = me.known().copy()
    row, col, rows, cols, cells = own_patch(mate)
    layers = unpack(rows, cols, cells)
    assert take_in(me, row, col, layers) > 1000
    # Cells it saw itself are as it saw them; the rest east of it is the teammate's, borrowed.
    o = me.origin
    sl = (slice(row - o[0], row - o[0] + rows), slice(col - o[1], col - o[1] + cols))
    mine = known_before[sl]
    assert not me.borrowed[sl][mine].any()
    assert me.borrowed.sum() > 1000
    east_r, east_c = me.world_to_cell(1.5, 0.0)
    assert me.free()[east_r, east_c] and me.borrowed[east_r, east_c]
    assert frontier_cells(me).sum() != before  # its frontiers are now the team's
    # Nothing borrowed goes out again: its own patch holds only what it saw.
    _, _, _, _, mine_cells = own_patch(me)
    r2, c2, rows2, cols2, _ = own_patch(me)
    again = unpack(rows2, cols2, mine_cells)
    o = me.origin
    assert not (again[0] & me.borrowed[r2 - o[0]:r2 - o[0] + rows2, c2 - o[1]:c2 - o[1] + cols2]).any()
    # Taking the same patch in twice changes nothing more.
    assert take_in(me, row, col, layers) == 0


def test_its_own_view_replaces_a_false_word_from_a_teammate():
    me = _seen(0.0, 0.0, np.pi)  # knows the west only
    # A forged patch: a wall of obstacles 1 m east, where it has not looked.
    r, c = (int(v) for v in me.world_to_cell(1.0, -1.0))
    row, col = r + me.origin[0], c + me.origin[1]
    layers = np.zeros((LAYERS, 40, 4), bool)
    layers[1] = True
    assert take_in(me, row, col, layers) > 0
    er, ec = me.world_to_cell(1.0, 0.0)
    assert me.obstacle[er, ec] and me.borrowed[er, ec]
    # It turns east and sees open floor up to a wall 2 m away: the false obstacles go.
    me.update(WALL_AHEAD, 0.0, 0.0, 0.0)
    assert not me.obstacle[er, ec] and me.free()[er, ec] and not me.borrowed[er, ec]


def test_a_patch_never_overwrites_what_the_robot_saw_itself():
    me = _seen()
    r, c = (int(v) for v in me.world_to_cell(1.0, 0.0))
    assert me.free()[r, c]
    layers = np.zeros((LAYERS, 10, 10), bool)
    layers[1] = True  # "obstacles" over floor it saw
    assert take_in(me, r - 5 + me.origin[0], c - 5 + me.origin[1], layers) == 0
    assert me.free()[r, c] and not me.borrowed.any()


def test_unpack_refuses_cells_that_are_not_the_windows():
    good = zlib.compress(np.packbits(np.zeros(LAYERS * 4 * 4, bool)).tobytes())
    assert unpack(4, 4, good) is not None
    assert unpack(5, 4, good) is None  # too short for 5 by 4
    assert unpack(4, 4, b"not zlib") is None
    assert unpack(2, 2, good) is None  # more than 2 by 2 needs
    bomb = zlib.compress(bytes(50_000_000))  # 50 MB of zeros in 50 KB: never inflated past what 4 by 4 needs
    assert len(bomb) < MapPatch.max_bytes and unpack(4, 4, bomb) is None


def _view(me: int = 0):
    drops, put = [], []
    house = House(("bed",), 3, (0.0, 0.0, 10.0, 8.0))
    view = MapView(SimpleNamespace(put=lambda *a, **kw: put.append(a)), me, lambda: house,
                   lambda reason, *a: drops.append(reason))
    return view, drops, put


def _patch_sample(robot: int, key_robot: int | None = None, row: int = 20, col: int = 20, rows: int = 4,
                  cols: int = 4, cells: bytes | None = None) -> Sample:
    if cells is None:
        cells = zlib.compress(np.packbits(np.ones(LAYERS * rows * cols, bool)).tobytes())
    p = MapPatch(robot=robot, round=3, row=row, col=col, rows=rows, cols=cols, cells=cells)
    return Sample(f"team/map/{robot if key_robot is None else key_robot}", encode(p))


def test_what_a_robot_takes_from_the_wire():
    view, drops, put = _view()
    view.on_map(_patch_sample(1))
    [(robot, row, col, layers, refutes)] = view.take()
    assert (robot, row, col, layers.shape, refutes) == (1, 20, 20, (LAYERS, 4, 4), False) and layers.all()
    assert view.take() == []  # each patch once
    view.on_map(_patch_sample(2, key_robot=1))  # in another's name
    view.on_map(_patch_sample(1, row=-2000))  # 100 m off the house
    view.on_map(_patch_sample(7))  # no such robot
    view.on_map(_patch_sample(0))  # ours, never put by us
    view.on_map(_patch_sample(1, cells=b"garbage"))  # not the cells of 4 by 4
    view.on_map(Sample("team/map/1", b"\x93garbage"))
    view.on_map(Sample("team/map/1", encode(MapPatch(robot=1, round=3, row=0, col=0, rows=1, cols=1,
                                                      cells=bytes(70_000)))))  # over the kind's size
    assert drops == ["map_not_from_sender", "map_out_of_house", "map_out_of_house", "map_forged",
                     "malformed_map", "malformed_map", "oversize_map"], drops
    assert view.take() == []
    view.tell(4, 20, 20, 4, 4, zlib.compress(bytes(6)))
    view.tell(5, 24, 20, 4, 4, zlib.compress(bytes(6)))
    view.on_map(Sample("team/map/0", view._mine[0]))  # our own, back from the bus after the next put
    assert len(drops) == 7 and view.sent == 2 and put[0][0] == "team/map/0" and view.forged() == [(20, 20, 4, 4)]


def test_a_flood_of_patches_holds_only_the_latest():
    view, drops, _ = _view()
    for _ in range(PENDING_MAX + 10):
        view.on_map(_patch_sample(1))
    assert len(view.take()) == PENDING_MAX and drops == []


def test_a_robot_with_nothing_left_forgets_what_teammates_said():
    me = _seen(0.0, 0.0, np.pi)
    known, explored_cells = me.known().copy(), me.explored_cells
    r, c = (int(v) for v in me.world_to_cell(0.5, -2.0))
    layers = np.zeros((LAYERS, 80, 40), bool)
    layers[1] = True  # a forged wall all round its east side
    assert take_in(me, r + me.origin[0], c + me.origin[1], layers) > 0
    assert forget_borrowed(me) == 80 * 40
    assert np.array_equal(me.known(), known) and me.explored_cells == explored_cells and not me.borrowed.any()
    assert forget_borrowed(me) == 0


def _wall_east(me: SemanticMap, rows: int = 40, cols: int = 4, east_m: float = 1.0) -> tuple[int, int, np.ndarray]:
    """A forged patch: a band of obstacles east of the robot, where it has not looked."""
    r, c = (int(v) for v in me.world_to_cell(east_m, -1.0))
    layers = np.zeros((LAYERS, rows, cols), bool)
    layers[1] = True
    return r + me.origin[0], c + me.origin[1], layers


def test_a_forgery_in_a_robots_name_is_owed_a_refutation_once_a_window():
    view, drops, put = _view(me=0)
    view.on_map(_patch_sample(0))  # ours, never put by us
    view.on_map(_patch_sample(0))  # the same window again
    view.on_map(_patch_sample(0, row=30))
    assert drops == ["map_forged"] * 3
    assert view.forged() == [(20, 20, 4, 4), (30, 20, 4, 4)] and view.forged() == []
    view.refute(5, 20, 20, 4, 4, zlib.compress(bytes(6)))
    [(key, mine, kind)] = put
    assert key == "team/unmap/0" and kind == "map" and view.refuted == 1
    view.on_unmap(Sample("team/unmap/0", mine))  # our own, back from the bus: nothing owed
    assert view.forged() == [] and len(drops) == 3
    # A refutation in our name we never put is answered like a forged patch.
    forged = MapRefutation(robot=0, round=5, row=40, col=40, rows=2, cols=2, cells=zlib.compress(bytes(2)))
    view.on_unmap(Sample("team/unmap/0", encode(forged)))
    assert drops[-1] == "unmap_forged" and view.forged() == [(40, 40, 2, 2)]
    # A flood of forgeries is answered a few windows a step, not one put each.
    for k in range(3 * REFUTE_MAX):
        view.on_map(_patch_sample(0, row=k))
    assert len(view.forged()) == REFUTE_MAX and len(view.forged()) == REFUTE_MAX
    # Refutations from the wrong party are dropped like patches.
    view.on_unmap(Sample("team/unmap/1", encode(MapRefutation(robot=2, round=1, row=0, col=0, rows=1, cols=1,
                                                             cells=zlib.compress(bytes(1))))))
    view.on_unmap(Sample("team/unmap/1", b"\x93garbage"))
    assert drops[-2:] == ["unmap_not_from_sender", "malformed_unmap"], drops
    # A teammate's refutation is heard as one.
    view.on_unmap(Sample("team/unmap/1", encode(MapRefutation(robot=1, round=1, row=20, col=20, rows=4, cols=4,
                                                             cells=zlib.compress(np.packbits(np.zeros(48, bool))
                                                                                 .tobytes())))))
    [heard] = view.take()
    assert heard.refutes and heard.robot == 1 and not heard.layers.any()


def test_a_refutation_forgets_what_that_robot_lent_in_the_window_and_nothing_else():
    me = _seen(0.0, 0.0, np.pi)
    known, explored_cells = me.known().copy(), me.explored_cells
    row, col, wall = _wall_east(me)
    assert take_in(me, row, col, wall, lender=1) > 0  # forged in robot 1's name
    other = np.zeros((LAYERS, 40, 4), bool)
    other[0] = True
    assert take_in(me, row, col + 4, other, lender=2) > 0  # robot 2's word beside it, overlapping the window
    lent2 = me.borrowed.copy()
    assert forget_lent(me, 2, row - 1000, col, 10, 10) == 0  # a window off the map
    assert forget_lent(me, 1, row, col, 40, 8) == 40 * 4  # robot 1's cells only
    o = me.origin
    sl = (slice(row - o[0], row - o[0] + 40), slice(col + 4 - o[1], col + 8 - o[1]))
    assert me.borrowed[sl].all() and me.free()[sl].all()  # robot 2's stand
    assert not (me.borrowed & (me.lender == 1 + 1)).any()  # (a lender is its id + 1)
    assert np.array_equal(me.borrowed, lent2 & (me.lender == 2 + 1))
    assert np.array_equal(me.known() & ~me.borrowed, known)  # its own view untouched
    assert me.explored_cells == explored_cells + 40 * 4


def test_own_cells_of_a_window_beyond_the_map_are_unknown_there():
    m = _seen()
    row, col, rows, cols, cells = own_patch(m)
    assert own_cells(m, row, col, rows, cols) == cells  # the last frame's window: its patch
    wide = unpack(rows + 20, cols + 20, own_cells(m, row - 10, col - 10, rows + 20, cols + 20))
    assert wide is not None and np.array_equal(wide[:, 10:-10, 10:-10], unpack(rows, cols, cells))
    assert not wide[:, :10].any() and not wide[:, -10:].any()
    far = unpack(5, 5, own_cells(m, row + 10_000, col, 5, 5))
    assert far is not None and not far.any()


def test_a_forged_patch_lasts_until_the_robot_it_names_refutes_it_over_a_bus():
    """Three MapViews on one in-process bus (the same keys as over Zenoh):
    another client forges a wall in robot 1's name; robot 2 takes it in as
    any patch; robot 1 hears a patch it never put and refutes it with its
    own cells there; robot 2 then holds no cell of the forgery."""

    async def run() -> None:
        net = LocalBus.Net()
        house = House(("bed",), 3, None)
        views, maps, drops = {}, {}, []
        for rid, yaw in ((1, 0.0), (2, np.pi)):
            bus = LocalBus(net)
            views[rid] = MapView(bus, rid, lambda: house, lambda reason, *a: drops.append(reason))
            bus.subscribe(TeamKeys.MAPS, "map").handle_with(views[rid].on_map)
            bus.subscribe(TeamKeys.UNMAPS, "map").handle_with(views[rid].on_unmap)
            maps[rid] = _seen(0.0, 0.0, yaw)
        me = maps[2]
        known = me.known().copy()
        row, col, wall = _wall_east(me)
        forger = LocalBus(net)
        forger.put(TeamKeys.map(1), encode(MapPatch(robot=1, round=7, row=row, col=col, rows=40, cols=4,
                                                    cells=zlib.compress(np.packbits(wall).tobytes()))), "map")
        await net.settle()
        for heard in views[2].take():
            take_in(me, heard.row, heard.col, heard.layers, lender=heard.robot)
        assert me.obstacle.sum() > 0 and (me.borrowed & me.obstacle).sum() == 40 * 4  # believed at first
        assert drops == ["map_forged"]
        for w in views[1].forged():
            views[1].refute(8, *w, own_cells(maps[1], *w))
        await net.settle()
        [heard] = views[2].take()
        assert heard.refutes and heard.robot == 1
        forget_lent(me, heard.robot, heard.row, heard.col, *heard.layers.shape[1:])
        take_in(me, heard.row, heard.col, heard.layers, lender=heard.robot)
        o = me.origin
        sl = (slice(row - o[0], row - o[0] + 40), slice(col - o[1], col - o[1] + 4))
        assert not me.obstacle[sl][~known[sl]].any()  # no forged obstacle left
        # What robot 1 saw there itself is what robot 2 holds there now.
        theirs = unpack(40, 4, own_cells(maps[1], row, col, 40, 4))
        assert np.array_equal(me.free()[sl] & me.borrowed[sl], theirs[0] & ~known[sl])
        assert drops == ["map_forged"] and views[1].refuted == 1

    asyncio.run(run())
