"""The full CAMON robot as a process: the robot's loop (camon.agent) over the
simulator's Zenoh keys, and its team over the bus (camon.runtime)."""

from __future__ import annotations

import logging
import os
import queue
import threading
import time

import zenoh

from camon.agent import Agent, AgentObservation
from camon.bus import ZenohBus
from camon.describe import Describer
from camon.perception.mapping import CameraModel
from camon.planning import Planner
from camon.planning.log import ConversationLog
from camon.protocol import Action, Keys, MalformedMessage, Observation, TeamKeys, decode, encode
from camon.runtime import TeamRuntime
from camon.simclient import SimClient, SimError

log = logging.getLogger("camon.agent")
TELEMETRY_EVERY = 5
BOOTSTRAP_STEP = 12  # after the first panorama: the first room descriptions exist
SIM_GONE_S = 3.0  # the simulator's token gone this long while teammates' stay: it is gone for good
SIM_GONE = "sim-gone"
THREAD_DIED = "thread-died"
FAULT_ENV = "CAMON_FAULT"  # test hook: "bus-thread@STEP" kills this robot's bus thread at that step


class InjectedFault(BaseException):
    """Raised on purpose by CAMON_FAULT, past every `except Exception` of the bus."""


def _fault_step(robot: int) -> int | None:
    """The step of a CAMON_FAULT=bus-thread[:ROBOT]@STEP meant for this robot."""
    spec = os.environ.get(FAULT_ENV, "")
    what, _, at = spec.partition("@")
    name, _, rid = what.partition(":")
    if name != "bus-thread" or not at.isdigit() or (rid and rid != str(robot)):
        return None
    return int(at)


