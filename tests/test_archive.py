"""camon.tools.archive on a hand-made archive: the keys, a failed episode
left out, the pairing by seed and a paired difference computed by hand."""

import json
import tarfile

from camon.tools.archive import (
    collision_ratio,
    episodes,
    interval,
    large_lines,
    message_ratio,
    series,
    size_summary,
    speedup_lines,
    step_totals,
)


def _episode(d, org, n, seed, makespan):
    (d / f"{org}-{n}r-seed{seed}.json").write_text(json.dumps({"metrics": {"makespan": makespan}}))


def test_an_archive_read_and_paired(tmp_path):
    src = tmp_path / "episodes"
    src.mkdir()
    for seed, a, b in ((1, 100.0, 200.0), (2, 150.0, 250.0), (3, 120.0, 220.0)):
        _episode(src, "camon", 3, seed, a)
        _episode(src, "camon", 1, seed, b)
    _episode(src, "camon", 6, 9, 80.0)
    (src / "camon-1r-seed4.json").write_text(json.dumps({"error": "crashed", "seed": 4}))  # a failed episode
    arch = tmp_path / "medium.tar.xz"
    with tarfile.open(arch, "w:xz") as t:
        t.add(src, arcname="episodes")
    eps = episodes(arch)
    assert sorted(eps) == [("camon", 1, 1), ("camon", 1, 2), ("camon", 1, 3), ("camon", 3, 1), ("camon", 3, 2),
                           ("camon", 3, 3), ("camon", 6, 9)]
    m3, m1 = series(eps, "camon", 3, "makespan"), series(eps, "camon", 1, "makespan")
    assert m1 == {1: 200.0, 2: 250.0, 3: 220.0}
    # 3 robots minus half of one robot, seed by seed: -0, +25, +10 -> mean +11.6667.
    assert interval(m3, m1, 0.5).startswith("+11.6667 [")
    assert interval(m3, m1, 0.5).endswith("(n 3)")
    assert interval(m3, series(eps, "camon", 6, "makespan")) == "no pairs"  # no seed in common
    # Speed-up 3/1: mean 223.33 / mean 123.33 = 1.8108; the 6-robot run shares no seed.
    lines = speedup_lines(eps, "camon")
    assert lines[0].startswith("  speed-up 3/1: 1.8108 [") and lines[0].endswith("(n 3)")
    assert lines[1].startswith("  makespan(3) - 0.55 makespan(1): ") and len(lines) == 3
    assert lines[2] == "  makespan(6) - 0.8 makespan(3): no pairs"
    assert episodes(tmp_path / "not-run.tar.xz") == {}


def test_step_totals_pool_one_organization_at_one_size():
    def ep(steps: dict, coll: float, mates: float) -> dict:
        return {"steps_by_cause": steps, "metrics": {"collisions": coll, "teammate_collisions": mates}}

    eps = {("camon", 3, 1): ep({"path": 100, "turn": 50}, 2.0, 0.0),
           ("camon", 3, 2): ep({"path": 40, "yield": 10}, 1.0, 1.0),
           ("camon", 6, 1): ep({"path": 999}, 9.0, 9.0),
           ("broadcast", 3, 1): ep({"path": 999}, 9.0, 9.0)}
    rs, steps, coll, mates = step_totals(eps, "camon", 3)
    assert len(rs) == 2 and steps == 200 and coll == 3.0 and mates == 1.0  # 150 + 50 steps, 2 + 1 collisions
    assert step_totals(eps, "independent", 3) == ([], 0, 0, 0)


def test_a_size_summary_on_two_hand_made_episodes():
    def ep(steps: dict, coll: float, mates: float, makespan: float, success: float, t_star: float) -> dict:
        return {"steps_by_cause": steps, "metrics": {"collisions": coll, "teammate_collisions": mates,
                                                     "makespan": makespan, "success": success, "t_star": t_star}}

    eps = {("camon", 3, 1): ep({"path": 100, "turn": 50}, 2.0, 0.0, 150.0, 1.0, 40.0),
           ("camon", 3, 2): ep({"path": 40, "yield": 10}, 1.0, 1.0, 500.0, 0.0, 60.0)}
    line, rate = size_summary(eps, "camon", 3)
    # 3 collisions in 200 robot-steps; makespan (150 + 500) / 2; 1 teammate collision in 200 steps.
    assert rate == 0.015
    assert line == ("  camon 3 robots: 2 episodes, makespan 325.0, success 0.500, T* 50.0, collisions per"
                    " robot-step 0.01500 (3 in 200 robot-steps), teammate collisions per 1000 robot-steps 5.000")
    assert size_summary(eps, "camon", 6) is None


def test_the_collision_ratio_pools_the_seeds_both_sizes_ran():
    def ep(steps: int, coll: float) -> dict:
        return {"steps_by_cause": {"path": steps}, "metrics": {"collisions": coll}}

    # 3 robots: 2 + 2 collisions in 400 + 400 steps (0.005); 6 robots: 6 + 6 in
    # 600 + 600 (0.01): twice as many per robot-step, on every resample too.
    eps = {("camon", 3, 1): ep(400, 2.0), ("camon", 3, 2): ep(400, 2.0),
           ("camon", 6, 1): ep(600, 6.0), ("camon", 6, 2): ep(600, 6.0),
           ("camon", 6, 3): ep(600, 60.0),  # no 3-robot episode on seed 3: left out
           ("broadcast", 3, 1): ep(1, 1.0)}
    ratio, lo, hi, n = collision_ratio(eps, "camon", 3, 6)
    assert n == 2 and abs(ratio - 2.0) < 1e-9 and abs(lo - 2.0) < 1e-9 and abs(hi - 2.0) < 1e-9
    eps[("camon", 3, 2)] = ep(400, 0.0)  # now 2 in 800 at 3 robots: 0.0025, ratio 4
    ratio, lo, hi, _ = collision_ratio(eps, "camon", 3, 6)
    assert abs(ratio - 4.0) < 1e-9 and lo <= 4.0 <= hi


def test_the_message_ratio_on_the_seeds_both_ran():
    def ep(messages: int) -> dict:
        return {"metrics": {"makespan": 100.0}, "comm": {"messages": messages}}

    eps = {("camon", 6, 1): ep(20), ("camon", 6, 2): ep(40), ("broadcast", 6, 1): ep(100),
           ("broadcast", 6, 2): ep(140), ("camon", 6, 3): ep(999)}  # seed 3: camon only, left out
    # (20 + 40) / 2 = 30 against (100 + 140) / 2 = 120: 0.25.
    assert message_ratio(eps) == "  6 robots, coordination messages camon / broadcast: 30.00 / 120.00 (0.250, bar 0.25)"
    assert message_ratio(eps, 3) is None


def test_the_large_house_lines_on_hand_made_episodes():
    def ep(makespan: float, success: float = 1.0) -> dict:
        return {"metrics": {"makespan": makespan, "success": success}}

    eps = {("camon", 2, 1): ep(600.0), ("camon", 2, 2): ep(1500.0, 0.0), ("camon", 8, 1): ep(280.0),
           ("camon", 8, 2): ep(700.0)}
    lines = large_lines(eps)
    assert lines[0] == "  two robots succeed in 1 of 2 (bar: at least half)"
    # 8 against half of 2, seed by seed: 280 - 300 = -20 and 700 - 750 = -50, mean -35.
    assert "makespan(8) - 0.5 makespan(2): -35.0000" in lines[1] and "(n 2)" in lines[1]
    assert len(lines) == 2  # no 4-robot runs: no step from 2 to 4 or from 4 to 8
    assert large_lines({}) == []
