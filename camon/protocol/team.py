"""The team's messages: a robot's status, asks and replies, claims,
interrupts, the global state S_g, and telemetry."""

from __future__ import annotations

from typing import Annotated, ClassVar, Literal

import msgspec

from camon.protocol.bounds import (
    LIST_MAX,
    SMALL_LIST_MAX,
    Coord,
    Count,
    Id,
    Ids,
    Millis,
    Name,
    Names,
    Point,
    Text,
    clamp_text,
)
from camon.protocol.codec import Message
from camon.protocol.records import LlmCounts, Option, Proposal, Response, RobotRecord, RoomRecord

Rooms = Annotated[list[RoomRecord], msgspec.Meta(max_length=LIST_MAX)]
Robots = Annotated[list[RobotRecord], msgspec.Meta(max_length=SMALL_LIST_MAX)]
Locks = Annotated[list[tuple[Name, Id]], msgspec.Meta(max_length=SMALL_LIST_MAX)]
Epoch = Annotated[int, msgspec.Meta(ge=0, le=2**53)]
Step = Annotated[int, msgspec.Meta(ge=-1, lt=10**9)]
Counts = Annotated[dict[Name, Count], msgspec.Meta(max_length=SMALL_LIST_MAX)]
KB = 1024

EPOCH_MAX = 2**53  # exact in every JSON reader; a claim beyond is refused


def epoch_for(robot: int, above: int, team_size: int) -> int:
    """The smallest epoch above `above` that `robot` may hold (e = robot mod N)."""
    n = max(1, team_size)
    e = above + 1
    return e + (robot - e) % n


class GlobalState(Message):
    """S_g: what the team knows. Rooms have team-wide ids; `aliases` maps a
    robot's own room id ("robot:room") to the team-wide one. Locks are a list
    of (goal, robot) so that a double lock is visible on the wire."""

    robots: Robots = []
    rooms: Rooms = []
    aliases: Annotated[dict[Name, Id], msgspec.Meta(max_length=LIST_MAX)] = {}
    found: Names = []
    locks: Locks = []
    steps: Step = 0
    max_steps: Step = 0

    def robot(self, rid: int) -> RobotRecord | None:
        return next((r for r in self.robots if r.id == rid), None)

    def holder_of(self, goal: str) -> int | None:
        return next((rid for g, rid in self.locks if g == goal), None)


class Status(Message):
    """A robot's state, sent with every ask and served for the bootstrap."""

    robot: Id
    record: RobotRecord
    rooms: Rooms = []
    found: Names = []
    steps: Step = 0
    max_steps: Step = 0


class AskRequest(Message):
    # A real ask of 12 robots in the large house is under 40 KB (about 1 KB a
    # room it mapped, options included): ten times that and more.
    max_bytes: ClassVar[int] = 512 * KB

    asker: Id
    epoch_seen: Epoch
    proposal: Proposal
    status: Status
    options: Annotated[list[Option], msgspec.Meta(max_length=LIST_MAX)]
    recover_from: Id | None = None  # the dead holder, when asking a previous one


class AskReply(Message):
    """grant: the response and leadership; answer: the response only (the
    fixed leader); status: a robot's state (broadcast); redirect, error."""

    max_bytes: ClassVar[int] = 1024 * KB  # S_g and a status: see Claim

    kind: Literal["grant", "answer", "status", "redirect", "error"]
    epoch: Epoch = 0
    holder: Id | None = None
    chain: Ids = []
    response: Response | None = None
    state: GlobalState | None = None
    status: Status | None = None
    reason: Text = ""

    def __post_init__(self) -> None:
        super().__post_init__()
        self.reason = clamp_text(self.reason)


ClaimWhy = Literal["", "bootstrap", "fixed", "grant", "alone", "refute", "supersede", "take_back"]


class Claim(Message):
    # S_g of 12 robots in the large house is under 80 KB (every room the team
    # mapped, with its description): ten times that and more.
    max_bytes: ClassVar[int] = 1024 * KB

    holder: Id
    epoch: Epoch
    chain: Ids = []
    state: GlobalState | None = None
    # How the holder came to lead (the leader timeline): a grant, the
    # bootstrap, leading alone, a refutation, a supersession, a grant taken back.
    why: ClaimWhy = ""
    round: Step = -1  # the claimant's round when it took the lead (its step; -1: not known)


class Interrupt(Message):
    max_bytes: ClassVar[int] = 64 * KB  # a target, locks and a sentence: under 1 KB

    epoch: Epoch
    by: Id
    robot: Id
    room: Id | None = None  # team-wide room id
    local_room: Id | None = None  # the robot's own id for it, when known
    point: Point | None = None  # the room's centroid
    locks: Names = []
    thoughts: Text = ""

    def __post_init__(self) -> None:
        super().__post_init__()
        self.thoughts = clamp_text(self.thoughts)


class Finding(Message):
    """A goal a robot found, or saw and goes for, on team/finding/<robot>:
    every teammate learns it in the round it happens, one put for the team.
    `gave_up` withdraws a sighting (the robot could not reach it);
    `refuted` is the robot's answer to a finding in its name it never put."""

    max_bytes: ClassVar[int] = 4 * KB  # a goal and a point: under 100 bytes

    robot: Id
    category: Name
    kind: Literal["found", "sighted", "gave_up", "refuted"]
    round: Step = -1  # the robot's step when it learned it
    position: Point | None = None  # where it saw it


