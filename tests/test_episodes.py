"""Episodes where search matters, over 25 seeds of each house size (50 with
CAMON_FULL_SWEEP=1, the sweep that set these bounds): no goal
instance in any robot's start panorama (checked by rendering it), goals away
from the starts (reported), and the exact L* against the old chained one."""

import math

import numpy as np
import pytest

from camon.protocol import Camera
from sim_server.houses import HOUSE_SIZES, generate_house
from sim_server.oracle import GridGraph
from sim_server.world import TURN_ANGLE, World, WorldConfig
from tests.helpers import on_both_cores, sweep
from tests.helpers.legacy_oracle import LegacyOracle

SEEDS = sweep(25, 50)
ROBOTS, GOALS = 4, 4


def goal_distances(world: World) -> dict[str, float]:
    """Metres from the nearest start to the nearest reach cell of each goal."""
    house = world.house
    spec = house.grid_spec()
    graph = GridGraph(house.reachable(), spec.res)
    seeds = np.full(graph.n, np.inf)
    for r in world.robots.values():
        seeds[graph.cell_of(*spec.to_cell(r.start.x, r.start.y))] = 0.0
    d = graph.distances(seeds)
    out = {}
    for g in world.goals:
        mask = np.zeros(spec.shape, dtype=bool)
        for o in house.objects_of(g):
            mask |= house.reach_region(o)
        out[g] = float(d[graph.index[mask & graph.free]].min())
    return out


@pytest.mark.slow
@pytest.mark.parametrize("size", HOUSE_SIZES)
def test_no_goal_in_any_start_panorama(size):
    parts = on_both_cores(_panoramas, size, seeds=SEEDS)
    far_enough = sum(p[0] for p in parts)
    dists = [d for p in parts for d in p[1]]
    hops = [h for p in parts for h in p[2]]
    print(f"\n{size}: goals from the nearest start {np.min(dists):.1f} / {np.median(dists):.1f} / "
          f"{np.max(dists):.1f} m (min / median / max), rooms away {np.mean(hops):.2f} on average; "
          f"{far_enough} of {len(SEEDS)} episodes have half their goals two or more rooms away")
    assert min(dists) > 0.0
    if size != "small":
        assert far_enough == len(SEEDS)


def _panoramas(size: str, seeds: list[int]) -> tuple[int, list[float], list[int]]:
    far_enough, dists, hops = 0, [], []
    with World(WorldConfig(num_robots=ROBOTS, num_goals=GOALS, house=size)) as world:
        for s in seeds:
            world.reset(s)
            goal_ids = {o.instance for g in world.goals for o in world.house.objects_of(g)}
            for rid, robot in world.robots.items():
                for k in range(12):
                    obs = world.teleport(rid, robot.start.x, robot.start.y, robot.start.yaw + k * TURN_ANGLE)
                    seen = set(np.unique(obs.instance).tolist()) & goal_ids
                    assert not seen, f"{size} seed {s}: robot {rid} sees goal instance(s) {seen} at turn {k}"
                world.teleport(rid, robot.start.x, robot.start.y, robot.start.yaw)
            away = world.plan.goal_rooms_away
            far_enough += sum(1 for g in world.goals if away[g] >= 2) >= (GOALS + 1) // 2
            hops += list(away.values())
            dists += list(goal_distances(world).values())
    return far_enough, dists, hops


@pytest.mark.slow
def test_exact_l_star_is_never_below_the_chained_one_and_zero_only_at_the_start():
    ratios = [r for part in on_both_cores(_l_star_ratios, seeds=SEEDS) for r in part]
    finite = [r for r in ratios if math.isfinite(r)]
    print(f"\nexact L* / chained L* over {len(SEEDS)} medium seeds: min {min(finite):.2f}, "
          f"median {np.median(finite):.2f}, max {max(finite):.2f}; chained L* was 0 on "
          f"{len(ratios) - len(finite)}")


def _l_star_ratios(seeds: list[int]) -> list[float]:
    ratios = []
    with World(WorldConfig(num_robots=3, num_goals=GOALS, house="medium", camera=Camera(width=32, height=24))) as world:
        for s in seeds:
            world.reset(s)
            goals = frozenset(world.goals)
            starts = [(r.start.x, r.start.y) for r in world.robots.values()]
            new = world.oracle.shortest(goals)
            old = LegacyOracle(world.house, starts, world.goals).shortest(goals)
            assert new >= old - 1e-6, (s, new, old)
            at_start = all(min(goal_distances(world).values()) == 0.0 for _ in [0]) and \
                all(d == 0.0 for d in goal_distances(world).values())
            assert new > 0.0 or at_start, s
            ratios.append(new / old if old > 0 else math.inf)
    return ratios


def test_a_house_too_small_for_the_team_says_so():
    from sim_server.episodes import EpisodeSamplingError, sample_episode

    house = generate_house(42)
    with pytest.raises(EpisodeSamplingError, match="fewer robots or goals"):
        sample_episode(house, 40, 8, np.random.default_rng(0))


@pytest.mark.parametrize("size,sizes,goals,seeds", [("medium", (1, 3, 6), 4, range(6)),
                                                    ("large", (2, 4, 8), 8, range(2))])
def test_a_seed_is_one_task_at_every_team_size(size, sizes, goals, seeds):
    # A speed-up paired by seed compares one task: the same house, goals and
    # start room at every size, the smaller team on the larger one's first starts.
    from sim_server.episodes import PLAN_TEAM, sample_episode

    assert max(sizes) <= PLAN_TEAM
    for s in seeds:
        house = generate_house(s, size)
        plans = [sample_episode(house, n, goals, np.random.default_rng([s, 7919])) for n in sizes]
        for n, plan in zip(sizes, plans, strict=True):
            assert len(plan.starts) == n
            assert plan.goals == plans[0].goals, (s, n, plan.goals, plans[0].goals)
            assert plan.starts == plans[-1].starts[:n], (s, n)
        # A team larger than the one plans are drawn for gets a plan of its own.
        other = sample_episode(house, 12, goals, np.random.default_rng([s, 7919]))
        assert len(other.starts) == 12
