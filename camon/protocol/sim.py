"""The simulator's messages: the episode, observations, actions, the score, the frame."""

from __future__ import annotations

from typing import Annotated, Any, Literal, get_args

import msgspec
import numpy as np
import zstandard

from camon.protocol.bounds import Coord
from camon.protocol.codec import MalformedMessage, Message
from camon.protocol.settings import Camera

ActionName = Literal["forward", "left", "right", "found", "noop"]
# Why a robot took a step (`Action.cause`), so that an episode's steps can be
# told apart by what they were spent on (`RobotScore.steps_by_cause`):
# walking a path, turning on it, looking around a room, approaching a goal
# and calling `found`, yielding to a teammate, recovering or backing off,
# holding still for the team (nothing left for this robot while teammates
# search on), idle (nothing it can reach). The simulator
# alone decides a collision (`collide_wall`, `collide_teammate`), whatever
# the robot said; a step with no cause (an environment's client) is `other`.
StepCause = Literal["path", "turn", "look", "approach", "yield", "recover", "hold", "idle", "other"]
STEP_CAUSES: tuple[str, ...] = (*get_args(StepCause), "collide_wall", "collide_teammate")
# A step's cause by its action alone, for a robot with no mode that says more.
ACTION_CAUSES: dict[str, StepCause] = {"forward": "path", "left": "turn", "right": "turn", "found": "approach",
                                       "noop": "idle"}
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
    # Lockstep only: the robots of a round take turns in id order (the next
    # one sees its observation once the one before has acted), so that the
    # team's messages happen in one order. None keeps the simulator's setting;
    # an environment that sends every robot's action at once turns it off.
    turns: bool | None = None
    # False: observations carry no colour image (`rgb` empty) and the
    # simulator renders only its label pass. A team that describes rooms from
    # labels uses no colour; a vision model or an environment's user does.
    rgb: bool = True
    # A reset's start poses (x, y, yaw), one per robot, in place of the
    # seed's: a scenario (two robots either side of a door). The operator's.
    starts: Annotated[list[tuple[Coord, Coord, Coord]], msgspec.Meta(max_length=64)] | None = None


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
    turns: bool = False  # lockstep in turns (EpisodeRequest.turns): the team protocol runs on rounds
    rgb: bool = True  # observations carry a colour image (EpisodeRequest.rgb)
    # The simulator's own Zenoh id when it is also the router (camon-sim's
    # default mode): a robot that loses that router has lost the simulator.
    router: str = ""

    @property
    def in_turns(self) -> bool:
        """Lockstep in turns: robots act on their turn's observation, and their team runs on rounds."""
        return self.clock == "lockstep" and self.turns


class ErrorReply(Message):
    error: str


class Action(Message):
    """A robot's action for its observation number `step`."""

    episode: int
    robot: int
    step: int
    action: ActionName
    cause: StepCause = "other"


# Images on the wire: depth in millimetres as uint16, and each image in a zstd
# frame of its own (level 1). Measured on the rendered houses at 320x240:
# 768 kB raw (depth as float32) to about 7 kB, 0.14 ms to pack and 0.07 ms to
# unpack all four; lz4 gave 43 kB in 0.20 ms. "raw" keeps the same layout
# uncompressed.
ImageCodec = Literal["raw", "zstd"]
_ZSTD_LEVEL = 1
_zc = zstandard.ZstdCompressor(level=_ZSTD_LEVEL)
_zd = zstandard.ZstdDecompressor()


def depth_to_mm(depth_m: np.ndarray) -> np.ndarray:
    out: np.ndarray = np.rint(np.clip(depth_m, 0.0, 65.535) * 1000.0).astype(np.uint16)
    return out


def mm_to_depth(mm: np.ndarray) -> np.ndarray:
    """Depth in float32 metres, as every robot (and the environments) read it."""
    return mm.astype(np.float32) / np.float32(1000.0)


def raw_observation_bytes(width: int, height: int) -> int:
    """The size of one observation's images unpacked, depth as float32 metres
    (what an observation cost before packing): the limit `bench sim` shows."""
    return width * height * (3 + 4 + 1 + 2)


class Observation(Message):
    episode: int
    robot: int
    step: int
    x: float
    y: float
    yaw: float
    width: int
    height: int
    rgb: bytes  # uint8 HxWx3; empty in an episode without colour (EpisodeInfo.rgb)
    depth: bytes  # uint16 HxW millimetres along the optical axis (0: no return)
    semantic: bytes  # uint8 HxW category ids
    instance: bytes  # uint16 HxW instance ids
    codec: ImageCodec = "zstd"  # how each of the four images is packed
    collided: bool = False
    found: bool | None = None  # None: no `found` this step
    found_category: str | None = None
    done: bool = False

    @classmethod
    def from_arrays(cls, rgb: np.ndarray | None, depth_m: np.ndarray, semantic: np.ndarray, instance: np.ndarray,
                    codec: ImageCodec = "zstd", **fields: Any) -> Observation:
        """Pack the images of one observation: rgb uint8 HxWx3 (None: no
        colour), depth in metres, semantic and instance ids."""
        h, w = depth_m.shape
        mm = depth_to_mm(depth_m)
        images = [np.ascontiguousarray(a, t).tobytes()
                  for a, t in ((mm, np.uint16), (semantic, np.uint8), (instance, np.uint16))]
        images.insert(0, b"" if rgb is None else np.ascontiguousarray(rgb, np.uint8).tobytes())
        if codec == "zstd":
            images = [_zc.compress(b) if b else b for b in images]
        return cls(width=w, height=h, rgb=images[0], depth=images[1], semantic=images[2], instance=images[3],
                   codec=codec, **fields)

    def arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """rgb (black without colour), depth (float32 metres), semantic,
        instance as NumPy arrays."""
        h, w = self.height, self.width
        if not (0 < w <= 4096 and 0 < h <= 4096):
            raise MalformedMessage(f"observation of {w}x{h} pixels")
        sizes = (h * w * 3, h * w * 2, h * w, h * w * 2)
        images = [self.rgb or bytes(sizes[0]), self.depth, self.semantic, self.instance]
        if self.codec == "zstd":
            images = [images[0] if not self.rgb else _unpack(images[0], sizes[0])] + \
                [_unpack(b, n) for b, n in zip(images[1:], sizes[1:], strict=True)]
        try:
            return (
                np.frombuffer(images[0], np.uint8).reshape(h, w, 3),
                mm_to_depth(np.frombuffer(images[1], np.uint16).reshape(h, w)),
                np.frombuffer(images[2], np.uint8).reshape(h, w),
                np.frombuffer(images[3], np.uint16).reshape(h, w),
            )
        except ValueError as e:
            raise MalformedMessage(f"observation arrays do not match {w}x{h}: {e}") from e


def _unpack(frame: bytes, size: int) -> bytes:
    """One zstd frame that must hold exactly `size` bytes: a frame that says
    otherwise (or nothing) is refused before anything is unpacked."""
    try:
        if zstandard.frame_content_size(frame) != size:
            raise MalformedMessage(f"an image frame that does not hold {size} bytes")
        return _zd.decompress(frame, max_output_size=size)
    except zstandard.ZstdError as e:
        raise MalformedMessage(f"an image that does not unpack: {e}") from e


class RobotScore(Message):
    id: int
    steps: int
    path_length: float
    collisions: int
    alive: bool
    x: float
    y: float
    yaw: float
    # Every step the robot took under one cause (STEP_CAUSES): they add up to `steps`.
    steps_by_cause: dict[str, int] = {}
    teammate_collisions: int = 0  # of `collisions`, the forward steps blocked by a teammate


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
