"""The full CAMON robot as a policy of the robot loop: the agent (map,
rooms, planner) and its team over the bus (camon.team)."""

from __future__ import annotations

import logging
import time

from agent_process.config import RobotConfig
from camon.bus import Bus, BusStats
from camon.planning import ContextBudget, Planner, tokens
from camon.planning.log import ConversationLog
from camon.protocol import (
    Camera,
    EpisodeInfo,
    Observation,
    Score,
    StepCause,
    TeamKeys,
    Telemetry,
    encode,
    robot_seed,
)
from camon.robot.agent import Agent, AgentObservation
from camon.robot.describe import Describer
from camon.team import TeamRuntime

log = logging.getLogger("camon.agent")
TELEMETRY_EVERY = 5
BOOTSTRAP_STEP = 12  # after the first panorama: the first room descriptions exist


class CamonPolicy:
    def __init__(self, bus: Bus, cfg: RobotConfig):
        self.bus = bus
        self.id = cfg.id
        self.cfg = cfg
        self.round = 0  # the step of the observation being acted on: the team's clock in lockstep
        self.team: TeamRuntime | None = None
        self.agent: Agent | None = None
        self.report: Telemetry | None = None  # the last episode's final telemetry
        self._wire_mark: BusStats | None = None  # the bus's counts when the last episode ended (--stay)
        tokens.warm()

    def _planner(self) -> Planner:
        a = self.cfg
        convo = ConversationLog(a.conversation) if a.conversation else None
        budget = ContextBudget(a.context_tokens) if a.context_tokens else None
        if a.planner == "openai":
            from camon.planning.chat import ChatClient

            return Planner.from_name("openai", robot=self.id, chat=ChatClient(a.llm_base_url, a.llm_model), log=convo,
                                     budget=budget)
        return Planner.from_name("commonsense", robot=self.id, log=convo, budget=budget)

    def _describer(self, planner: Planner) -> Describer:
        if self.cfg.describer == "openai":
            from camon.planning.chat import ChatClient

            return Describer("openai", ChatClient(self.cfg.llm_base_url, self.cfg.llm_model), tokens=planner.tokens)
        return Describer("semantic", tokens=planner.tokens)

    def new_episode(self, info: EpisodeInfo, first: Observation | None) -> None:
        self.close()
        cam = info.camera or Camera()  # the simulator's (`camon-sim --width/--height`)
        planner = self._planner()
        # In the simulator's turns the team protocol runs on rounds, so that the
        # episode does not depend on how fast anything ran.
        lockstep = info.in_turns
        self.round = 0
        self.team = TeamRuntime(self.bus, self.id, info.goals, info.agents, self.cfg.organization, planner,
                                clock=(lambda: float(self.round)) if lockstep else time.monotonic, lockstep=lockstep,
                                wire_since=self._wire_mark, bounds=info.bounds, episode=info.episode)
        self.team.start()
        seed = robot_seed(self.cfg.seed if self.cfg.seed is not None else info.seed, self.id)
        self.agent = Agent(self.id, info.goals, planner=planner, team=self.team, camera=cam,
                           max_steps=info.max_steps, seed=seed, describer=self._describer(planner))
        self.team.attach(self.agent)
        self.agent.destination = self.cfg.goto
        log.info("organization %s, planner %s", self.cfg.organization, planner.name)

    async def act(self, obs: Observation) -> str:
        team, agent = self.team, self.agent
        self.round = obs.step
        team.apply_pending(agent)
        if obs.step == BOOTSTRAP_STEP:
            await team.maybe_bootstrap()
        action = await agent.act(AgentObservation.from_wire(obs))
        if obs.step % TELEMETRY_EVERY == 0:
            self.bus.put(TeamKeys.telemetry(self.id), encode(team.telemetry(agent)), "telemetry", lossy=True)
        return action

    def cause(self) -> StepCause:
        return self.agent.cause() if self.agent is not None else "other"

    def on_score(self, score: Score) -> None:
        pass

    def teammates_alive(self) -> int:
        if self.team is None or not self.team.organization.on_the_bus:
            return -1  # an independent robot watches no teammates: it falls back on --obs-timeout
        return len(self.team.alive()) - 1

    def drop(self, reason: str) -> None:
        if self.team is not None:
            self.team.stats.dropped[reason] += 1

    def end_episode(self) -> None:
        if self.team is not None and self.agent is not None:
            self.report = self.team.telemetry(self.agent, done=True)  # the episode's last word, kept
            self.bus.put(TeamKeys.telemetry(self.id), encode(self.report), "telemetry", lossy=True)
            log.info("found %s", sorted(self.agent.my_found))
            self._wire_mark = self.bus.stats.mark()
        # Nothing of a finished episode may answer the next one's messages.
        self.close()

    def close(self) -> None:
        if self.team is not None:
            self.team.close()
        self.team = self.agent = None
