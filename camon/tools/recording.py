"""The flight recorder's file: every put on a team's keys, in MCAP.

One channel per Zenoh key (the key is the topic), each message as JSON with
a JSON Schema made from its msgspec struct, so that Foxglove opens a
recording with no plugin. A message that does not decode as its kind, or
whose JSON would not give back the same bytes (a NaN, a foreign encoder),
goes on the same topic under the `camon.Raw` schema with its bytes as they
came: `read` gives back every payload byte for byte either way, which is
what `camon replay` feeds the dashboard.

Beside the team's channels, three in Foxglove's own schemas:
`/foxglove/plan` (the simulator's top-down frame, `foxglove.CompressedImage`),
`/foxglove/robots` (every robot's pose each round, `foxglove.PosesInFrame`)
and `/foxglove/log` (claims, finds, interrupts, the conversation and who
joined or left, `foxglove.Log`).
"""

from __future__ import annotations

import json
import math
import time
from collections import Counter
from collections.abc import Iterator
from dataclasses import dataclass
from typing import IO, Any

import msgspec
from mcap.exceptions import McapError
from mcap.records import Channel, DataEnd, Footer, Message, Metadata, Schema
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, Writer

from camon import __version__
from camon.protocol import (
    Action,
    Claim,
    Finding,
    Frame,
    Interrupt,
    Keys,
    Observation,
    Score,
    TeamKeys,
    Telemetry,
    decode,
    encode,
    wire_kind,
)

PROFILE = "camon"
# The structs of the kinds a team puts (queries are not seen by a subscriber).
KIND_TYPES: dict[str, type[Any]] = {  # msgspec Structs of camon.protocol
    "claim": Claim, "telemetry": Telemetry, "finding": Finding, "interrupt": Interrupt,
    "score": Score, "frame": Frame, "obs": Observation, "act": Action,
}
SIM_KINDS = ("obs", "score", "frame")
RAW = "camon.Raw"
ALIVE = "camon.Liveliness"
_B64 = {"type": "string", "contentEncoding": "base64"}
_TIME = {"type": "object", "properties": {"sec": {"type": "integer"}, "nsec": {"type": "integer"}}}
_VEC = {"type": "object", "properties": {a: {"type": "number"} for a in "xyz"}}
_QUAT = {"type": "object", "properties": {a: {"type": "number"} for a in "xyzw"}}
# Foxglove's schemas, the fields this recorder writes (names and types as
# Foxglove publishes them: it recognises a channel by the schema's name).
FOXGLOVE_SCHEMAS: dict[str, dict] = {
    "foxglove.CompressedImage": {"type": "object", "properties": {
        "timestamp": _TIME, "frame_id": {"type": "string"}, "data": _B64, "format": {"type": "string"}}},
    "foxglove.PosesInFrame": {"type": "object", "properties": {
        "timestamp": _TIME, "frame_id": {"type": "string"},
        "poses": {"type": "array", "items": {"type": "object", "properties": {"position": _VEC,
                                                                              "orientation": _QUAT}}}}},
    "foxglove.Log": {"type": "object", "properties": {
        "timestamp": _TIME, "level": {"type": "integer", "enum": [0, 1, 2, 3, 4, 5]}, "message": {"type": "string"},
        "name": {"type": "string"}, "file": {"type": "string"}, "line": {"type": "integer"}}},
}
LOG_INFO, LOG_WARNING = 2, 3
_json = msgspec.json.Encoder()
_json_decoders = {t: msgspec.json.Decoder(t) for t in KIND_TYPES.values()}


def struct_schema(t: type[msgspec.Struct]) -> dict:
    """A JSON Schema with "type": "object" at the top, as Foxglove wants it."""
    s = msgspec.json.schema(t)
    defs = s.get("$defs", {})
    return {**defs[t.__name__], "$defs": defs}


def sender_of(key: str) -> str:
    """Who put a message: "sim" for observations, scores and frames, else the robot id the key names."""
    kind = wire_kind(key)
    if kind in SIM_KINDS:
        return "sim"
    rid = Keys.robot_of(key) if kind == "act" else TeamKeys.sender(key)
    return "" if rid is None else str(rid)


