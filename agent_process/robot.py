"""One robot process's loop, with a pluggable policy: observations from
agent/<id>/obs, an action for each on agent/<id>/act, all over the bus on
the process's one asyncio loop.

The episode's parameters (goals, budget, seed, team size, camera) come from
the simulator's `EpisodeInfo`, so `camon-agent --id N --connect EP` is all a
host needs. `CamonPolicy` is the full robot (map, rooms, planner, and its team
through the leadership runtime); `MaplessPolicy` wraps the map-less test
policies (random-walk, scripted).
"""

from __future__ import annotations

import asyncio
import logging
from collections import Counter
from collections.abc import Awaitable, Callable
from typing import Any, Protocol

from camon.bus import Bus, Subscription
from camon.bus.simclient import SimClient, SimError
from camon.protocol import (
    ACTION_CAUSES,
    Action,
    EpisodeInfo,
    MalformedMessage,
    Observation,
    Score,
    StepCause,
    TeamKeys,
    decode,
    encode,
    robot_seed,
)

log = logging.getLogger("camon.agent")
SIM_GONE_S = 3.0  # the simulator's token gone this long while teammates' stay: it is gone for good
ROUTER_CHECK_S = 1.0  # how often a robot checks that the process routing its traffic still lives
class Policy(Protocol):
    """What the loop needs from a robot's brain."""

    def new_episode(self, info: EpisodeInfo, first: Observation | None) -> None: ...

    async def act(self, obs: Observation) -> str: ...

    def cause(self) -> StepCause:
        """Why it took the action `act` returned last (`Action.cause`)."""
        ...

    def on_score(self, score: Score) -> None: ...

    def teammates_alive(self) -> int:
        """How many teammates this robot sees alive (-1: it does not watch them)."""
        ...

    def drop(self, reason: str) -> None:
        """Count an observation the loop refused (reported in telemetry)."""
        ...

    def end_episode(self) -> None: ...

    def close(self) -> None: ...


