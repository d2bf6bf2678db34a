"""A robot's telemetry report (`Telemetry` on telemetry/<id>), for the
dashboard and the launcher: where the robot is, whom it believes leads, and
what happened since its last report (asks, model calls, conversation)."""

from __future__ import annotations

import time
from typing import TYPE_CHECKING

from camon.bus import BusStats
from camon.protocol import Telemetry, clamp_text

if TYPE_CHECKING:
    from camon.robot.agent import Agent
    from camon.team.runtime import TeamRuntime


class TelemetryReporter:
    """Reports of one robot in one episode: each carries what is new since
    the one before, and the bus's counts since `wire_since` (the episode's
    own traffic, in a robot that serves episode after episode)."""

    def __init__(self, wire_since: BusStats | None = None):
        self.wire_since = wire_since
        self._asks = 0
        self._llm = 0
        self._turns = 0

    def report(self, rt: TeamRuntime, agent: Agent, done: bool = False) -> Telemetry:
        st = rt.bus.stats if self.wire_since is None else rt.bus.stats.since(self.wire_since)
        s = rt.stats
        new = s.ask_log[self._asks:]
        self._asks = len(s.ask_log)
        llm = rt.planner.stats.latencies_ms[self._llm:]
        self._llm += len(llm)
        turns = [(t.speaker, clamp_text(t.text)) for t in agent.history[self._turns:]]
        self._turns = len(agent.history)
        lead = rt.lead
        return Telemetry(robot=rt.me, t=time.time(), step=agent.step, x=agent.pose[0], y=agent.pose[1],
                         organization=rt.organization.name.value, holder=lead.holder, epoch=lead.epoch,
                         leading=lead.leading, locks=list(agent.locks),
                         found=sorted(rt.found() | agent.my_found), target=agent.target_room, asks=s.asks,
                         found_rounds=dict(rt.knowledge.found_rounds),
                         asks_new=new, fallbacks=dict(s.fallbacks), sent=dict(st.sent),
                         sent_bytes=dict(st.sent_bytes), received=dict(st.received),
                         received_bytes=dict(st.received_bytes), done=done, llm_ms_new=[round(x, 3) for x in llm],
                         turns_new=turns, handoffs=s.handoffs, recoveries=s.recoveries,
                         interrupts_sent=s.interrupts_sent, supersessions=s.supersessions,
                         refutations=s.refutations, grants_taken_back=s.grants_taken_back, foregone=s.foregone,
                         dropped=dict(s.dropped), llm=rt.planner.tokens.snapshot())
