"""Metrics against episodes computed by hand, and the oracle L* against brute force."""

import itertools
import math

import numpy as np
import pytest

from sim_server.scoring import METRICS, EpisodeScorer, StepEvent, best_team_plan, geodesic_from


class TableOracle:
    """L* given by hand for each goal subset."""

    def __init__(self, table):
        self.table = {frozenset(k): v for k, v in table.items()}

    def shortest(self, goals):
        return self.table[frozenset(goals)]


def scorer(table, goals=("bed", "sofa"), robots=2):
    return EpisodeScorer(list(goals), TableOracle(table), robots)


def fwd(robot, step, collided=False):
    return StepEvent(robot, "forward", step, distance=0.0 if collided else 0.25, collided=collided)


def test_all_metrics_registered():
    assert {"found", "success", "progress", "path_length", "spl", "ppl", "collisions", "failed_found",
            "steps"} <= set(METRICS)


def test_success_episode():
    # Robot 0 walks 8 x 0.25 = 2 m, finds bed; robot 1 walks 4 m with one bump, finds sofa.
    # L* = 5 m, L = 6 m: SPL = 5/6, PPL = 1 * 5/6.
    s = scorer({("bed", "sofa"): 5.0, ("bed",): 2.0, ("sofa",): 3.0})
    for i in range(1, 9):
        s.update(fwd(0, i))
    s.update(StepEvent(0, "found", 9, found_category="bed"))
    for i in range(1, 17):
        s.update(fwd(1, i))
    s.update(fwd(1, 17, collided=True))
    s.update(StepEvent(1, "found", 18, found_category="sofa"))
    m = s.summary()
    assert m["success"] == 1.0 and m["progress"] == 1.0
    assert m["path_length"] == pytest.approx(6.0)
    assert m["spl"] == pytest.approx(5.0 / 6.0)
    assert m["ppl"] == pytest.approx(5.0 / 6.0)
    assert m["collisions"] == 1 and m["failed_found"] == 0
    assert sorted(m["found"]) == ["bed", "sofa"]


def test_partial_episode_with_failed_found():
    # Only bed found after 3 m, with one wrong `found`: success 0, SPL 0,
    # progress 1/2, PPL = 1/2 * L*({bed}) / max(L*, L) = 0.5 * 2/3.
    s = scorer({("bed", "sofa"): 5.0, ("bed",): 2.0, ("sofa",): 3.0})
    for i in range(1, 13):
        s.update(fwd(0, i))
    s.update(StepEvent(1, "found", 1, found_failed=True))
    s.update(StepEvent(0, "found", 13, found_category="bed"))
    m = s.summary()
    assert m["success"] == 0.0 and m["spl"] == 0.0
    assert m["progress"] == 0.5
    assert m["ppl"] == pytest.approx(0.5 * 2.0 / 3.0)
    assert m["failed_found"] == 1


def test_shorter_than_oracle_is_capped_at_one():
    # Found without moving (L = 0 < L*): the ratio is L*/max(L*, L) = 1.
    s = scorer({("bed",): 1.5}, goals=("bed",), robots=1)
    s.update(StepEvent(0, "found", 1, found_category="bed"))
    assert s.value("spl") == 1.0 and s.value("ppl") == 1.0


def test_nothing_found():
    s = scorer({("bed", "sofa"): 5.0})
    s.update(fwd(0, 1))
    m = s.summary()
    assert m["progress"] == 0.0 and m["ppl"] == 0.0 and m["spl"] == 0.0 and m["path_length"] == 0.25


def test_finding_twice_counts_once():
    s = scorer({("bed", "sofa"): 5.0, ("bed",): 2.0})
    s.update(StepEvent(0, "found", 1, found_category="bed"))
    s.update(StepEvent(1, "found", 1, found_category="bed"))
    assert s.value("progress") == 0.5


def brute_force(start, inst, cat, goals):
    """Every assignment of one instance per goal, every split among robots, every order."""
    n_robots = start.shape[0]
    choices = [[i for i, c in enumerate(cat) if c == g] for g in goals]
    best = math.inf
    for pick in itertools.product(*choices):
        for owner in itertools.product(range(n_robots), repeat=len(goals)):
            total = 0.0
            for r in range(n_robots):
                mine = [pick[k] for k in range(len(goals)) if owner[k] == r]
                if not mine:
                    continue
                total += min(
                    start[r, order[0]] + sum(inst[a, b] for a, b in itertools.pairwise(order))
                    for order in itertools.permutations(mine)
                )
            best = min(best, total)
    return best


@pytest.mark.parametrize("seed", range(25))
def test_best_team_plan_matches_brute_force(seed):
    rng = np.random.default_rng(seed)
    n_robots, n_inst, m = int(rng.integers(1, 4)), int(rng.integers(3, 7)), int(rng.integers(1, 4))
    pts = rng.uniform(0, 10, (n_inst, 2))
    starts = rng.uniform(0, 10, (n_robots, 2))
    inst = np.linalg.norm(pts[:, None] - pts[None], axis=2)
    start = np.linalg.norm(starts[:, None] - pts[None], axis=2)
    cat = [int(rng.integers(0, m)) for _ in range(n_inst)]
    goals = sorted(set(cat))
    assert best_team_plan(start, inst, cat, goals) == pytest.approx(brute_force(start, inst, cat, goals))


def test_best_team_plan_by_hand():
    # Two robots at 0 and 10 on a line, goals at 1 and 9: each takes the near one, L* = 2.
    start = np.array([[1.0, 9.0], [9.0, 1.0]])
    inst = np.array([[0.0, 8.0], [8.0, 0.0]])
    assert best_team_plan(start, inst, [0, 1], [0, 1]) == pytest.approx(2.0)
    # One robot must do both: 1 + 8 = 9.
    assert best_team_plan(start[:1], inst, [0, 1], [0, 1]) == pytest.approx(9.0)


def test_geodesic_goes_around_a_wall():
    # A 1 m x 1 m room at 5 cm with a wall from the top down to 0.8 m in the
    # middle: from the left to the right of the wall the path bends under it.
    free = np.ones((20, 20), bool)
    free[0:16, 10] = False
    src = np.zeros_like(free)
    src[2, 5] = True
    d = geodesic_from(free, src, 0.05)
    straight = 0.05 * 10
    assert d[2, 15] > straight + 0.5  # must go around (down to row 16 and back)
    assert d[2, 5] == 0.0
    assert d[2, 8] == pytest.approx(0.15, abs=0.01)
    assert np.isinf(d[5, 10])  # inside the wall
