"""The simulator's messages: the episode, observations, actions, the score, the frame."""

from __future__ import annotations

from typing import Literal, get_args

import numpy as np

from camon.protocol.codec import MalformedMessage, Message
from camon.protocol.settings import Camera

ActionName = Literal["forward", "left", "right", "found", "noop"]
Clock = Literal["lockstep", "realtime"]

HouseSize = Literal["small", "medium", "large"]
HOUSE_SIZES: tuple[str, ...] = get_args(HouseSize)


class EpisodeRequest(Message):
    """The query on sim/episode."""

    op: Literal["reset", "info", "observe"]
    seed: int = 0
    agents: int = 3
    goals: int = 3
    max_steps: int = 500
    clock: Clock | None = None
    robot: int = 0  # for observe
    house: HouseSize = "small"
    token: str = ""  # a reset's operator token, when the simulator has one (CAMON_OPERATOR_TOKEN)


class RoomInfo(Message):
    id: int
    type: str
    rect: tuple[float, float, float, float]


class EpisodeInfo(Message):
    episode: int
    seed: int
    agents: int
    goals: list[str]
    max_steps: int
    clock: Clock
    done: bool
    round: int
    bounds: tuple[float, float, float, float]
    rooms: list[RoomInfo]
    house: HouseSize = "small"
    camera: Camera | None = None  # the robots' camera (their images' size, field of view, depth range)


class ErrorReply(Message):
    error: str


class Action(Message):
    """A robot's action for its observation number `step`."""

    episode: int
    robot: int
    step: int
    action: ActionName


class Observation(Message):
    episode: int
    robot: int
    step: int
    x: float
    y: float
    yaw: float
    width: int
    height: int
    rgb: bytes  # uint8 HxWx3
    depth: bytes  # float32 HxW, metres
    semantic: bytes  # uint8 HxW category ids
    instance: bytes  # uint16 HxW instance ids
    collided: bool = False
    found: bool | None = None  # None: no `found` this step
    found_category: str | None = None
    done: bool = False

    def arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """rgb, depth, semantic, instance as NumPy arrays (read-only views)."""
        h, w = self.height, self.width
        try:
            return (
                np.frombuffer(self.rgb, np.uint8).reshape(h, w, 3),
                np.frombuffer(self.depth, np.float32).reshape(h, w),
                np.frombuffer(self.semantic, np.uint8).reshape(h, w),
                np.frombuffer(self.instance, np.uint16).reshape(h, w),
            )
        except ValueError as e:
            raise MalformedMessage(f"observation arrays do not match {w}x{h}: {e}") from e


class RobotScore(Message):
    id: int
    steps: int
    path_length: float
    collisions: int
    alive: bool
    x: float
    y: float
    yaw: float


class Score(Message):
    episode: int
    round: int
    done: bool
    goals: list[str]
    found: list[str]
    metrics: dict[str, float]
    robots: list[RobotScore]
    dropped: dict[str, int]


class Frame(Message):
    """The top-down plan with the robots, for the dashboard. A world point
    (x, y) is at pixel (margin + (x - x0) * px_per_m, height - margin -
    (y - y0) * px_per_m), so that a viewer can draw on it."""

    episode: int
    round: int
    jpeg: bytes
    x0: float = 0.0
    y0: float = 0.0
    px_per_m: float = 0.0
    margin: int = 0
    width: int = 0
    height: int = 0
