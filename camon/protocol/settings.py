"""Settings every process shares: the organizations, the planner and
describer backends, the robot's size. One place, so that the simulator, the
robot, the launcher and the command lines cannot disagree."""

from __future__ import annotations

import math
from enum import StrEnum
from typing import Self

import msgspec


class _Choice(StrEnum):
    @classmethod
    def parse(cls, text: str) -> Self:
        """The member named `text`; a ValueError that lists the choices otherwise."""
        try:
            return cls(text)
        except ValueError:
            raise ValueError(f"unknown {(cls.__doc__ or cls.__name__).split(':')[0].lower()} {text!r}; expected one of "
                             f"{', '.join(cls.choices())}") from None

    @classmethod
    def choices(cls) -> tuple[str, ...]:
        return tuple(m.value for m in cls)


class Organization(_Choice):
    """Organization: how a team decides (the paper's CAMON and its baselines)."""

    CAMON = "camon"  # comm-triggered dynamic leader
    FIXED_LEADER = "fixed-leader"  # robot 0 decides for everyone
    BROADCAST = "broadcast"  # everyone asks everyone
    INDEPENDENT = "independent"  # no messages at all


class PlannerName(_Choice):
    """Planner: the backend that writes proposals and coordinations."""

    COMMONSENSE = "commonsense"
    OPENAI = "openai"


class DescriberName(_Choice):
    """Describer: the backend that describes rooms."""

    SEMANTIC = "semantic"
    OPENAI = "openai"


ROBOT_RADIUS = 0.18  # metres: the simulator's collisions and the robot's planning share it
# A room with this share of its floor seen counts as searched, for the robot
# that searches it and for the leader that sends robots there: the large
# goal categories are in view well before the last corners are.
SEARCHED = 0.75


class Camera(msgspec.Struct, frozen=True, kw_only=True, forbid_unknown_fields=False):
    """The robots' camera: what the simulator renders and what the robot maps
    with, one model (it travels in `EpisodeInfo`)."""

    width: int = 320
    height: int = 240
    hfov_deg: float = 79.0
    camera_height: float = 0.88  # metres above the floor
    depth_min: float = 0.5  # nearer than this reads 0 (no return)
    depth_max: float = 5.0  # farther is clipped to this

    @property
    def fx(self) -> float:
        """The focal length in pixels."""
        return (self.width / 2) / math.tan(math.radians(self.hfov_deg) / 2)


def robot_seed(seed: int, robot: int) -> int:
    """The seed of robot `robot`'s own random choices in an episode of `seed`:
    one rule for every policy, so that a hand-started robot draws the same."""
    return seed + 1000 * robot


MAX_ROBOTS = 64
MAX_GOALS = 8


def check_episode(*, agents: int, seed: int, goals: int, max_steps: int, house: str) -> None:
    """What every episode must be, whoever asks for it (`camon run`, `camon
    eval`, `camon-sim --seed`, `camon solo`): a ValueError naming the flag."""
    from camon.protocol.sim import HOUSE_SIZES

    if not 1 <= agents <= MAX_ROBOTS:
        raise ValueError(f"--agents must be 1..{MAX_ROBOTS}, got {agents}")
    if seed < 0:
        raise ValueError(f"--seed must be >= 0, got {seed}")
    if not 1 <= goals <= MAX_GOALS:
        raise ValueError(f"--goals must be 1..{MAX_GOALS}, got {goals}")
    if max_steps < 1:
        raise ValueError(f"--max-steps must be positive, got {max_steps}")
    if house not in HOUSE_SIZES:
        raise ValueError(f"--house must be one of {', '.join(HOUSE_SIZES)}, got {house!r}")