def _stamp(t_ns: int) -> dict:
    return {"sec": t_ns // 1_000_000_000, "nsec": t_ns % 1_000_000_000}


class RecordingWriter:
    """Writes a team's messages to an MCAP file as they come (one thread).

    The file is valid up to the last flush at any moment: chunks are closed
    at least every `flush_s`, so a recorder that is killed loses at most that."""

    def __init__(self, out: str | IO[bytes], team: str, flush_s: float = 1.0, clock=time.monotonic):
        self._file = open(out, "wb") if isinstance(out, str) else out  # noqa: SIM115 (closed in close())
        self._own = isinstance(out, str)
        self._w = Writer(self._file, chunk_size=1 << 20, compression=CompressionType.LZ4)
        self._w.start(profile=PROFILE, library=f"camon {__version__}")
        self._w.add_metadata("camon", {"team": team, "version": __version__,
                                       "started": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())})
        self.team = team
        self.root = Keys(team).root
        self._schemas: dict[str, int] = {}
        self._channels: dict[tuple[str, str], int] = {}
        self._seq: Counter = Counter()
        self.counts: Counter = Counter()  # messages recorded, by kind
        self.raw: Counter = Counter()  # of them, recorded as they came (not decodable as their kind)
        self._clock = clock
        self._flush_s = flush_s
        self._flushed = clock()
        self._closed = False

    def _schema(self, name: str) -> int:
        sid = self._schemas.get(name)
        if sid is None:
            if name in FOXGLOVE_SCHEMAS:
                body = FOXGLOVE_SCHEMAS[name]
            elif name == RAW:
                body = {"type": "object", "properties": {"payload": _B64, "error": {"type": "string"}}}
            elif name == ALIVE:
                body = {"type": "object", "properties": {"present": {"type": "boolean"}}}
            else:
                body = struct_schema(next(t for t in KIND_TYPES.values() if f"camon.{t.__name__}" == name))
            sid = self._schemas[name] = self._w.register_schema(name, "jsonschema", json.dumps(body).encode())
        return sid

    def _write(self, topic: str, schema: str, data: bytes, t_ns: int, meta: dict[str, str] | None = None) -> None:
        cid = self._channels.get((topic, schema))
        if cid is None:
            cid = self._channels[(topic, schema)] = self._w.register_channel(
                topic, "json", self._schema(schema), meta or {})
        self._seq[cid] += 1
        self._w.add_message(cid, log_time=t_ns, data=data, publish_time=t_ns, sequence=self._seq[cid])

    def sample(self, key: str, payload: bytes, t_ns: int | None = None) -> None:
        """One put on `key` (absolute: camon/<team>/...), as it came."""
        t_ns = time.time_ns() if t_ns is None else t_ns
        kind = wire_kind(key)
        self.counts[kind] += 1
        meta = {"camon": "sample", "kind": kind, "sender": sender_of(key)}
        typ = KIND_TYPES.get(kind)
        msg = None
        error = f"no message kind is put on {key}"
        if typ is not None:
            try:
                msg = decode(payload, typ)
                data = _json.encode(msg)
                # Our own encoder's bytes, and no null that a NaN could have
                # become: the JSON gives them back (else see if it does).
                if (encode(msg) != payload or b"null" in data) and \
                        encode(_json_decoders[typ].decode(data)) != payload:
                    raise ValueError("its JSON does not give back the same bytes (a NaN, or another encoder)")
            except (ValueError, msgspec.MsgspecError) as e:
                msg, error = None, str(e)[:500]
        if msg is None:
            self.raw[kind] += 1
            self._write(key, RAW, _json.encode({"payload": payload, "error": error}), t_ns, meta)
        else:
            self._write(key, f"camon.{typ.__name__}", data, t_ns, meta)
            self._foxglove(kind, msg, t_ns)
        self._maybe_flush()

    def alive(self, key: str, present: bool, t_ns: int | None = None) -> None:
        """A liveliness token of camon/<team>/alive/... appeared or went."""
        t_ns = time.time_ns() if t_ns is None else t_ns
        self._write(key, ALIVE, _json.encode({"present": present}), t_ns, {"camon": "alive", "kind": "alive"})
        who = key.removeprefix(self.root + "/alive/").replace("agent/", "robot ")
        self._log(t_ns, who, f"{who} {'is up' if present else 'went away'}", LOG_INFO if present else LOG_WARNING)
        self._maybe_flush()

    def _log(self, t_ns: int, name: str, text: str, level: int = LOG_INFO) -> None:
        self._write("/foxglove/log", "foxglove.Log", _json.encode(
            {"timestamp": _stamp(t_ns), "level": level, "message": text, "name": name, "file": "", "line": 0}), t_ns)

    def _foxglove(self, kind: str, msg, t_ns: int) -> None:
        if kind == "frame":
            self._write("/foxglove/plan", "foxglove.CompressedImage", _json.encode(
                {"timestamp": _stamp(t_ns), "frame_id": "plan", "data": msg.jpeg, "format": "jpeg"}), t_ns)
        elif kind == "score":
            poses = [{"position": {"x": r.x, "y": r.y, "z": 0.0},
                      "orientation": {"x": 0.0, "y": 0.0, "z": math.sin(r.yaw / 2), "w": math.cos(r.yaw / 2)}}
                     for r in msg.robots if math.isfinite(r.x + r.y + r.yaw)]
            self._write("/foxglove/robots", "foxglove.PosesInFrame", _json.encode(
                {"timestamp": _stamp(t_ns), "frame_id": "house", "poses": poses}), t_ns)
        elif kind == "claim":
            self._log(t_ns, f"robot {msg.holder}",
                      f"robot {msg.holder} leads at epoch {msg.epoch} ({msg.why or 'claim'}, round {msg.round})")
        elif kind == "finding":
            self._log(t_ns, f"robot {msg.robot}", f"robot {msg.robot}: {msg.kind} {msg.category} (round {msg.round})")
        elif kind == "interrupt":
            self._log(t_ns, f"robot {msg.by}", f"leader {msg.by} to robot {msg.robot}: room {msg.room}. "
                                               f"{msg.thoughts}".strip())
        elif kind == "telemetry":
            for speaker, text in msg.turns_new:
                self._log(t_ns, speaker, text)

    def _maybe_flush(self) -> None:
        now = self._clock()
        if now - self._flushed >= self._flush_s:
            self._flushed = now
            self._w.flush()

    def close(self) -> None:
        """Write the summary and the footer: the file is then indexed."""
        if self._closed:
            return
        self._closed = True
        self._w.finish()
        if self._own:
            self._file.close()


