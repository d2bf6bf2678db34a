"""Wire messages and keys: typed msgspec Structs, MessagePack on the wire.

Every message carries the schema version `v`; a payload that does not decode
into the expected struct, or that has another version, raises
`MalformedMessage`, which receivers count, log and drop.
"""

from __future__ import annotations

from typing import Literal, TypeVar, get_args

import msgspec
import numpy as np

SCHEMA_VERSION = 1

ActionName = Literal["forward", "left", "right", "found", "noop"]
Clock = Literal["lockstep", "realtime"]


class MalformedMessage(ValueError):
    """A payload that is not a valid message of the expected type."""


class _Msg(msgspec.Struct, forbid_unknown_fields=False, kw_only=True):
    v: int = SCHEMA_VERSION


# ------------------------------------------------------------------ keys


class Keys:
    """The keyspace of one team: every key starts with camon/<team>/."""

    def __init__(self, team: str = "default"):
        if not team or any(c in team for c in "/*$#?") or team.strip() != team:
            raise ValueError(f"invalid team name {team!r}: use letters, digits, '-' or '_'")
        self.team = team
        self.root = f"camon/{team}"

    @property
    def episode(self) -> str:
        return f"{self.root}/sim/episode"

    @property
    def score(self) -> str:
        return f"{self.root}/sim/score"

    @property
    def frame(self) -> str:
        return f"{self.root}/sim/frame"

    @property
    def alive_sim(self) -> str:
        return f"{self.root}/alive/sim"

    def alive_agent(self, rid: int | str = "*") -> str:
        return f"{self.root}/alive/agent/{rid}"

    def act(self, rid: int | str = "*") -> str:
        return f"{self.root}/agent/{rid}/act"

    def obs(self, rid: int | str) -> str:
        return f"{self.root}/agent/{rid}/obs"

    @property
    def reset(self) -> str:
        return f"{self.root}/sim/reset"

    def observe(self, rid: int | str = "*") -> str:
        return f"{self.root}/agent/{rid}/observe"

    @staticmethod
    def robot_of(key: str) -> int | None:
        """The robot id in a key like .../agent/<id>/act or .../alive/agent/<id>."""
        parts = str(key).split("/")
        for i, p in enumerate(parts[:-1]):
            if p == "agent":
                try:
                    return int(parts[i + 1])
                except ValueError:
                    return None
        return None


# Team keys relative to the root, as the bus names them. Whoever puts or
# asks names itself as the last part of the key, so that a router's access
# control (deploy/secure/) can let robot N write only under keys ending in N:
# the identity comes from the transport, and receivers check it against the
# payload.


class TeamKeys:
    CLAIMS = "leader/claim/*"
    LEADER_ASKS = "leader/ask/*"

    @staticmethod
    def claim(holder: int) -> str:
        return f"leader/claim/{holder}"

    @staticmethod
    def leader_ask(asker: int) -> str:
        return f"leader/ask/{asker}"

    @staticmethod
    def ask(target: int | str, asker: int | str) -> str:
        """A direct ask: a recovery, the fixed leader, a broadcast round."""
        return f"agent/{target}/ask/{asker}"

    @staticmethod
    def status(target: int | str, asker: int | str) -> str:
        return f"agent/{target}/status/{asker}"

    @staticmethod
    def interrupt(target: int | str, sender: int | str) -> str:
        return f"agent/{target}/interrupt/{sender}"

    @staticmethod
    def telemetry(robot: int | str) -> str:
        return f"telemetry/{robot}"

    @staticmethod
    def sender(key: str) -> int | None:
        """The id a key ends with (the party that put or asked), or None."""
        last = str(key).rsplit("/", 1)[-1]
        return int(last) if last.isdigit() and len(last) < 6 else None


# ------------------------------------------------------------------ simulator


HouseSize = Literal["small", "medium", "large"]
HOUSE_SIZES: tuple[str, ...] = get_args(HouseSize)


class EpisodeRequest(_Msg):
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


class RoomInfo(_Msg):
    id: int
    type: str
    rect: tuple[float, float, float, float]


class EpisodeInfo(_Msg):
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


class ErrorReply(_Msg):
    error: str


class Action(_Msg):
    """A robot's action for its observation number `step`."""

    episode: int
    robot: int
    step: int
    action: ActionName


class Observation(_Msg):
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


class RobotScore(_Msg):
    id: int
    steps: int
    path_length: float
    collisions: int
    alive: bool
    x: float
    y: float
    yaw: float


class Score(_Msg):
    episode: int
    round: int
    done: bool
    goals: list[str]
    found: list[str]
    metrics: dict[str, float]
    robots: list[RobotScore]
    dropped: dict[str, int]


class Frame(_Msg):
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


def wire_kind(key: str) -> str:
    """The kind of a message from its key (camon/<team>/...)."""
    parts = key.split("/")[2:]
    if not parts:
        return "other"
    if parts[0] == "agent" and len(parts) >= 3:
        return parts[2]  # obs, act, interrupt
    if parts[0] == "leader":
        return "claim" if len(parts) >= 2 and parts[1] == "claim" else "leader"
    if parts[0] == "sim" and len(parts) >= 2:
        return parts[1]  # score, frame
    return parts[0]  # telemetry, alive



# ------------------------------------------------------------------ codec

T = TypeVar("T", bound=_Msg)

_encoder = msgspec.msgpack.Encoder()
_decoders: dict[type, msgspec.msgpack.Decoder] = {}


def encode(msg: _Msg) -> bytes:
    return _encoder.encode(msg)


def decode(payload: bytes | bytearray | memoryview, kind: type[T]) -> T:
    """Decode and validate; raises MalformedMessage on anything else."""
    dec = _decoders.get(kind)
    if dec is None:
        dec = _decoders[kind] = msgspec.msgpack.Decoder(kind)
    try:
        msg = dec.decode(payload)
    except (msgspec.DecodeError, msgspec.ValidationError) as e:
        raise MalformedMessage(f"not a valid {kind.__name__}: {e}") from e
    if msg.v != SCHEMA_VERSION:
        raise MalformedMessage(f"{kind.__name__} of schema version {msg.v}, expected {SCHEMA_VERSION}")
    return msg
