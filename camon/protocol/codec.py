"""The codec every message goes through: msgspec Structs as MessagePack.

Every message carries the schema version `v`, checked when it is decoded or
built; a payload that does not decode into the expected struct, or that has
another version, raises `MalformedMessage`, which receivers count, log and
drop. msgspec validates while decoding, so a receiver has one error to handle.
"""

from __future__ import annotations

from typing import Any, ClassVar, TypeVar, cast

import msgspec

SCHEMA_VERSION = 3


class MalformedMessage(ValueError):
    """A payload that is not a valid message of the expected type."""

    reason = "malformed"  # the word receivers count it under


class OversizeMessage(MalformedMessage):
    """A payload larger than its message kind may be: refused unread."""

    reason = "oversize"


class Message(msgspec.Struct, forbid_unknown_fields=False, kw_only=True):
    """The base of every message on the wire."""

    v: int = SCHEMA_VERSION
    # The largest payload of this kind a receiver reads (camon.protocol.bounds
    # says how the team's are sized); a larger one is refused before parsing.
    max_bytes: ClassVar[int] = 64 * 1024 * 1024

    def __post_init__(self) -> None:
        if self.v != SCHEMA_VERSION:
            raise ValueError(f"schema version {self.v}, expected {SCHEMA_VERSION}")


class Record(msgspec.Struct, kw_only=True, forbid_unknown_fields=False):
    """A part of a message (a room, a robot, an option): versioned with it."""


T = TypeVar("T", bound=Message)

_encoder = msgspec.msgpack.Encoder()
_decoders: dict[type, msgspec.msgpack.Decoder[Any]] = {}


def encode(msg: msgspec.Struct) -> bytes:
    return _encoder.encode(msg)


def decode(payload: bytes | bytearray | memoryview, kind: type[T]) -> T:
    """Decode and validate (types, ranges, the schema version); raises
    MalformedMessage on anything else (OversizeMessage over the kind's size)."""
    if len(payload) > kind.max_bytes:
        raise OversizeMessage(f"a {kind.__name__} of {len(payload)} bytes: the limit is {kind.max_bytes}")
    dec = _decoders.get(kind)
    if dec is None:
        dec = _decoders[kind] = msgspec.msgpack.Decoder(kind)
    try:
        return cast(T, dec.decode(payload))
    except (msgspec.DecodeError, msgspec.ValidationError) as e:
        raise MalformedMessage(f"not a valid {kind.__name__}: {e}") from e