class CamonRobot:
    def __init__(self, session: zenoh.Session, keys: Keys, args):
        self.session = session
        self.keys = keys
        self.args = args
        self.id = args.id
        self.sim = SimClient(session, keys)
        self.events: queue.SimpleQueue = queue.SimpleQueue()

    def _planner(self) -> Planner:
        convo = ConversationLog(self.args.conversation) if self.args.conversation else None
        if self.args.planner == "openai":
            from camon.chat import ChatClient

            chat = ChatClient(self.args.llm_base_url, self.args.llm_model)
            return Planner.from_name("openai", robot=self.id, chat=chat, log=convo)
        return Planner.from_name("commonsense", robot=self.id, log=convo)

    def _describer(self) -> Describer:
        if self.args.describer == "openai":
            from camon.chat import ChatClient

            return Describer("openai", ChatClient(self.args.llm_base_url, self.args.llm_model))
        return Describer("semantic")

    def run(self, stop) -> int:
        s = self.session
        put = self.events.put
        sub = s.declare_subscriber(self.keys.obs(self.id), zenoh.handlers.Callback(
            lambda smp: put(smp.payload.to_bytes()), None, indirect=False))
        act_pub = s.declare_publisher(self.keys.act(self.id), congestion_control=zenoh.CongestionControl.BLOCK)
        bus = ZenohBus(s, self.keys.root)
        token = bus.token(f"alive/agent/{self.id}")
        team = agent = watch = None
        # A robot whose internal thread dies (the bus's server or a
        # subscriber's dispatcher) cannot serve its team any more: it says
        # so, with the traceback, and exits non-zero instead of going on half alive.
        hook = threading.excepthook

        def on_thread_death(a: threading.ExceptHookArgs) -> None:
            name = a.thread.name if a.thread is not None else "?"
            log.critical("internal thread %s died", name, exc_info=(a.exc_type, a.exc_value, a.exc_traceback))
            put((THREAD_DIED, name))

        threading.excepthook = on_thread_death
        fault_at = _fault_step(self.id)
        try:
            try:
                info = self.sim.wait_for_episode(self.args.wait, stop)
            except SimError as e:
                if stop.is_set():
                    return 0
                log.error("%s", e)
                return 1
            first = None
            try:
                first = self.sim.observe(self.id)
                self.events.put(first)
            except SimError as e:
                log.warning("no first observation yet: %s", e)
            # The image size follows `camon-sim --width/--height`.
            cam = CameraModel(width=first.width, height=first.height) if first is not None else CameraModel()
            planner = self._planner()
            team = TeamRuntime(bus, self.id, info.goals, info.agents, self.args.organization, planner)
            agent = Agent(self.id, info.goals, planner=planner, team=team, camera=cam, max_steps=info.max_steps,
                          seed=self.args.seed, describer=self._describer())
            team.attach(agent)
            log.info("episode %d: goals %s, %d robots, organization %s", info.episode, info.goals, info.agents,
                     self.args.organization)
            # The first observation comes from a query to the simulator; from
            # then on only the next step (or the same again) is taken.
            last_step = first.step - 1 if first is not None else -1
            last_act: bytes | None = None
            last_obs_at = time.monotonic()
            sim_gone_at: float | None = None
            teammate_seen_at = 0.0
            watch = bus.watch_alive("alive/sim", lambda _k, present: put((SIM_GONE, present)))
            while not stop.is_set():
                now = time.monotonic()
                # (An independent robot watches no teammates: it falls back on --obs-timeout.)
                if team.org != "independent" and len(team.alive()) > 1:
                    teammate_seen_at = now
                if sim_gone_at is not None and now - sim_gone_at > SIM_GONE_S and \
                        teammate_seen_at > sim_gone_at + 1.0:
                    # Teammates stayed in sight after the simulator's token
                    # went, so this is no cut link of ours (a lost router
                    # takes every token at once).
                    log.error("the simulator's liveliness token is gone (%.0f s) while teammates are alive: "
                              "the simulator is gone; giving up at step %d", SIM_GONE_S, last_step)
                    return 1
                try:
                    item = self.events.get(timeout=0.2)
                except queue.Empty:
                    if time.monotonic() - last_obs_at > self.args.obs_timeout:
                        log.error("no observation for %.0f s at step %d: the simulator or the router is gone; "
                                  "giving up", self.args.obs_timeout, last_step)
                        return 1
                    continue
                if isinstance(item, tuple) and item[0] == SIM_GONE:
                    sim_gone_at = None if item[1] else (sim_gone_at or time.monotonic())
                    continue
                if isinstance(item, tuple) and item[0] == THREAD_DIED:
                    log.error("internal thread %s died at step %d (traceback above): giving up", item[1],
                              last_step)
                    return 1
                last_obs_at = time.monotonic()
                try:
                    obs = item if isinstance(item, Observation) else decode(item, Observation)
                    aobs = AgentObservation.from_wire(obs)
                except MalformedMessage as e:
                    log.warning("dropped a malformed observation: %s", e)
                    continue
                if obs.episode != info.episode or obs.robot != self.id:
                    continue
                if last_step >= 0 and obs.step not in (last_step, last_step + 1):
                    # Not the next observation for this robot (another client's
                    # put on our key, or a stale one): it must not move the
                    # robot's step or end its episode.
                    team.stats.dropped["obs_not_next"] += 1
                    if team.stats.dropped["obs_not_next"] <= 3:
                        log.warning("dropped an observation of step %d (at step %d)", obs.step, last_step)
                    continue
                if obs.done:  # the last one may repeat the step of a found call
                    break
                if obs.step < last_step:
                    continue
                if obs.step == last_step:
                    # The simulator sends an observation again when this robot
                    # comes back after losing its link: the action it sent
                    # meanwhile may be lost, so send it again (a duplicate is
                    # dropped there, counted, and changes nothing).
                    if last_act is not None:
                        act_pub.put(last_act)
                        log.info("observation %d again: action sent again", obs.step)
                    continue
                last_step = obs.step
                if obs.step == fault_at:
                    bus.later(_die)
                team.apply_pending(agent)
                if obs.step == BOOTSTRAP_STEP:
                    team.maybe_bootstrap()
                action = agent.act(aobs)
                last_act = encode(Action(episode=obs.episode, robot=self.id, step=obs.step, action=action))
                act_pub.put(last_act)
                if obs.step % TELEMETRY_EVERY == 0:
                    bus.publish(TeamKeys.telemetry(self.id), encode(team.telemetry(agent)), "telemetry")
            if team is not None and agent is not None:
                bus.publish(TeamKeys.telemetry(self.id), encode(team.telemetry(agent, done=True)), "telemetry")
                time.sleep(0.2)  # let the last report leave before the session closes
            log.info("episode over for me at step %d: found %s", agent.step if agent else -1,
                     sorted(agent.my_found) if agent else [])
            return 0
        finally:
            threading.excepthook = hook
            if team is not None:
                team.close()
            if watch is not None:
                bus.undeclare(watch)
            if agent is not None:
                agent.close()
            bus.undeclare(token)
            bus.close()
            sub.undeclare()
            act_pub.undeclare()


def _die() -> None:
    raise InjectedFault(f"{FAULT_ENV} asked for it")
