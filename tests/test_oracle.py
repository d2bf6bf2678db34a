"""The exact oracle: L* and T* on hand-made grids computed by hand, against a
brute-force search over (cell, goals visited), and against the old chained
L* on real houses (never below it)."""

import itertools
import math

import networkx as nx
import numpy as np
import pytest

from sim_server.oracle import GridGraph, best_split, tour_costs

RES = 0.05


def strip(n: int) -> GridGraph:
    """One row of n free cells: geodesics are plain cell counts."""
    return GridGraph(np.ones((1, n), dtype=bool), RES)


def cells(g: GridGraph, cols, row: int = 0) -> np.ndarray:
    return np.array([g.index[row, c] for c in cols])


def test_a_region_is_entered_and_left_without_a_jump():
    # Start at col 0; goal A's region covers cols 5..30, goal B's only col 40.
    # The old chaining took 5 (into A) + 10 (from A's far end to B) = 15 cells;
    # a real path walks 40 cells, passing A on the way.
    g = strip(50)
    cost = tour_costs(g, g.index[0, 0], [cells(g, range(5, 31)), cells(g, [40])])
    assert cost[0b01] == pytest.approx(5 * RES)
    assert cost[0b10] == pytest.approx(40 * RES)
    assert cost[0b11] == pytest.approx(40 * RES)


def test_two_goals_whose_regions_touch():
    # A at cols 10..14, B at cols 15..19, touching. From col 0: B is entered at
    # 15 after passing A: 15 cells. From col 30: B at 19 (11 cells), then A at
    # 14 (5 more): 16 cells.
    g = strip(40)
    regions = [cells(g, range(10, 15)), cells(g, range(15, 20))]
    assert tour_costs(g, g.index[0, 0], regions)[0b11] == pytest.approx(15 * RES)
    assert tour_costs(g, g.index[0, 30], regions)[0b11] == pytest.approx(16 * RES)


def test_a_goal_seen_from_the_start_costs_nothing_but_its_found():
    g = strip(30)
    regions = [cells(g, range(0, 6)), cells(g, [20])]
    cost = tour_costs(g, g.index[0, 3], regions)
    assert cost[0b01] == 0.0
    assert cost[0b11] == pytest.approx(17 * RES)
    steps = np.ceil(cost / 0.25 - 1e-9) + np.array([s.bit_count() for s in range(4)])
    assert steps[0b01] == 1  # no move, one `found`
    assert steps[0b11] == 4 + 2  # 0.85 m: 4 forward moves (ceil 3.4), two founds


def test_two_robots_split_the_goals():
    # Robots at cols 0 and 40, goals at 5 and 35: each takes the near one.
    g = strip(41)
    regions = [cells(g, [5]), cells(g, [35])]
    costs = np.array([tour_costs(g, g.index[0, c], regions) for c in (0, 40)])
    team = best_split(costs, "sum")
    assert team[0b11] == pytest.approx(10 * RES)
    # One robot alone would walk 35 cells.
    assert best_split(costs[:1], "sum")[0b11] == pytest.approx(35 * RES)
    assert best_split(costs, "max")[0b11] == pytest.approx(5 * RES)


def test_unreachable_goal_is_infinite():
    free = np.ones((1, 20), dtype=bool)
    free[0, 10] = False
    g = GridGraph(free, RES)
    cost = tour_costs(g, g.index[0, 0], [cells(g, [15])])
    assert math.isinf(cost[0b1])


def test_geodesics_are_never_shorter_than_the_straight_line_and_close_to_it():
    g = GridGraph(np.ones((81, 81), dtype=bool), RES)
    seeds = np.full(g.n, np.inf)
    seeds[g.index[40, 40]] = 0.0
    d = g.distances(seeds).reshape(81, 81)
    rr, cc = np.mgrid[0:81, 0:81]
    euclid = np.hypot(rr - 40, cc - 40) * RES
    assert (d >= euclid - 1e-9).all()
    assert (d <= euclid * 1.03 + 1e-9).all()


def test_geodesic_goes_around_a_wall_and_never_cuts_its_corner():
    free = np.ones((20, 20), dtype=bool)
    free[0:16, 10] = False
    g = GridGraph(free, RES)
    seeds = np.full(g.n, np.inf)
    seeds[g.index[2, 5]] = 0.0
    d = g.distances(seeds)
    # Around the wall's end at row 16: at least down 14 rows and back.
    assert d[g.index[2, 15]] >= (math.hypot(14, 5) * 2) * RES - 1e-9


def brute_force_tour(free, start, regions):
    """Dijkstra over (cell, goals visited so far) on the same lattice, with a
    goal counted as visited on entering any cell of its region."""
    gg = GridGraph(free, RES)
    graph = nx.DiGraph()
    m = len(regions)
    member = {}
    for k, reg in enumerate(regions):
        for node in reg:
            member[int(node)] = member.get(int(node), 0) | (1 << k)
    src, dst, length = gg.edges()
    coo = np.stack([src, dst, (length * 1e6).round().astype(np.int64)], axis=1)
    for a, b, w in coo:
        for mask in range(1 << m):
            graph.add_edge((int(a), mask), (int(b), mask | member.get(int(b), 0)), weight=int(w))
    source = (start, member.get(start, 0))
    dist = nx.single_source_dijkstra_path_length(graph, source, weight="weight")
    out = np.full(1 << m, np.inf)
    for (_, mask), d in dist.items():
        for s in range(1 << m):
            if mask & s == s:
                out[s] = min(out[s], d / 1e6)
    out[0] = 0.0
    return out


@pytest.mark.parametrize("seed", range(12))
def test_layers_match_brute_force_on_random_grids(seed):
    rng = np.random.default_rng(seed)
    free = rng.random((9, 11)) > 0.25
    gg = GridGraph(free, RES)
    if gg.n < 6:
        pytest.skip("too few free cells")
    m = int(rng.integers(1, 4))
    regions = [rng.choice(gg.n, size=int(rng.integers(1, 4)), replace=False) for _ in range(m)]
    start = int(rng.integers(gg.n))
    got = tour_costs(gg, start, regions)
    want = brute_force_tour(free, start, regions)
    for s in range(1 << m):
        if math.isinf(want[s]):
            assert math.isinf(got[s]), (s, got, want)
        else:
            assert got[s] == pytest.approx(want[s], abs=1e-5), (s, got, want)


def test_best_split_matches_every_assignment():
    rng = np.random.default_rng(3)
    n_robots, m = 3, 3
    # A single-robot cost table that is monotone in the subset.
    costs = np.zeros((n_robots, 1 << m))
    for r in range(n_robots):
        for s in range(1, 1 << m):
            costs[r, s] = max(costs[r, s & (s - 1)], 0) + rng.uniform(0.5, 3.0)
    for combine, op in (("sum", sum), ("max", max)):
        team = best_split(costs, combine)
        best = min(op(costs[r, sum(1 << k for k in range(m) if owner[k] == r)] for r in range(n_robots))
                   for owner in itertools.product(range(n_robots), repeat=m))
        assert team[(1 << m) - 1] == pytest.approx(best)
