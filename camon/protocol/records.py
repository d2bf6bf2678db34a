"""The parts of the team's messages: rooms, robots, options, a proposal and
the leader's response (the planners build their prompts from the same ones)."""

from __future__ import annotations

from typing import Literal

from camon.protocol.bounds import (
    Id,
    Ids,
    Metres,
    Name,
    Names,
    Point,
    Share,
    Text,
    clamp_text,
)
from camon.protocol.codec import Record


class RoomRecord(Record):
    """What the team knows of one room (S: the recorded states of rooms)."""

    id: Id
    type: Name  # the room-type guess: living_room, kitchen, ..., or "unknown"
    description: Text = ""
    explored: Share = 0.0  # share of the room's floor seen, 0..1
    objects: Names = []  # categories seen in it
    centroid: Point = (0.0, 0.0)
    explored_by: Ids = []  # robots that have been in it

    def __post_init__(self) -> None:
        self.description = clamp_text(self.description)  # a real model's long description still goes out


class RobotRecord(Record):
    """What the team knows of one robot."""

    id: Id
    position: Point = (0.0, 0.0)
    room: Id | None = None  # the room it stands in
    target: Id | None = None  # the room it is heading to
    locks: Names = []  # goals it has locked for itself
    alive: bool = True


class Option(Record):
    """One optional action A_i: a room the robot may go to."""

    room: Id
    type: Name
    description: Text = ""
    distance: Metres = 0.0  # metres along the robot's own map

    def __post_init__(self) -> None:
        self.description = clamp_text(self.description)


class Proposal(Record):
    """Ps_i: the member's answer."""

    locks: Names
    action: int  # a room id among the options
    thoughts: Text = ""

    def __post_init__(self) -> None:
        self.thoughts = clamp_text(self.thoughts)


class Response(Record, omit_defaults=True):
    """The leader's answer to the asker."""

    action: int
    stance: Literal["support", "oppose"]
    locks: Names
    thoughts: Text = ""
    # Where the room is, when the asker has no id of its own for it (a room
    # only teammates have seen): it goes there and maps it.
    point: Point | None = None

    def __post_init__(self) -> None:
        self.thoughts = clamp_text(self.thoughts)


class LlmCounts(Record):
    """One kind of language-model call of one robot (proposal, coordination,
    broadcast, description): calls, the prompt and answer tokens counted with
    the project's tokenizer (camon.planning.tokens), and, where a server
    answered with `usage`, the server's own figures beside them."""

    calls: int = 0
    prompt_tokens: int = 0
    completion_tokens: int = 0
    usage_calls: int = 0  # calls whose server reply carried `usage`
    usage_prompt_tokens: int = 0
    usage_completion_tokens: int = 0
    shortened: int = 0  # prompts shortened to fit --context-tokens
    over_budget: int = 0  # prompts still above --context-tokens with nothing left to drop

    def __post_init__(self) -> None:
        # Counts from another process: a negative or absurd one is refused with the message.
        for f in self.__struct_fields__:
            if not 0 <= getattr(self, f) < 2**53:
                raise ValueError(f"llm {f} = {getattr(self, f)}: out of range")
