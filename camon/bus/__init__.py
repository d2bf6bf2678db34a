"""The one transport every process talks through: put, subscribe (an async
iterator), request, serve, liveliness. `ZenohBus` runs it over a Zenoh
session; `LocalBus` in one process, for tests, with the same robots
unchanged. Both count every message and byte by kind, and time every request.

Each process runs one asyncio event loop and everything here is called from
it. Zenoh delivers samples, queries and replies on its own threads, where
nothing may block or call Zenoh: there a callback only appends to the
bridge's list, and the first item of a batch schedules one drain in the loop
(never one `call_soon_threadsafe` per sample). Queries are answered by a
task and always dropped after the reply, so no asker waits for its timeout.
"""

from __future__ import annotations

import asyncio
import logging
from collections import Counter, defaultdict
from collections.abc import Awaitable, Callable
from dataclasses import dataclass, field
from typing import Any, Generic, NamedTuple, Protocol, TypeVar, cast

log = logging.getLogger("camon.bus")

T = TypeVar("T")


class Sample(NamedTuple):
    key: str  # relative to the team root
    payload: bytes


class Presence(NamedTuple):
    key: str  # a liveliness token's key, relative to the team root
    present: bool


@dataclass
class Reply:
    ok: bool
    payload: bytes
    key: str = ""


# A query's handler: (key asked, payload) -> (ok, reply); a reply of None
# means no reply from here (the query ends without one).
Answer = tuple[bool, bytes | None]
Server = Callable[[str, bytes], Awaitable[Answer]]


@dataclass
class BusStats:
    sent: Counter[str] = field(default_factory=Counter)  # messages by kind
    sent_bytes: Counter[str] = field(default_factory=Counter)
    received: Counter[str] = field(default_factory=Counter)
    received_bytes: Counter[str] = field(default_factory=Counter)
    request_ms: dict[str, list[float]] = field(default_factory=lambda: defaultdict(list))
    serve_ms: dict[str, list[float]] = field(default_factory=lambda: defaultdict(list))  # handler time

    def out(self, kind: str, n: int) -> None:
        self.sent[kind] += 1
        self.sent_bytes[kind] += n

    def inc(self, kind: str, n: int) -> None:
        self.received[kind] += 1
        self.received_bytes[kind] += n

    def mark(self) -> BusStats:
        """The counts so far, for `since` (a process that serves episode
        after episode reports each episode's own)."""
        return BusStats(Counter(self.sent), Counter(self.sent_bytes), Counter(self.received),
                        Counter(self.received_bytes))

    def since(self, mark: BusStats) -> BusStats:
        """The counts after `mark` (latencies are not kept apart)."""
        return BusStats(self.sent - mark.sent, self.sent_bytes - mark.sent_bytes, self.received - mark.received,
                        self.received_bytes - mark.received_bytes, self.request_ms, self.serve_ms)


_END = object()


class Subscription(Generic[T]):
    """What a subscription or a liveliness watch delivers, in order: `async
    for item in sub`, or `await sub.get(timeout)`. Ends when closed."""

    def __init__(self, closer: Callable[[], None] | None = None):
        self._q: asyncio.Queue[Any] = asyncio.Queue()  # items, and _END once closed
        self._closer = closer
        self._sink: tuple[asyncio.Queue[Any], str] | None = None
        self._handler: Callable[[T], None] | None = None
        self.closed = False

    def push(self, item: T) -> None:  # in the loop
        if self.closed:
            return
        if self._handler is not None:
            self._handler(item)
        elif self._sink is not None:
            self._sink[0].put_nowait((self._sink[1], item))
        else:
            self._q.put_nowait(item)

    def handle_with(self, handler: Callable[[T], None]) -> None:
        """From now on call `handler(item)` as each item arrives, in the
        loop, before anything that arrived after it is delivered anywhere:
        a message is handled before a later one is even queued (a leader's
        interrupt before the observation that follows it)."""
        while not self._q.empty():
            item = self._q.get_nowait()
            if item is not _END:
                handler(item)
        self._handler = handler

    def forward_to(self, inbox: asyncio.Queue[Any], tag: str) -> None:
        """From now on deliver every item as (tag, item) straight into
        `inbox`: several subscriptions merged into one queue, with no task
        in between (a robot's observations, its simulator's token, ...)."""
        while not self._q.empty():
            item = self._q.get_nowait()
            if item is not _END:
                inbox.put_nowait((tag, item))
        self._sink = (inbox, tag)

    def pending(self) -> int:
        return self._q.qsize()

    def __aiter__(self) -> Subscription[T]:
        return self

    async def __anext__(self) -> T:
        item = await self._q.get()
        if item is _END:
            self._q.put_nowait(_END)  # every later reader ends too
            raise StopAsyncIteration
        return cast(T, item)

    async def get(self, timeout: float | None = None) -> T | None:
        """The next item, or None after `timeout` seconds or once closed."""
        q = self._q
        if q.empty():
            # asyncio.timeout, not wait_for: no task per call (this is every
            # observation's path in a robot, every action's in the simulator).
            try:
                async with asyncio.timeout(timeout):
                    item = await q.get()
            except TimeoutError:
                return None
        else:
            item = q.get_nowait()
        if item is _END:
            self._q.put_nowait(_END)
            return None
        return cast(T, item)

    def close(self) -> None:
        if self.closed:
            return
        self.closed = True
        if self._closer is not None:
            try:
                self._closer()
            except Exception:  # already gone with the session
                pass
        self._q.put_nowait(_END)


