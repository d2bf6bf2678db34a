"""The typed state the prompts are built from, and the answers they ask for.

Names follow the paper: a member's proposal Ps_i = LLM(Pr(i, P_i, S_i, G, H_i,
A_i)); the leader's coordination Re* = LLM(Pr*(Ps_i, P_g, S_g, G)). These are
msgspec Structs so that the runtime can carry them over Zenoh unchanged.
"""

from __future__ import annotations

import msgspec

from camon.protocol.records import Option, Proposal, Response, RobotRecord, RoomRecord

__all__ = ["Coordination", "Directive", "LeaderContext", "MemberContext", "Option", "Progress", "Proposal",
           "Response", "RobotRecord", "RoomRecord", "Turn", "to_builtins"]


class _S(msgspec.Struct, kw_only=True, forbid_unknown_fields=False):
    pass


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
