"""The configuration of the composed commands, typed: `RunConfig` (one
episode: `camon run`) and `EvalConfig` (`camon eval`), each with its
defaults and its validation, once. A command only parses into one; the
launcher turns a `RunConfig` into the simulator's and each robot's own
configuration (`SimConfig`, `RobotConfig`), and those into their flags."""

from __future__ import annotations

import argparse
import math
import os
from dataclasses import dataclass, field

from agent_process.config import RobotConfig, point
from camon.bus.zconf import check_endpoint
from camon.protocol import Organization, check_episode
from camon.tools.chaos import Chaos
from sim_server.config import SimConfig

GREEDY = "greedy"  # the row of the greedy explorer: each robot on its own, nothing on the wire


class RunError(RuntimeError):
    """The episode could not be run (a process died, nothing answered)."""


@dataclass
class RunConfig:
    agents: int = 3
    seed: int = 1
    goals: int = 4
    max_steps: int = 500
    house: str = "medium"
    clock: str = "lockstep"
    team: str = "default"
    policy: str = "camon"
    organization: str = "camon"
    planner: str = "commonsense"
    describer: str = "semantic"
    chaos: list[str] = field(default_factory=list)
    lease_ms: int | None = None
    llm_base_url: str | None = None
    llm_model: str | None = None
    context_tokens: int | None = None  # the planner's prompt budget (camon.planning.budget)
    log_dir: str | None = None
    timeout_s: float | None = None
    frame_hz: float = 2.0
    dashboard_port: int | None = None
    dashboard_linger_s: float = 0.0
    record: str | None = None  # an MCAP file: `camon record` follows the episode into it
    endpoint: str | None = None  # where the simulator listens (default: a free 127.0.0.1 port)
    starts: str | None = None  # "x,y,yaw;x,y,yaw": start poses in place of the seed's (a scenario)
    goto: str | None = None  # "x,y;x,y": each robot walks there and holds, in place of the search (a scenario)

    def start_poses(self) -> list[tuple[float, float, float]] | None:
        """--starts as poses (ValueError for one that is not x,y,yaw of finite numbers)."""
        if self.starts is None:
            return None
        poses = []
        for part in self.starts.split(";"):
            try:
                x, y, yaw = (float(v) for v in part.split(","))
            except ValueError:
                raise ValueError(f"--starts: {part!r} is not x,y,yaw") from None
            if not all(math.isfinite(v) for v in (x, y, yaw)):
                raise ValueError(f"--starts: {part!r} is not finite")
            poses.append((x, y, yaw))
        return poses

    def destinations(self) -> list[tuple[float, float]]:
        """--goto as points (ValueError for one that is not x,y of finite numbers)."""

        try:
            return [point(p) for p in (self.goto or "").split(";") if self.goto]
        except argparse.ArgumentTypeError as e:
            raise ValueError(f"--goto: {e}") from None

    def validate(self) -> None:
        check_episode(agents=self.agents, seed=self.seed, goals=self.goals, max_steps=self.max_steps,
                      house=self.house)
        if self.clock not in ("lockstep", "realtime"):
            raise ValueError(f"--clock must be lockstep or realtime, got {self.clock!r}")
        # What each process checks of its own part, checked here before any starts.
        self.sim().validate()
        self.robot(0, "").validate()
        if self.lease_ms is not None and self.lease_ms < 200:
            raise ValueError(f"--lease-ms must be at least 200, got {self.lease_ms}")
        for c in self.chaos:
            ch = Chaos.parse(c)
            if ch.robot is not None and ch.robot >= self.agents:
                raise ValueError(f"--chaos {c!r}: there is no robot {ch.robot}")
        if self.starts is not None and len(self.start_poses()) != self.agents:
            raise ValueError(f"--starts: {len(self.start_poses())} poses for {self.agents} robots")
        if self.goto is not None and len(self.destinations()) != self.agents:
            raise ValueError(f"--goto: {len(self.destinations())} points for {self.agents} robots")
        if self.dashboard_port is not None and not 1 <= self.dashboard_port <= 65535:
            raise ValueError(f"--dashboard port must be 1..65535, got {self.dashboard_port}")
        if self.dashboard_linger_s < 0:
            raise ValueError(f"--dashboard-linger must be >= 0, got {self.dashboard_linger_s}")
        if self.record is not None:
            parent = os.path.dirname(os.path.abspath(self.record))
            if not os.path.isdir(parent):
                raise ValueError(f"--record {self.record}: there is no folder {parent}")
        if self.endpoint is not None:
            check_endpoint(self.endpoint)

    def sim(self) -> SimConfig:
        """The simulator's part of this run."""
        return SimConfig(team=self.team, clock=self.clock, frame_hz=self.frame_hz)

    def robot(self, rid: int, log_dir: str, stay: bool = False) -> RobotConfig:
        """Robot `rid`'s part of this run; a robot that stays takes each
        episode's seed from the simulator."""
        llm = "openai" in (self.planner, self.describer)
        return RobotConfig(id=rid, team=self.team, policy=self.policy, organization=self.organization,
                           planner=self.planner, describer=self.describer,
                           llm_base_url=self.llm_base_url if llm else None, llm_model=self.llm_model if llm else None,
                           context_tokens=self.context_tokens,
                           conversation=os.path.join(log_dir, f"conversation-{rid}.jsonl") if log_dir else None,
                           seed=None if stay else self.seed, stay=stay,
                           goto=self.destinations()[rid] if self.goto else None)