class Traffic(Message):
    """A robot's pose and where it stands next, on team/traffic/<robot>
    every step, before its action: teammates are moving obstacles to plan
    around (camon.team.traffic). Not coordination: counted as its own kind,
    apart from the messages that compare organizations."""

    max_bytes: ClassVar[int] = 4 * KB  # a pose and a few points: under 150 bytes

    robot: Id
    round: Step
    x: Coord
    y: Coord
    yaw: Annotated[float, msgspec.Meta(ge=-7.0, le=7.0)]
    # The points it will stand on in its next steps, the next one first (at most 1 m of path).
    path: Annotated[list[Point], msgspec.Meta(max_length=8)] = []
    yielding: bool = False  # it waits or steps aside for a teammate: the one with the way waits for it
    # Where it is heading (a frontier, a room's way in): teammates leave what
    # lies around it to it, so the team fans out (Burgard et al. 2005).
    goal: Point | None = None


MAP_CELLS_MAX = 400  # a patch's rows and columns: 20 m at 5 cm, more than a frame's reach (twice 6.6 m)
GRID_MAX = 20_000  # a patch's first row and column, in 5 cm cells of the world grid: 1 km, as COORD_MAX


class MapPatch(Message):
    """What a robot's own map newly holds, on team/map/<robot> after each
    frame: the window of the world's 5 cm grid that frame touched, as its
    free floor, obstacle and wall cells (each a bit per cell, row-major,
    packed and compressed with zlib). Teammates take into their maps the
    cells they know nothing of (camon.robot.perception.sharing), so a robot
    plans to the team's frontiers, not only its own. Not coordination:
    counted as its own kind, apart from the messages that compare
    organizations."""

    max_bytes: ClassVar[int] = 64 * KB  # a frame's window, compressed: a few KB

    robot: Id
    round: Step
    row: Annotated[int, msgspec.Meta(ge=-GRID_MAX, le=GRID_MAX)]
    col: Annotated[int, msgspec.Meta(ge=-GRID_MAX, le=GRID_MAX)]
    rows: Annotated[int, msgspec.Meta(ge=1, le=MAP_CELLS_MAX)]
    cols: Annotated[int, msgspec.Meta(ge=1, le=MAP_CELLS_MAX)]
    cells: bytes  # zlib of the packed bits: free, then obstacle, then wall


class MapRefutation(MapPatch):
    """A robot's answer, on team/unmap/<robot>, to a map patch (or a
    refutation) put in its name that it never put: the window that patch
    covered, with the robot's own cells there. Teammates forget the cells
    they took from this robot in the window and take these instead, so a
    forged patch lasts a step or two, not until each teammate looks. A
    forged refutation can only make teammates forget (and is itself
    refuted by the robot it names)."""


class Telemetry(Message):
    """A robot's report on telemetry/<id>, for the dashboard and the launcher."""

    # A report every five steps: under 30 KB with a real model's conversation.
    max_bytes: ClassVar[int] = 1024 * KB

    robot: int
    t: Annotated[float, msgspec.Meta(ge=0.0, le=1e11)]  # seconds since the epoch
    step: int
    x: Coord
    y: Coord
    organization: Name
    holder: Id | None
    epoch: Epoch
    leading: bool
    locks: Names
    found: Names
    target: Id | None
    asks: Count
    # goal -> the round this robot first knew it was found
    found_rounds: Annotated[dict[Name, Step], msgspec.Meta(max_length=SMALL_LIST_MAX)] = {}
    # (start time, ms, outcome) of its asks since the last report
    asks_new: Annotated[list[tuple[float, Millis, Name]], msgspec.Meta(max_length=LIST_MAX)] = []
    # planner call latencies since the last report
    llm_ms_new: Annotated[list[Millis], msgspec.Meta(max_length=LIST_MAX)] = []
    # (speaker, text) of the conversation since the last report
    turns_new: Annotated[list[tuple[Name, Text]], msgspec.Meta(max_length=LIST_MAX)] = []
    handoffs: Count = 0
    recoveries: Count = 0
    interrupts_sent: Count = 0
    supersessions: Count = 0  # silent live holders this robot superseded
    refutations: Count = 0  # forged claims in this robot's name it refuted
    grants_taken_back: Count = 0  # grants never confirmed by their grantee's claim
    foregone: Count = 0  # decisions not asked: the leader could only have supported them
    dropped: Counts = {}  # team messages refused, by reason
    fallbacks: Counts = {}
    sent: Counts = {}
    sent_bytes: Counts = {}
    received: Counts = {}
    received_bytes: Counts = {}
    # this episode's language-model calls so far, by kind
    llm: Annotated[dict[Name, LlmCounts], msgspec.Meta(max_length=SMALL_LIST_MAX)] = {}
    done: bool = False

    def __post_init__(self) -> None:
        # A robot id no team has, or a step no episode reaches: the dashboard and the launcher drop it.
        super().__post_init__()
        if not 0 <= self.robot < 10_000 or not 0 <= self.step < 10**9:
            raise ValueError(f"telemetry for robot {self.robot} at step {self.step}: out of range")


def lock_violations(state: GlobalState) -> tuple[int, int]:
    """(double locks, locks on found goals) in a state: both must be 0."""
    goals = [g for g, _ in state.locks]
    double = len(goals) - len(set(goals))
    found = sum(1 for g in goals if g in state.found)
    return double, found