@dataclass(frozen=True)
class Event:
    """One recorded put (`payload`) or liveliness change (`present`)."""

    t_ns: int
    key: str
    kind: str
    payload: bytes | None = None
    present: bool | None = None


@dataclass
class Recording:
    events: list[Event]
    team: str
    meta: dict[str, str]
    complete: bool  # the file ends with its footer; False: cut short (its writer was killed)
    error: str = ""  # why it ends early, when it does


def iter_events(path: str) -> Iterator[Event | Metadata | Footer | Exception]:
    """The team's events of a recording in file order, its metadata, and at
    the end its footer, or the error where the file stops being readable."""
    channels: dict[int, Channel] = {}
    schemas: dict[int, Schema] = {}
    with open(path, "rb") as f:
        try:
            for rec in StreamReader(f).records:
                if isinstance(rec, Schema):
                    schemas[rec.id] = rec
                elif isinstance(rec, Channel):
                    channels[rec.id] = rec
                elif isinstance(rec, Message):
                    ch = channels.get(rec.channel_id)
                    if ch is None or ch.metadata.get("camon") not in ("sample", "alive"):
                        continue
                    yield _event(rec, ch, schemas[ch.schema_id].name)
                elif isinstance(rec, Metadata | Footer):
                    yield rec
                elif isinstance(rec, DataEnd):
                    continue
        except (McapError, EOFError, ValueError, KeyError, msgspec.MsgspecError) as e:
            yield e


def _event(rec: Message, ch: Channel, schema: str) -> Event:
    kind = ch.metadata.get("kind", "")
    if ch.metadata["camon"] == "alive":
        return Event(rec.log_time, ch.topic, "alive", present=bool(json.loads(rec.data)["present"]))
    if schema == RAW:
        return Event(rec.log_time, ch.topic, kind, payload=msgspec.json.decode(rec.data, type=_Raw).payload)
    return Event(rec.log_time, ch.topic, kind, payload=encode(_json_decoders[KIND_TYPES[kind]].decode(rec.data)))


class _Raw(msgspec.Struct):
    payload: bytes
    error: str = ""


def read(path: str) -> Recording:
    """A whole recording: every event, and whether the file was closed."""
    events: list[Event] = []
    meta: dict[str, str] = {}
    complete, error = False, ""
    for item in iter_events(path):
        if isinstance(item, Event):
            events.append(item)
        elif isinstance(item, Metadata):
            if item.name == "camon":
                meta = dict(item.metadata)
        elif isinstance(item, Footer):
            complete = True
        else:
            error = f"{type(item).__name__}: {item}"
    if not meta:
        raise ValueError(f"{path} is not a camon recording (no camon metadata): {error or 'empty'}")
    return Recording(events, meta.get("team", "default"), meta, complete, error)