@dataclass
class EvalConfig:
    organizations: list[str]
    agents: list[int]
    seeds: list[int]
    out: str
    goals: int = 4
    max_steps: int = 500
    house: str = "medium"
    greedy: bool = True
    planner: str = "commonsense"
    timeout_s: float | None = None
    # The organization every other row is compared with, seed by seed; None:
    # independent when it is evaluated, else no paired comparison.
    baseline: str | None = None
    cluster: str | None = None  # a Ray cluster's address: the episodes run there (camon.tools.cluster)
    jobs: int = 1  # episodes at once on this machine
    # A team's processes kept from seed to seed (launcher.Team): the same
    # episodes without starting a simulator and its robots for each one.
    keep_processes: bool = True
    # Each team episode in one process over the in-process bus
    # (`camon run --in-process`): the same results, several times faster.
    in_process: bool = False
    keep_logs: bool = False  # every episode's DIR/logs/<name>/, not only the failed ones'
    record: bool = False  # DIR/recordings/<name>.mcap of each episode that failed or missed a goal
    extra: dict = field(default_factory=dict)

    @property
    def baseline_org(self) -> str | None:
        if self.baseline is not None:
            return self.baseline
        return "independent" if "independent" in self.organizations else None

    def validate(self) -> None:
        bad = [o for o in self.organizations if o not in Organization.choices()]
        if bad or not self.organizations:
            raise ValueError(f"--organizations: unknown {bad or 'none given'}; choose from "
                             f"{', '.join(Organization.choices())}")
        if not self.agents:
            raise ValueError("--agents: no team sizes given")
        if not self.seeds:
            raise ValueError("--seeds: no seeds given")
        for n in self.agents:
            check_episode(agents=n, seed=min(self.seeds), goals=self.goals, max_steps=self.max_steps,
                          house=self.house)
        if not 1 <= self.jobs <= 64:
            raise ValueError(f"--jobs must be 1..64, got {self.jobs}")
        if self.jobs > 1 and self.cluster:
            raise ValueError("--jobs is for this machine; with --cluster the cluster decides how many run at once")
        if self.in_process and self.cluster:
            raise ValueError("--in-process is for this machine; a cluster runs real episodes")
        if self.record and (self.in_process or self.cluster):
            raise ValueError("--record listens to this machine's processes: leave out --in-process and --cluster")
        rows = [*self.organizations, *([GREEDY] if self.greedy else [])]
        if self.baseline is not None and self.baseline not in rows:
            raise ValueError(f"--baseline {self.baseline!r} is not among the rows evaluated ({', '.join(rows)})")

    def episodes(self) -> list[tuple[str, int, int]]:
        rows = [(o, n, s) for o in self.organizations for n in self.agents for s in self.seeds]
        if self.greedy:
            rows += [(GREEDY, n, s) for n in self.agents for s in self.seeds]
        return rows
