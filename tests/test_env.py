"""The simulator as PettingZoo and Gymnasium environments, checked with those
projects' own checkers, in process and against real camon-sim processes."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from pettingzoo.test import parallel_api_test, parallel_seed_test
from pettingzoo.utils.env import ParallelEnv

from sim_server.env import ENV_ID, CamonParallelEnv, NavEnv
from sim_server.world import ACTIONS
from tests.conftest import py

SMALL = {"num_goals": 2, "max_steps": 25, "width": 64, "height": 48}


def _sim(procs, name: str, endpoint: str) -> None:
    procs.spawn(name, py("-m", "sim_server.cli", "--mode", "router", "--listen", endpoint, "--team", "envs",
                         "--width", "64", "--height", "48", "--log-level", "warning"))


def test_parallel_env_passes_pettingzoo_checks_in_process():
    env = CamonParallelEnv(num_robots=2, **SMALL)
    assert isinstance(env, ParallelEnv)
    parallel_api_test(env, num_cycles=100)
    env.close()
    parallel_seed_test(lambda: CamonParallelEnv(num_robots=2, **SMALL), num_cycles=30)


def test_nav_env_passes_gymnasium_check_env_in_process():
    env = gym.make(ENV_ID, **SMALL)
    check_env(env.unwrapped)
    env.close()


def test_episode_semantics_in_process():
    env = CamonParallelEnv(num_robots=3, num_goals=2, max_steps=6, width=64, height=48)
    obs, infos = env.reset(seed=5)
    assert env.agents == env.possible_agents == ["robot_0", "robot_1", "robot_2"]
    for a in env.agents:
        assert env.observation_space(a).contains(obs[a]) and infos[a]["step"] == 0
    with pytest.raises(ValueError, match="not in Discrete"):
        env.step({"robot_0": 9})
    with pytest.raises(ValueError, match="not in the episode"):
        env.step({"robot_7": 0})
    steps = 0
    while env.agents:
        obs, rewards, terms, truncs, infos = env.step({a: ACTIONS.index("left") for a in env.agents})
        steps += 1
        assert set(obs) == set(rewards) == set(terms) == set(truncs) == set(infos)
        assert all(r == 0.0 for r in rewards.values())  # turning in place finds nothing
    # The budget ends everyone's episode together, as truncation, and nobody comes back.
    assert steps == 6 and all(truncs.values()) and not any(terms.values())
    with pytest.raises(RuntimeError, match="reset"):
        env.step({})
    env.close()


@pytest.mark.slow
def test_environments_pass_the_checkers_against_real_camon_sim_processes(procs, endpoint):
    from camon.bus.zconf import free_port

    second = f"tcp/127.0.0.1:{free_port()}"
    _sim(procs, "sim-a", endpoint)
    _sim(procs, "sim-b", second)
    env = CamonParallelEnv(num_robots=2, remote=endpoint, team="envs", **SMALL)
    parallel_api_test(env, num_cycles=100)
    env.close()
    # The seed test steps two environments side by side: one simulator each.
    free = [endpoint, second]
    parallel_seed_test(lambda: CamonParallelEnv(num_robots=2, remote=free.pop(0), team="envs", **SMALL),
                       num_cycles=30)
    nav = gym.make(ENV_ID, remote=endpoint, team="envs", **SMALL)
    assert isinstance(nav.unwrapped, NavEnv)
    check_env(nav.unwrapped)
    nav.close()


@pytest.mark.slow
def test_remote_and_in_process_give_the_same_episode(procs, endpoint):
    _sim(procs, "sim", endpoint)
    local = CamonParallelEnv(num_robots=2, **SMALL)
    remote = CamonParallelEnv(num_robots=2, remote=endpoint, team="envs", **SMALL)
    rng = np.random.default_rng(0)
    a = local.reset(seed=11)
    b = remote.reset(seed=11)
    for _ in range(12):
        for x, y in zip(a, b, strict=True):
            assert x.keys() == y.keys()
            for agent in x:
                if isinstance(x[agent], dict):
                    for k in x[agent]:
                        assert np.array_equal(x[agent][k], y[agent][k]), (agent, k)
                else:
                    assert x[agent] == y[agent], agent
        if not local.agents:
            break
        actions = {ag: int(rng.integers(0, 3)) for ag in local.agents}
        a = local.step(actions)
        b = remote.step(actions)
    local.close()
    remote.close()


def test_a_remote_env_with_no_simulator_says_so():
    from camon.bus.zconf import ConfigError

    with pytest.raises(ConfigError, match="cannot open a Zenoh session"):
        CamonParallelEnv(num_robots=1, remote="tcp/127.0.0.1:9", timeout_s=2.0, **SMALL)
