"""The result of one episode, typed: what `camon run --out` writes, what
`camon eval` keeps in DIR/episodes/ and reads back, field by field (docs in
each field's comment; docs/metrics.md defines the metrics). `version` is the
format's: a reader refuses a file of another one rather than misread it."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import msgspec

RESULT_VERSION = 1


class Ask(msgspec.Struct, array_like=True):
    """One consultation: when, how long, how it ended, by whom."""

    t: float  # wall time it started (s since the epoch)
    ms: float  # its latency
    outcome: str  # leader, self, recovered, superseded, broadcast, fallback reasons ...
    robot: int


class Comm(msgspec.Struct, kw_only=True):
    """The team's messages (each robot's bus counted them at its wire
    boundary), its consultations and the leadership's events."""

    messages: int = 0  # team messages (asks, replies, claims, interrupts, findings, status)
    bytes: int = 0
    consultations: int = 0  # decisions that went to the team (a leader asking itself included)
    messages_per_consultation: float | None = None  # the request, the replies and the handoff's claim
    interrupts_per_consultation: float | None = None
    remote_consultations: int = 0  # consultations that went to another robot
    messages_per_remote_consultation: float | None = None
    bootstrap_messages: int = 0  # the first claim (and status gets): paid once
    asks: int = 0
    handoffs: int = 0  # leaders after the first
    interrupts: int = 0  # the leader's directives to other robots
    findings: int = 0  # finds and sightings told to the team
    recoveries: int = 0  # consultations answered by an earlier leader
    fallbacks: dict[str, int] = {}  # decisions taken alone, by reason
    supersessions: int = 0
    refutations: int = 0
    grants_taken_back: int = 0
    foregone: int = 0  # decisions the leader could not have changed: not asked
    # The robots' traffic (poses and next steps, camon.team.traffic): not
    # coordination, so not in `messages`; shown beside it.
    traffic: int = 0
    # The robots' map patches (camon.team.mapshare): not coordination either.
    maps: int = 0
    dropped_by_robots: dict[str, int] = {}  # team messages the robots refused, by reason
    ask_latency_ms: dict[str, Any] = {}  # p50, p95, p99 and count
    by_kind: dict[str, int] = {}  # messages sent, by kind
    wire: dict[str, dict[str, int]] = {}  # messages and bytes by kind, as a subscriber of everything saw them
    ask_log: list[Ask] = []


class Leader(msgspec.Struct):
    """One leadership: a holder at an epoch, from its first claim."""

    epoch: int
    holder: int
    chain: list[int]  # the earlier holders it would recover from
    round: int | None  # the holder's step when it took the lead
    t: float  # the launcher's receipt time of the claim
    why: str  # bootstrap, grant, alone, supersede, refute, take_back, fixed


class AgentResult(msgspec.Struct):
    id: int
    steps: int
    path_length: float  # metres
    collisions: int
    found: list[str]  # goals this robot knew to be found at the end
    found_rounds: dict[str, int]  # goal -> this robot's step when it first knew
    llm: dict[str, Any] | None  # its language-model calls and tokens
    alive: bool  # exited cleanly, or still running and in the simulator's sight
    # Every step it took under one cause (camon.protocol.STEP_CAUSES, in that
    # order, those it never took left out); they add up to `steps`.
    steps_by_cause: dict[str, int] = {}
    teammate_collisions: int = 0  # of `collisions`, forward steps another robot blocked
    position: tuple[float, float] | None = None  # where it stood at the end (metres)


class Invariants(msgspec.Struct, omit_defaults=True):
    double_locks: int  # a goal locked by two robots in one S_g
    split_brain_epochs: int  # epochs claimed by two holders (forged claims left out)
    # Robots' telemetry reports saying they lead at an epoch below one another
    # robot reported leading at earlier, for the second report in a row (five
    # of its steps): two robots that both believe they lead. Left out when 0.
    two_leaders: int = 0
    # Claims on the wire that were no robot's: for a robot the team does not
    # have, or in a robot's name and refuted by it. Left out when 0.
    forged_claims: int = 0


class EpisodeResult(msgspec.Struct, kw_only=True):
    goals: list[str]
    found: list[str]
    metrics: dict[str, float]  # docs/metrics.md
    config: dict[str, Any] = {}  # the RunConfig (or the greedy row's settings) with its log folder
    comm: Comm = msgspec.field(default_factory=Comm)
    episode: int | None = None  # the simulator's episode number
    leaders: list[Leader] = []
    llm: dict[str, Any] = {}  # the team's language-model calls and tokens, by kind
    agents: list[AgentResult] = []
    steps_by_cause: dict[str, int] = {}  # the team's robot-steps by cause: the agents' added up
    chaos: list[dict[str, Any]] = []  # what --chaos did, and how soon the team served a decision after
    invariants: Invariants | None = None
    dropped: dict[str, int] = {}  # messages the simulator refused, by reason
    wall_s: float = 0.0
    version: int = RESULT_VERSION

    def to_dict(self) -> dict[str, Any]:
        return msgspec.to_builtins(self)

    def to_json(self) -> bytes:
        return msgspec.json.encode(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> EpisodeResult:
        return _check(msgspec.convert(d, cls))

    @classmethod
    def load(cls, path: str | Path) -> EpisodeResult:
        """A result file, typed; msgspec.ValidationError (a ValueError) for
        one that is not, or is of another version."""
        return _check(msgspec.json.decode(Path(path).read_bytes(), type=cls))


def _check(r: EpisodeResult) -> EpisodeResult:
    if r.version != RESULT_VERSION:
        raise msgspec.ValidationError(f"a result of version {r.version}; this reads version {RESULT_VERSION}")
    return r
