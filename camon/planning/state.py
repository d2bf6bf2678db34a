"""The typed state the prompts are built from, and the answers they ask for.

Names follow the paper: a member's proposal Ps_i = LLM(Pr(i, P_i, S_i, G, H_i,
A_i)); the leader's coordination Re* = LLM(Pr*(Ps_i, P_g, S_g, G)). These are
msgspec Structs so that the runtime can carry them over Zenoh unchanged.
"""

from __future__ import annotations

from typing import Literal

import msgspec


class _S(msgspec.Struct, kw_only=True, forbid_unknown_fields=False):
    pass


class RoomRecord(_S):
    """What the team knows of one room (S: the recorded states of rooms)."""

    id: int
    type: str  # the room-type guess: living_room, kitchen, ..., or "unknown"
    description: str = ""
    explored: float = 0.0  # share of the room's floor seen, 0..1
    objects: list[str] = []  # categories seen in it
    centroid: tuple[float, float] = (0.0, 0.0)
    explored_by: list[int] = []  # robots that have been in it


class RobotRecord(_S):
    """What the team knows of one robot."""

    id: int
    position: tuple[float, float] = (0.0, 0.0)
    room: int | None = None  # the room it stands in
    target: int | None = None  # the room it is heading to
    locks: list[str] = []  # goals it has locked for itself
    alive: bool = True


class Option(_S):
    """One optional action A_i: a room the robot may go to."""

    room: int
    type: str
    description: str = ""
    distance: float = 0.0  # metres along the robot's own map


class Turn(_S):
    """One exchange of the conversation history H_i."""

    speaker: str  # "robot 2", "leader"
    text: str


class Progress(_S):
    """P_i / P_g: the task progress."""

    found: list[str] = []  # goals found by the team
    steps: int = 0
    max_steps: int = 0


class MemberContext(_S):
    """Everything the member prompt Pr(i, P_i, S_i, G, H_i, A_i) is built from."""

    agent: int
    goals: list[str]  # G
    progress: Progress  # P_i
    rooms: list[RoomRecord]  # S_i: rooms as this robot knows them
    robots: list[RobotRecord]  # S_i: robots as this robot knows them
    options: list[Option]  # A_i
    history: list[Turn] = []  # H_i
    current_room: int | None = None

    def others_locks(self) -> set[str]:
        return {g for r in self.robots if r.id != self.agent and r.alive for g in r.locks}


class Proposal(_S):
    """Ps_i: the member's answer."""

    locks: list[str]
    action: int  # a room id among the options
    thoughts: str = ""


class Response(_S):
    """The leader's answer to the asker."""

    action: int
    stance: Literal["support", "oppose"]
    locks: list[str]
    thoughts: str = ""


class Directive(_S):
    """The leader's decision for one other robot."""

    robot: int
    interrupt: bool
    action: int | None = None  # its new target room when interrupted
    locks: list[str] = []
    thoughts: str = ""


class Coordination(_S):
    """Re*: the leader's answer."""

    response: Response
    others: list[Directive] = []


class LeaderContext(_S):
    """Everything the leader prompt Pr*(Ps_i, P_g, S_g, G) is built from."""

    asker: int
    proposal: Proposal  # Ps_i
    goals: list[str]  # G
    progress: Progress  # P_g
    rooms: list[RoomRecord]  # S_g
    robots: list[RobotRecord]  # S_g
    asker_options: list[Option]  # the rooms the asker may be sent to

    def room(self, rid: int) -> RoomRecord | None:
        return next((r for r in self.rooms if r.id == rid), None)


def to_builtins(obj) -> object:
    return msgspec.to_builtins(obj)
