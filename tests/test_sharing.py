"""A team's maps (camon.robot.perception.sharing, camon.team.mapshare): a
robot's own patch, what a teammate takes in and what it leaves alone, its
own view winning over a teammate's word, and what a receiver refuses."""

import zlib
from types import SimpleNamespace

import numpy as np

from camon.bus import Sample
from camon.protocol import MapPatch, encode
from camon.robot.motion import frontier_cells
from camon.robot.perception.mapping import SemanticMap
from camon.robot.perception.sharing import LAYERS, forget_borrowed, own_patch, take_in, unpack
from camon.team.checks import House
from camon.team.mapshare import PENDING_MAX, MapView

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
    [(row, col, layers)] = view.take()
    assert (row, col, layers.shape) == (20, 20, (LAYERS, 4, 4)) and layers.all()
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
    view.on_map(Sample("team/map/0", view._mine))  # our own, back from the bus
    assert len(drops) == 7 and view.sent == 1 and put[0][0] == "team/map/0"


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
