"""The same robots and the same simulator server on the in-process bus: one
asyncio loop, no Zenoh, nothing changed in either. What the distributed
runtime does over Zenoh (tests/test_runtime_*.py) it does here too, so the
process code is not a second implementation of the team."""

import asyncio

from agent_process.camon_policy import CamonPolicy
from agent_process.config import RobotConfig
from agent_process.robot import RobotLoop
from camon.bus import LocalBus
from camon.protocol import Camera, EpisodeRequest, Score, TeamKeys, decode
from sim_server.server import SimServer
from sim_server.world import WorldConfig


async def _episode(agents: int, steps: int, organization: str) -> tuple[Score, list[RobotLoop]]:
    net = LocalBus.Net()
    sim = SimServer(LocalBus(net), "t", WorldConfig(num_robots=agents, camera=Camera(width=160, height=120)),
                    frame_hz=0)
    sim.start()
    scores = LocalBus(net).subscribe(TeamKeys.SCORE, "score")
    stop = asyncio.Event()
    loops = []
    for rid in range(agents):
        bus = LocalBus(net)
        loop = RobotLoop(bus, rid, None, wait_s=10, obs_timeout_s=30)
        loop.policy = CamonPolicy(bus, RobotConfig(id=rid, organization=organization))
        loops.append(loop)
    tasks = [asyncio.create_task(sim.run(stop))] + [asyncio.create_task(lp.run(stop)) for lp in loops]
    await asyncio.sleep(0.05)  # the robots' tokens are there before the reset, as with camon run
    sim.reset(EpisodeRequest(op="reset", seed=3, agents=agents, goals=3, max_steps=steps, house="small"))
    last = None
    try:
        async with asyncio.timeout(300):
            while last is None or not last.done:
                sample = await scores.get(1.0)
                if sample is not None:
                    last = decode(sample.payload, Score)
            rcs = await asyncio.gather(*tasks[1:])
    finally:
        stop.set()
        await asyncio.gather(tasks[0], return_exceptions=True)
        sim.close()
    assert rcs == [0] * agents
    return last, loops


def test_a_camon_team_and_the_simulator_on_one_loop():
    final, loops = asyncio.run(_episode(3, 60, "camon"))
    assert final.done and final.round == 60
    assert [r.steps for r in final.robots] == [60, 60, 60]
    # The team consulted and the lead moved, as over Zenoh, with no fallback.
    reports = [lp.policy.report for lp in loops]
    assert sum(r.asks for r in reports) > 0 and sum(r.handoffs for r in reports) > 0
    assert max(r.epoch for r in reports) > 3 and not any(r.fallbacks for r in reports)
    assert final.dropped.get("malformed", 0) == 0


def test_independent_robots_on_one_loop():
    final, _ = asyncio.run(_episode(2, 30, "independent"))
    assert final.done and [r.steps for r in final.robots] == [30, 30]


def test_lockstep_turns_release_one_robot_at_a_time_in_id_order():
    from camon.protocol import Action, Observation, encode

    async def scenario() -> list[tuple[int, int]]:
        net = LocalBus.Net()
        sim = SimServer(LocalBus(net), "t", WorldConfig(num_robots=3, camera=Camera(width=64, height=48)),
                        frame_hz=0)
        sim.start()
        client = LocalBus(net)
        seen: list[tuple[int, int]] = []
        subs = [client.subscribe(TeamKeys.obs(r), "obs") for r in range(3)]
        for sub in subs:
            sub.handle_with(lambda s: seen.append((decode(s.payload, Observation).robot,
                                                   decode(s.payload, Observation).step)))
        tokens = [client.token(TeamKeys.alive_agent(r)) for r in (0, 2)]  # robot 1 joins late
        stop = asyncio.Event()
        task = asyncio.create_task(sim.run(stop))
        await asyncio.sleep(0.05)
        info = sim.reset(EpisodeRequest(op="reset", seed=3, agents=3, goals=2, max_steps=5, house="small"))
        assert info.turns and seen == [(0, 0)]

        def act(r: int, step: int) -> None:
            client.put(TeamKeys.act(r), encode(Action(episode=info.episode, robot=r, step=step, action="left")),
                       "act")

        act(0, 0)
        await asyncio.sleep(0.05)
        assert seen == [(0, 0)]  # robot 1's turn, and it has not joined: the round waits for it
        tokens.append(client.token(TeamKeys.alive_agent(1)))
        await asyncio.sleep(0.05)
        assert seen[-1] == (1, 0)
        act(2, 0)  # out of turn: taken, but robot 1 is still the one the round waits for
        await asyncio.sleep(0.05)
        assert seen[-1] == (1, 0)
        act(1, 0)
        await asyncio.sleep(0.05)
        assert seen[-1] == (0, 1)  # all acted: the next round, robot 0 first
        act(0, 1)
        await asyncio.sleep(0.05)
        assert seen[-1] == (1, 1)
        tokens[2].close()  # robot 1 leaves in its turn: robot 2's turn
        await asyncio.sleep(0.05)
        assert seen[-1] == (2, 1)
        stop.set()
        await task
        sim.close()
        return seen

    assert asyncio.run(scenario()) == [(0, 0), (1, 0), (0, 1), (1, 1), (2, 1)]
