"""The simulator as a PettingZoo `ParallelEnv` (one agent per robot) and a
Gymnasium `Env` (one robot, registered as `camon/Nav-v0`).

Both run in process over a `World`, or against a running `camon-sim` over
Zenoh with `remote="tcp/HOST:PORT"`: the same class, the same observations.
In remote mode the environment is every robot of the episode (it holds their
liveliness tokens and sends their actions), the simulator runs lockstep, and
the episode's images come packed as on any robot's link.

    from sim_server.env import CamonParallelEnv
    env = CamonParallelEnv(num_robots=3, num_goals=3, max_steps=200)
    obs, infos = env.reset(seed=7)
    obs, rewards, terminations, truncations, infos = env.step({a: 0 for a in env.agents})

Per agent, an observation is a dict: `rgb` (uint8 HxWx3), `depth` (float32
metres, 0 for no return, in millimetre steps as on the wire), `semantic`
(category ids), `instance` (object instance ids) and `pose` (x, y, yaw). The
actions are `ACTIONS` by index: forward, left, right, found, noop. A robot's
reward is 1 for each goal it finds, else 0. Every agent terminates when the
team has found every goal, and is truncated when its step budget is spent;
an agent that is done leaves `agents` and does not come back in the episode.
"""

from __future__ import annotations

import asyncio
import contextlib
from dataclasses import dataclass

import numpy as np
from gymnasium import Env, spaces
from gymnasium.envs.registration import register, registry
from pettingzoo import ParallelEnv

from camon.protocol import Camera
from camon.protocol.sim import depth_to_mm, mm_to_depth
from sim_server.world import ACTIONS, World, WorldConfig

ENV_ID = "camon/Nav-v0"
POSE_LIMIT_M = 1000.0  # far outside any house: the pose space is bounded, as checkers want


@dataclass
class _Sensed:
    """One robot after a step, from either backend."""

    rgb: np.ndarray
    depth: np.ndarray
    semantic: np.ndarray
    instance: np.ndarray
    pose: tuple[float, float, float]
    step: int
    collided: bool
    found: str | None  # the goal this robot found this step
    done: bool  # its budget spent, or the episode over


def _in_mm(depth: np.ndarray) -> np.ndarray:
    # The wire carries millimetres: in process too, so both modes agree.
    return mm_to_depth(depth_to_mm(depth))


class _Local:
    def __init__(self, config: WorldConfig):
        self.world = World(config)
        self.goals: list[str] = []

    def _sensed(self, o, found: str | None = None) -> _Sensed:
        return _Sensed(o.rgb, _in_mm(o.depth), o.semantic.astype(np.uint8), o.instance.astype(np.uint16),
                       (o.pose.x, o.pose.y, o.pose.yaw), o.step, o.collided, found, o.done)

    def reset(self, seed: int) -> dict[int, _Sensed]:
        obs = self.world.reset(seed)
        self.goals = list(self.world.goals)
        return {rid: self._sensed(o) for rid, o in obs.items()}

    def step(self, actions: dict[int, str]) -> dict[int, _Sensed]:
        result = self.world.step(actions)
        found = {ev.robot: ev.found_category for ev in result.events if ev.found_category}
        return {rid: self._sensed(o, found.get(rid)) for rid, o in result.observations.items()}

    def close(self) -> None:
        self.world.close()


