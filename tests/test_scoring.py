"""Metrics against episodes computed by hand."""

import pytest

from sim_server.scoring import METRICS, EpisodeScorer, StepEvent


class TableOracle:
    """L* given by hand for each goal subset."""

    def __init__(self, table, t_table=None):
        self.table = {frozenset(k): v for k, v in table.items()}
        self.t_table = {frozenset(k): v for k, v in (t_table or {}).items()}

    def shortest(self, goals):
        return self.table[frozenset(goals)]

    def makespan_bound(self, goals):
        return self.t_table.get(frozenset(goals), 1.0)


def scorer(table, goals=("bed", "sofa"), robots=2, t_table=None):
    return EpisodeScorer(list(goals), TableOracle(table, t_table), robots)


def fwd(robot, step, collided=False):
    return StepEvent(robot, "forward", step, distance=0.0 if collided else 0.25, collided=collided)


def test_all_metrics_registered():
    assert {"found", "success", "progress", "path_length", "spl", "ppl", "ppl_multion", "makespan", "time_spl",
            "l_star", "t_star", "collisions", "failed_found", "steps"} <= set(METRICS)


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




def test_time_measures_and_multion_ppl_by_hand():
    # Two robots in lockstep. Round 1-4: both walk (1 m each); round 5 robot 0
    # finds bed; rounds 6-8 robot 1 walks 0.75 m more; round 9 it finds sofa;
    # rounds 10-12 robot 0 walks 0.75 m after the last find (realtime leftovers).
    # L* = 2.5 m, T* = 6 steps.
    s = scorer({("bed", "sofa"): 2.5, ("bed",): 1.0, ("sofa",): 1.5}, t_table={("bed", "sofa"): 6.0})
    for rnd in range(1, 5):
        s.update(fwd(0, rnd))
        s.update(fwd(1, rnd))
    s.update(StepEvent(0, "found", 5, found_category="bed"))
    s.update(StepEvent(1, "noop", 5))
    for rnd in range(6, 9):
        s.update(fwd(1, rnd))
    s.update(StepEvent(1, "found", 9, found_category="sofa"))
    for rnd in range(10, 13):
        s.update(fwd(0, rnd))
    m = s.summary()
    assert m["path_length"] == pytest.approx(3.5)
    assert m["makespan"] == 9.0
    assert m["time_spl"] == pytest.approx(6.0 / 9.0)
    assert m["spl"] == pytest.approx(2.5 / 3.5)
    assert m["ppl"] == pytest.approx(2.5 / 3.5)
    # MultiON's PPL stops the path at round 9: 2.75 m.
    assert m["ppl_multion"] == pytest.approx(2.5 / 2.75)
    assert m["l_star"] == 2.5 and m["t_star"] == 6.0


def test_makespan_of_a_failed_episode_is_its_length_and_time_spl_zero():
    s = scorer({("bed", "sofa"): 2.5, ("bed",): 1.0}, t_table={("bed", "sofa"): 6.0})
    for rnd in range(1, 8):
        s.update(fwd(0, rnd))
    s.update(StepEvent(0, "found", 8, found_category="bed"))
    s.update(StepEvent(1, "noop", 20))
    m = s.summary()
    assert m["makespan"] == 20.0 and m["time_spl"] == 0.0
    # PPL to the last find: 1.75 m walked before round 8, L*({bed}) = 1 m.
    assert m["ppl_multion"] == pytest.approx(0.5 * 1.0 / 1.75)


def test_faster_than_the_bound_is_capped_at_one():
    s = scorer({("bed",): 0.0}, goals=("bed",), robots=1, t_table={("bed",): 3.0})
    s.update(StepEvent(0, "found", 1, found_category="bed"))
    m = s.summary()
    assert m["time_spl"] == 1.0 and m["makespan"] == 1.0 and m["spl"] == 1.0