class Handle:
    """A declared queryable or liveliness token: `close()` undeclares it."""

    def __init__(self, closer: Callable[[], None]):
        self._closer = closer
        self.closed = False

    def close(self) -> None:
        if not self.closed:
            self.closed = True
            try:
                self._closer()
            except Exception:  # already gone with the session
                pass


class Bus(Protocol):
    """The transport. Keys are relative to the team root (camon/<team>/)."""

    stats: BusStats
    root: str  # camon/<team>: what every key is relative to

    def put(self, key: str, payload: bytes, kind: str, *, lossy: bool = False) -> None:
        """Publish. `lossy`: a later message on the key supersedes this one
        (telemetry, frames; in realtime traffic and the score too), so for a
        peer that does not read (cut off and not yet noticed) it may be
        dropped rather than held, and it is not ordered with held messages.
        Held messages keep their order and must stay few."""
        ...

    def subscribe(self, key: str, kind: str) -> Subscription[Sample]: ...

    async def request(self, key: str, payload: bytes, kind: str, timeout: float = 2.0,
                      abandon: Callable[[], bool] | None = None,
                      enough: Callable[[Reply], bool] | None = None) -> list[Reply]:
        """Replies to a get. With `abandon`, a get that is still waiting ends
        as soon as abandon() says so (checked every 20 ms), with the replies
        that came by then. With `enough`, it ends at the first reply for which
        enough(reply) is true, with the replies that came by then, that one
        last: the other servers' answers are not waited for."""
        ...

    def serve(self, key: str, server: Server, kind: str) -> Handle: ...

    def token(self, key: str) -> Handle: ...

    def watch(self, pattern: str) -> Subscription[Presence]:
        """Liveliness tokens matching, those already there first, then changes."""
        ...

    async def alive(self, pattern: str, timeout: float = 1.0) -> list[str]:
        """The tokens matching, as of now. Over Zenoh a session that also
        watches the pattern may answer from its own view, which can miss a
        token declared in the last few milliseconds (seen: 1 get in 5 right
        after the watch saw the token): callers that wait for tokens poll."""
        ...

    def close(self) -> None: ...


def concrete(asked: str, served: str) -> str:
    """The key a reply goes out on: the asked key with each `*` part filled
    from the served key (`agent/*/status/0` served as `agent/1/status/*` is
    answered on `agent/1/status/0`), so that the reply names its replier
    and stays within the keys access control lets it answer on."""
    a, s = asked.split("/"), served.split("/")
    if len(a) != len(s) or "**" in a or "**" in s:
        return asked
    return "/".join(y if x == "*" else x for x, y in zip(a, s, strict=True))


from camon.bus.local import LocalBus  # noqa: E402 - the implementations build on what is above
from camon.bus.zenoh import ZenohBus  # noqa: E402

__all__ = ["Answer", "Bus", "BusStats", "Handle", "LocalBus", "Presence", "Reply", "Sample", "Server", "Subscription",
           "ZenohBus", "concrete"]