class _Remote:
    """A running camon-sim over Zenoh, driven from a private event loop:
    each call runs the loop until its answer is in."""

    def __init__(self, endpoint: str, team: str, config: WorldConfig, token: str, timeout_s: float):
        from camon.bus.zconf import make_config, open_session

        self.config, self.token, self.timeout_s = config, token, timeout_s
        self.goals: list[str] = []
        self._loop = asyncio.new_event_loop()
        self._stack = contextlib.ExitStack()
        try:
            session = self._stack.enter_context(open_session(make_config("client", connect=[endpoint]),
                                                             wait_s=timeout_s))
            self._run(self._open(session, team))
        except BaseException:
            self.close()
            raise

    def _run(self, coro):
        return self._loop.run_until_complete(asyncio.wait_for(coro, self.timeout_s))

    async def _open(self, session, team: str) -> None:
        from camon.bus import ZenohBus
        from camon.bus.simclient import SimClient
        from camon.protocol import TeamKeys

        self.bus = ZenohBus(session, f"camon/{team}")
        self.sim = SimClient(self.bus)
        await self.sim.wait_for_sim(self.timeout_s)
        n = self.config.num_robots
        self._tokens = [self.bus.token(TeamKeys.alive_agent(r)) for r in range(n)]
        self._obs = {r: self.bus.subscribe(TeamKeys.obs(r), "obs") for r in range(n)}
        self.episode = 0
        self.found: set[str] = set()

    async def _next(self, robot: int, step: int):
        """Robot's observation of this episode at `step` or later (the
        simulator may send one twice); None when its link stays silent."""
        from camon.protocol import Observation, decode

        while True:
            s = await self._obs[robot].get(self.timeout_s)
            if s is None:
                return None
            o = decode(s.payload, Observation)
            if o.episode == self.episode and o.step >= step:
                return o

    def _sensed(self, o) -> _Sensed:
        rgb, depth, sem, inst = o.arrays()
        return _Sensed(rgb, depth, sem, inst, (o.x, o.y, o.yaw), o.step, o.collided,
                       o.found_category if o.found else None, o.done)

    def reset(self, seed: int) -> dict[int, _Sensed]:
        return self._run(self._reset(seed))

    async def _reset(self, seed: int) -> dict[int, _Sensed]:
        c, n = self.config, self.config.num_robots
        for _attempt in range(3):
            # Not in turns: this one client sends every robot's action at once.
            info = await self.sim.reset(seed, n, c.num_goals, c.max_steps, clock="lockstep", house=c.house,
                                        token=self.token, turns=False)
            if info.camera is not None and (info.camera.width, info.camera.height) != (c.camera.width,
                                                                                        c.camera.height):
                raise ValueError(f"camon-sim renders {info.camera.width}x{info.camera.height}: make the "
                                 f"environment with width={info.camera.width}, height={info.camera.height}")
            self.episode, self.goals, self.found = info.episode, list(info.goals), set()
            # The simulator publishes the first observations to the robots
            # it sees: all of them, or their tokens had not reached it yet.
            first = await asyncio.gather(*(self._next(r, 0) for r in range(n)))
            if all(o is not None for o in first):
                return {r: self._sensed(o) for r, o in enumerate(first)}
            await asyncio.sleep(0.2)
        raise TimeoutError(f"camon-sim sent no first observation for some of the {n} robots")

    def step(self, actions: dict[int, tuple[int, str]]) -> dict[int, _Sensed]:
        return self._run(self._step(actions))

    async def _step(self, actions: dict[int, tuple[int, str]]) -> dict[int, _Sensed]:
        from camon.protocol import Action, TeamKeys, encode

        for rid, (step, action) in actions.items():
            self.bus.put(TeamKeys.act(rid), encode(Action(episode=self.episode, robot=rid, step=step,
                                                          action=action)), "act")  # type: ignore[arg-type]
        got = await asyncio.gather(*(self._next(rid, step + 1) for rid, (step, _) in actions.items()))
        out = {}
        for rid, o in zip(actions, got, strict=True):
            if o is None:
                raise TimeoutError(f"no observation for robot {rid} within {self.timeout_s:g} s")
            out[rid] = self._sensed(o)
        return out

    def close(self) -> None:
        bus = getattr(self, "bus", None)
        if bus is not None:
            bus.close()
        self._stack.close()
        self._loop.close()


