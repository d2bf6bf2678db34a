"""Bounded wire types: what a field of a team message may hold at all.

msgspec checks these while it decodes, so a NaN, an infinite or absurd
coordinate, a 20 MB description or a list of a million rooms is refused
before any receiver sees it (`MalformedMessage`, dropped and counted). A
message built here is clamped instead (see `clamp_text`): a long answer from
a real model must not make the robot's own messages unreadable to its team.

Each limit is what a real message needs times a margin of at least ten:
descriptions and thoughts are a sentence or two (the embedded planner's are
under 200 characters, a real model's under 1,000), a house is under 60 m
across, a team holds at most 64 robots and a house at most a few dozen
rooms. Each message kind also has a size limit of its own (`max_bytes` on
the message, checked by `decode` before anything is parsed).
"""

from __future__ import annotations

from typing import Annotated

import msgspec

COORD_MAX = 1_000.0  # metres from the house's origin: no house is near; finite, so no NaN
TEXT_MAX = 4_000  # characters of a description, thoughts or a reason
NAME_MAX = 64  # characters of a category, a room type, an organization
LIST_MAX = 1_024  # entries of a list of rooms, options, aliases
SMALL_LIST_MAX = 64  # entries of a list of goals, locks, robots, objects in a room
ID_MAX = 2**31  # room and robot ids

Coord = Annotated[float, msgspec.Meta(ge=-COORD_MAX, le=COORD_MAX)]
Point = tuple[Coord, Coord]
Share = Annotated[float, msgspec.Meta(ge=0.0, le=1.0)]
Metres = Annotated[float, msgspec.Meta(ge=0.0, le=1e6)]
Millis = Annotated[float, msgspec.Meta(ge=0.0, le=1e9)]
Text = Annotated[str, msgspec.Meta(max_length=TEXT_MAX)]
Name = Annotated[str, msgspec.Meta(max_length=NAME_MAX)]
Id = Annotated[int, msgspec.Meta(ge=0, lt=ID_MAX)]
Count = Annotated[int, msgspec.Meta(ge=0, lt=2**53)]
Names = Annotated[list[Name], msgspec.Meta(max_length=SMALL_LIST_MAX)]
Ids = Annotated[list[Id], msgspec.Meta(max_length=SMALL_LIST_MAX)]

def clamp_text(s: str, limit: int = TEXT_MAX) -> str:
    """A string cut to what a receiver accepts."""
    return s if len(s) <= limit else s[: limit - 1] + "…"