class RobotLoop:
    def __init__(self, bus: Bus, robot: int, policy: Policy, *, wait_s: float = 120.0, obs_timeout_s: float = 120.0,
                 stay: bool = False, router_dead: Callable[[EpisodeInfo], Awaitable[str | None]] | None = None):
        self.bus = bus
        self.id = robot
        self.policy = policy
        self.wait_s = wait_s
        self.obs_timeout_s = obs_timeout_s
        self.stay = stay
        # Whether the simulator, as this robot's router, is dead: why, or None.
        # A lost router takes every token with it, so no token rule can tell;
        # without this the robot would wait out --obs-timeout.
        self.router_dead = router_dead
        self.sim = SimClient(bus)
        self.dropped: Counter[str] = Counter()
        self.events: asyncio.Queue = asyncio.Queue()

    def supervise(self, task: asyncio.Task) -> asyncio.Task:
        """A task of this robot that must not die quietly: if it ends with an
        error, the robot says so with the traceback and exits non-zero
        rather than going on half alive (its team would wait on it)."""
        def done(t: asyncio.Task) -> None:
            if not t.cancelled() and t.exception() is not None:
                log.critical("internal task %s died", t.get_name(), exc_info=t.exception())
                self.events.put_nowait(("died", t.get_name()))

        task.add_done_callback(done)
        return task

    async def run(self, stop: asyncio.Event) -> int:
        bus = self.bus
        subs: list[Subscription[Any]] = [bus.subscribe(TeamKeys.obs(self.id), "obs"),
                                         bus.subscribe(TeamKeys.SCORE, "score"),
                bus.watch(TeamKeys.ALIVE_SIM)]
        token = bus.token(TeamKeys.alive_agent(self.id))
        for sub, tag in zip(subs, ("obs", "score", "sim"), strict=True):
            sub.forward_to(self.events, tag)
        error: Exception | None = None
        try:
            async with asyncio.TaskGroup() as tg:
                watcher = tg.create_task(self._stop_on(stop))
                try:
                    rc = await self._episodes(stop)
                except Exception as e:  # raised as itself once the watcher is down, not in a group
                    error = e
                finally:
                    watcher.cancel()
            if error is not None:
                raise error
            return rc
        finally:
            for s in subs:
                s.close()
            token.close()
            self.policy.close()

    def _drop(self, reason: str, what: str, *args) -> None:
        self.dropped[reason] += 1
        self.policy.drop(reason)
        if self.dropped[reason] <= 3:
            log.warning("dropped (%s): " + what, reason, *args)

    async def _stop_on(self, stop: asyncio.Event) -> None:
        await stop.wait()
        self.events.put_nowait(("stop", None))

    async def _episodes(self, stop: asyncio.Event) -> int:
        try:
            info = await self.sim.wait_for_episode(self.wait_s, stop)
        except SimError as e:
            if stop.is_set():
                return 0
            log.error("%s", e)
            return 1
        while True:
            rc = await self._episode(info)
            if rc is not None:
                return rc
            try:  # --stay: the next episode
                info = await self.sim.wait_for_episode(self.wait_s, stop, newer_than=info.episode)
            except SimError as e:
                if stop.is_set():
                    return 0
                log.error("%s", e)
                return 1

    async def _episode(self, info: EpisodeInfo) -> int | None:
        """One episode; an exit code, or None to wait for the next one (--stay)."""
        first = None
        try:
            first = await self.sim.observe(self.id)
            if not info.in_turns:
                # In turns the robot acts on the simulator's observation when
                # its turn comes, never on the one it asked for.
                self.events.put_nowait(("obs", first))
        except SimError as e:
            log.warning("no first observation yet: %s", e)
        self.policy.new_episode(info, first)
        log.info("episode %d: goals %s, %d robots", info.episode, info.goals, info.agents)
        # The first observation comes from a query; from then on only the
        # next step (or the same again) is taken.
        last_step = first.step - 1 if first is not None else -1
        last_act: bytes | None = None
        loop = asyncio.get_running_loop()
        last_obs_at = loop.time()
        sim_gone_at: float | None = None
        teammate_seen_at = 0.0
        router_checked = loop.time()
        while True:
            now = loop.time()
            if self.router_dead is not None and now - router_checked >= ROUTER_CHECK_S:
                router_checked = now
                if (dead := await self.router_dead(info)) is not None:
                    log.error("%s: the simulator is gone; giving up at step %d", dead, last_step)
                    return 1
            if self.policy.teammates_alive() > 0:
                teammate_seen_at = now
            if sim_gone_at is not None and now - sim_gone_at > SIM_GONE_S and teammate_seen_at > sim_gone_at + 1.0:
                # Teammates stayed in sight after the simulator's token went,
                # so this is no cut link of ours (a lost router takes every
                # token at once).
                log.error("the simulator's liveliness token is gone (%.0f s) while teammates are alive: the "
                          "simulator is gone; giving up at step %d", SIM_GONE_S, last_step)
                return 1
            try:
                if self.events.empty():
                    async with asyncio.timeout(0.2):
                        tag, item = await self.events.get()
                else:
                    tag, item = self.events.get_nowait()
            except TimeoutError:
                if loop.time() - last_obs_at > self.obs_timeout_s:
                    log.error("no observation for %.0f s at step %d: the simulator or the router is gone; giving up",
                              self.obs_timeout_s, last_step)
                    return 1
                continue
            if tag == "stop":
                return 0
            if tag == "died":
                log.error("internal task %s died at step %d (traceback above): giving up", item, last_step)
                return 1
            if tag == "sim":
                sim_gone_at = None if item.present else (sim_gone_at or loop.time())
                continue
            if tag == "score":
                try:
                    score = decode(item.payload, Score)
                except MalformedMessage:
                    self.dropped["malformed_score"] += 1
                    continue
                if score.episode == info.episode:
                    self.policy.on_score(score)
                continue
            last_obs_at = loop.time()
            try:
                obs = item if isinstance(item, Observation) else decode(item.payload, Observation)
                obs.arrays()
            except MalformedMessage as e:
                self._drop("malformed_obs", "a malformed observation: %s", e)
                continue
            if obs.robot != self.id or obs.episode < info.episode:
                continue
            if obs.episode > info.episode:
                self.policy.end_episode()
                return None if self.stay else 0
            if last_step >= 0 and obs.step not in (last_step, last_step + 1):
                # Not the next observation for this robot (another client's put
                # on our key, or a stale one): it must not move the robot's
                # step or end its episode.
                self._drop("obs_not_next", "an observation of step %d (at step %d)", obs.step, last_step)
                continue
            if obs.done:  # the last one may repeat the step of a found call
                self.policy.end_episode()
                log.info("episode %d over for me at step %d", obs.episode, obs.step)
                return None if self.stay else 0
            if obs.step < last_step:
                continue
            if obs.step == last_step:
                # The simulator sends an observation again when this robot
                # comes back after losing its link: the action it sent
                # meanwhile may be lost, so send it again (a duplicate is
                # dropped there, counted, and changes nothing).
                if last_act is not None:
                    self.bus.put(TeamKeys.act(self.id), last_act, "act")
                    log.info("observation %d again: action sent again", obs.step)
                continue
            last_step = obs.step
            action = await self.policy.act(obs)
            last_act = encode(Action(episode=obs.episode, robot=self.id, step=obs.step,
                                     action=action,  # type: ignore[arg-type]  # checked by the simulator
                                     cause=self.policy.cause()))
            # What the decision scheduled (a new leader's claim and queryable)
            # goes out before the action: nobody can see the next round, and
            # ask, before the router knows where to send the ask.
            await asyncio.sleep(0)
            self.bus.put(TeamKeys.act(self.id), last_act, "act")


class MaplessPolicy:
    """random-walk or scripted: the current frame only, no team."""

    def __init__(self, make, robot: int, seed: int | None = None):
        self._make = make
        self.id = robot
        self.seed = seed
        self.inner: Any = None
        self._last = "noop"

    def new_episode(self, info: EpisodeInfo, first: Observation | None) -> None:
        self.inner = self._make(robot_seed(self.seed if self.seed is not None else info.seed, self.id))
        if hasattr(self.inner, "set_goals"):
            self.inner.set_goals(info.goals)

    async def act(self, obs: Observation) -> str:
        _rgb, depth, semantic, _ = obs.arrays()
        if obs.found and obs.found_category and hasattr(self.inner, "found"):
            self.inner.found.add(obs.found_category)
        self._last = self.inner.act(depth, semantic, obs.collided)
        return self._last

    def cause(self) -> StepCause:
        # A map-less robot has no modes: its steps count by what they are.
        return ACTION_CAUSES.get(self._last, "idle")

    def on_score(self, score: Score) -> None:
        if hasattr(self.inner, "found"):
            self.inner.found.update(score.found)

    def teammates_alive(self) -> int:
        return -1

    def drop(self, reason: str) -> None:
        pass  # no telemetry: the loop's own counter is all there is

    def end_episode(self) -> None:
        pass

    def close(self) -> None:
        pass