class CamonParallelEnv(ParallelEnv):
    """A team of robots searching a house for its goals (see the module)."""

    metadata = {"name": "camon_nav_v0", "render_modes": [], "is_parallelizable": True}

    def __init__(self, num_robots: int = 3, num_goals: int = 3, max_steps: int = 500, house: str = "small",
                 width: int = 320, height: int = 240, remote: str | None = None, team: str = "default",
                 token: str = "", timeout_s: float = 30.0):
        self.config = WorldConfig(num_robots=num_robots, num_goals=num_goals, max_steps=max_steps, house=house,
                                  camera=Camera(width=width, height=height))
        self.remote = remote
        self._backend = _Remote(remote, team, self.config, token, timeout_s) if remote else _Local(self.config)
        self.possible_agents = [f"robot_{i}" for i in range(num_robots)]
        self._spaces()
        self.agents: list[str] = []
        self._rng = np.random.default_rng()
        self._steps: dict[str, int] = {}
        self.goals: list[str] = []
        self.found: set[str] = set()

    def observation_space(self, agent: str) -> spaces.Dict:
        return self._obs_spaces[agent]

    def action_space(self, agent: str) -> spaces.Discrete:
        return self._act_spaces[agent]

    def _spaces(self) -> None:
        """One space object per agent, the same on every call (PettingZoo's rule)."""
        cam = self.config.camera
        h, w = cam.height, cam.width
        self._obs_spaces = {a: spaces.Dict({
            "rgb": spaces.Box(0, 255, (h, w, 3), np.uint8),
            "depth": spaces.Box(0.0, float(cam.depth_max), (h, w), np.float32),
            "semantic": spaces.Box(0, 255, (h, w), np.uint8),
            "instance": spaces.Box(0, 65535, (h, w), np.uint16),
            "pose": spaces.Box(np.array([-POSE_LIMIT_M, -POSE_LIMIT_M, -4.0], np.float32),
                               np.array([POSE_LIMIT_M, POSE_LIMIT_M, 4.0], np.float32), dtype=np.float32),
        }) for a in self.possible_agents}
        self._act_spaces = {a: spaces.Discrete(len(ACTIONS)) for a in self.possible_agents}

    @staticmethod
    def _obs(s: _Sensed) -> dict[str, np.ndarray]:
        return {"rgb": s.rgb, "depth": s.depth, "semantic": s.semantic, "instance": s.instance,
                "pose": np.array(s.pose, np.float32)}

    @staticmethod
    def _info(s: _Sensed) -> dict:
        return {"step": s.step, "collided": bool(s.collided), "found": s.found}

    def reset(self, seed: int | None = None, options: dict | None = None):
        if seed is not None:
            self._rng = np.random.default_rng(seed)
            episode_seed = seed
        else:
            episode_seed = int(self._rng.integers(0, 2**31 - 1))
        sensed = self._backend.reset(episode_seed)
        self.goals, self.found = list(self._backend.goals), set()
        self.agents = list(self.possible_agents)
        self._steps = {a: sensed[i].step for i, a in enumerate(self.agents)}
        return ({a: self._obs(sensed[i]) for i, a in enumerate(self.agents)},
                {a: self._info(sensed[i]) for i, a in enumerate(self.agents)})

    def step(self, actions: dict):
        if not self.agents:
            raise RuntimeError("the episode is over: reset() first")
        unknown = set(actions) - set(self.agents)
        if unknown:
            raise ValueError(f"actions for agents not in the episode: {sorted(unknown)}")
        moves = {}
        for a in self.agents:
            act = actions.get(a, ACTIONS.index("noop"))
            if not self.action_space(a).contains(np.int64(act)):
                raise ValueError(f"{a}: action {act!r} is not in Discrete({len(ACTIONS)})")
            moves[int(a.rsplit("_", 1)[1])] = ACTIONS[int(act)]
        if self.remote:
            sensed = self._backend.step({rid: (self._steps[f"robot_{rid}"], m)  # type: ignore[misc, arg-type]
                                         for rid, m in moves.items()})
        else:
            sensed = self._backend.step(moves)  # type: ignore[arg-type]  # the local world takes actions alone
        rewards, obs, infos = {}, {}, {}
        for rid, s in sensed.items():
            a = f"robot_{rid}"
            obs[a], infos[a] = self._obs(s), self._info(s)
            self._steps[a] = s.step
            new = s.found is not None and s.found in self.goals and s.found not in self.found
            rewards[a] = 1.0 if new else 0.0
            if new:
                self.found.add(s.found)
        everything_found = all(g in self.found for g in self.goals)
        terminations = {a: everything_found for a in obs}
        truncations = {a: (not everything_found) and sensed[int(a.rsplit("_", 1)[1])].done for a in obs}
        self.agents = [a for a in self.agents if not (terminations[a] or truncations[a])]
        return obs, rewards, terminations, truncations, infos

    def render(self) -> None:
        return None

    def close(self) -> None:
        backend, self._backend = getattr(self, "_backend", None), None
        if backend is not None:
            backend.close()


class NavEnv(Env):
    """One robot searching a house (`camon/Nav-v0`): the parallel env with a
    team of one, in Gymnasium's API."""

    metadata = {"render_modes": []}

    def __init__(self, num_goals: int = 3, max_steps: int = 500, house: str = "small", width: int = 320,
                 height: int = 240, remote: str | None = None, team: str = "default", token: str = "",
                 timeout_s: float = 30.0):
        self._env = CamonParallelEnv(1, num_goals, max_steps, house, width, height, remote, team, token, timeout_s)
        self.observation_space = self._env.observation_space("robot_0")
        self.action_space = self._env.action_space("robot_0")

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        episode_seed = seed if seed is not None else int(self.np_random.integers(0, 2**31 - 1))
        obs, infos = self._env.reset(seed=episode_seed)
        return obs["robot_0"], infos["robot_0"]

    def step(self, action):
        obs, rewards, terms, truncs, infos = self._env.step({"robot_0": action})
        return obs["robot_0"], rewards["robot_0"], terms["robot_0"], truncs["robot_0"], infos["robot_0"]

    def close(self) -> None:
        self._env.close()
        super().close()


def register_envs() -> None:
    if ENV_ID not in registry:
        register(id=ENV_ID, entry_point="sim_server.env:NavEnv", max_episode_steps=None)


register_envs()
