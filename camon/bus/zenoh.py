"""The bus over a Zenoh session: Zenoh's callback threads bridged into the
process's asyncio loop in batches. With the Zenoh configuration (`zconf`), the
only module of the runtime that imports zenoh."""

from __future__ import annotations

import asyncio
import logging
import threading
import time
from collections.abc import Callable, Coroutine
from typing import TYPE_CHECKING, Any

from camon.bus import BusStats, Handle, Presence, Reply, Sample, Server, Subscription, concrete

if TYPE_CHECKING:
    import zenoh

log = logging.getLogger("camon.bus")
# The error reply Zenoh itself gives a get that a matching queryable did not
# answer in time: no reply at all to the bus's users, not a bad one (it was
# counted as a malformed answer, and read as "the simulator refused: Timeout").
_TIMED_OUT = b"Timeout"


class _Bridge:
    """Zenoh's threads to the loop, in batches."""

    def __init__(self, loop: asyncio.AbstractEventLoop):
        self._loop = loop
        self._items: list[tuple[Callable[..., None], tuple[Any, ...]]] = []
        self._lock = threading.Lock()
        self._scheduled = False
        self.batches = 0
        self.items = 0

    def push(self, fn: Callable[..., None], *args: Any) -> None:  # any thread
        with self._lock:
            self._items.append((fn, args))
            if self._scheduled:
                return
            self._scheduled = True
        try:
            self._loop.call_soon_threadsafe(self._drain)
        except RuntimeError:  # the loop is closed: the process is ending
            pass

    def _drain(self) -> None:  # the loop
        with self._lock:
            items, self._items = self._items, []
            self._scheduled = False
        self.batches += 1
        self.items += len(items)
        for fn, args in items:
            try:
                fn(*args)
            except Exception:  # a bad delivery must not stop the others
                log.exception("delivery failed")


class ZenohBus:
    """The bus over a Zenoh session; build it inside the process's running loop."""

    def __init__(self, session: zenoh.Session, root: str):
        import zenoh

        self._z = zenoh
        self.session = session
        self.root = root.rstrip("/")
        self.stats = BusStats()
        self._loop = asyncio.get_running_loop()
        self.bridge = _Bridge(self._loop)
        self._pubs: dict[tuple[str, bool], zenoh.Publisher] = {}
        self._open: list[Subscription[Any] | Handle] = []
        self._tasks: set[asyncio.Task[None]] = set()

    def _k(self, key: str) -> str:
        return f"{self.root}/{key}"

    def _rel(self, key: str) -> str:
        return key[len(self.root) + 1:] if key.startswith(self.root + "/") else key

    def _cb(self, fn: Callable[[Any], None], drop: Callable[[], None] | None = None) -> Any:
        return self._z.handlers.Callback(fn, drop, indirect=False)

    def put(self, key: str, payload: bytes, kind: str, *, lossy: bool = False) -> None:
        pub = self._pubs.get((key, lossy))
        if pub is None:
            z = self._z
            # A router holds a blocking message for a peer whose queue is
            # full (a cut link, before its lease ends) and meanwhile forwards
            # nothing for anyone, for up to 5 s: the frequent, superseded
            # messages are dropped for such a peer instead, and go in a
            # queue of their own, so the few held ones always find room.
            pub = self._pubs[(key, lossy)] = self.session.declare_publisher(
                self._k(key), congestion_control=z.CongestionControl.DROP if lossy else z.CongestionControl.BLOCK,
                priority=z.Priority.DATA_LOW if lossy else z.Priority.DATA)
        pub.put(payload)
        self.stats.out(kind, len(payload))

    def subscribe(self, key: str, kind: str) -> Subscription[Sample]:
        sub: Subscription[Sample] = Subscription()
        stats, push, rel = self.stats, self.bridge.push, self._rel

        def deliver(k: str, data: bytes) -> None:  # the loop
            stats.inc(kind, len(data))
            sub.push(Sample(rel(k), data))

        def on_sample(s: zenoh.Sample) -> None:  # Zenoh's thread: hand over, nothing else
            push(deliver, str(s.key_expr), s.payload.to_bytes())

        z = self.session.declare_subscriber(self._k(key), self._cb(on_sample))
        sub._closer = z.undeclare
        self._open.append(sub)
        return sub

    async def request(self, key: str, payload: bytes, kind: str, timeout: float = 2.0,
                      abandon: Callable[[], bool] | None = None,
                      enough: Callable[[Reply], bool] | None = None) -> list[Reply]:
        t0 = time.perf_counter()
        self.stats.out(kind, len(payload))
        # Zenoh's thread collects the replies and the loop hears once, at the
        # end of the get: one crossing per request, whatever the replies.
        # With `enough` the loop hears each reply, to end at the one it wants.
        replies: list[Reply] = []
        done = self._loop.create_future()
        rel, push = self._rel, self.bridge.push

        def arrived(reply: Reply) -> None:  # the loop
            if not done.done():
                replies.append(reply)
                if enough is not None and enough(reply):
                    done.set_result(None)

        def on_reply(r: zenoh.Reply) -> None:  # Zenoh's thread
            if r.ok is not None:
                reply = Reply(True, r.ok.payload.to_bytes(), rel(str(r.ok.key_expr)))
            elif r.err is not None and (err := r.err.payload.to_bytes()) != _TIMED_OUT:
                reply = Reply(False, err)
            else:
                return
            if enough is None:
                replies.append(reply)
            else:
                push(arrived, reply)

        # No consolidation: Zenoh's default keeps one reply per key, and two
        # robots answering an ask on the leader key (the old holder's
        # redirect, the new one's grant) answer on the same key; the grant
        # was lost so, and the team's leader key went silent until the
        # grant was taken back.
        self.session.get(self._k(key), payload=payload, timeout=timeout,
                         consolidation=self._z.ConsolidationMode.NONE,
                         handler=self._cb(on_reply, lambda: self.bridge.push(_settle, done)))
        out = await _until_done(self._loop, done, replies, abandon)
        if out is None:
            self.stats.inc(kind + "_abandoned", 0)
        # A copy: the get may go on meanwhile (abandoned, or ended by `enough`).
        out = list(replies)
        for r in out:
            self.stats.inc(kind + "_reply", len(r.payload))
        self.stats.request_ms[kind].append((time.perf_counter() - t0) * 1000)
        return out

    def serve(self, key: str, server: Server, kind: str) -> Handle:
        push = self.bridge.push

        def on_query(q: zenoh.Query) -> None:  # Zenoh's thread
            push(self._on_query, q, q.payload.to_bytes() if q.payload is not None else b"", server, kind, key)

        z = self.session.declare_queryable(self._k(key), self._cb(on_query))
        h = Handle(z.undeclare)
        self._open.append(h)
        return h

    def _on_query(self, q: zenoh.Query, data: bytes, server: Server, kind: str, served: str) -> None:  # the loop
        self.stats.inc(kind, len(data))
        task = _start_eagerly(self._loop, self._answer(q, data, server, kind, served))
        if task is not None:
            self._tasks.add(task)
            task.add_done_callback(self._tasks.discard)

    async def _answer(self, q: zenoh.Query, data: bytes, server: Server, kind: str, served: str) -> None:
        t0 = time.perf_counter()
        asked = self._rel(str(q.key_expr))
        try:
            try:
                ok, reply = await server(asked, data)
            except Exception as e:  # a bad request gets an error reply, never a crash
                log.exception("serving %s failed", asked)
                ok, reply = False, f"server error: {e}".encode()
            self.stats.serve_ms[kind].append((time.perf_counter() - t0) * 1000)
            if reply is not None:
                if ok:
                    q.reply(self._k(concrete(asked, served)), reply)
                else:
                    q.reply_err(reply)
                self.stats.out(kind + "_reply", len(reply))
        finally:
            q.drop()  # type: ignore[no-untyped-call]  # the asker never waits for its timeout

    def token(self, key: str) -> Handle:
        t = self.session.liveliness().declare_token(self._k(key))
        h = Handle(t.undeclare)
        self._open.append(h)
        return h

    def watch(self, pattern: str) -> Subscription[Presence]:
        sub: Subscription[Presence] = Subscription()
        push, rel, put_kind = self.bridge.push, self._rel, self._z.SampleKind.PUT

        def cb(s: zenoh.Sample) -> None:  # Zenoh's thread
            push(sub.push, Presence(rel(str(s.key_expr)), s.kind == put_kind))

        z = self.session.liveliness().declare_subscriber(self._k(pattern), self._cb(cb), history=True)
        sub._closer = z.undeclare
        self._open.append(sub)
        return sub

    async def alive(self, pattern: str, timeout: float = 1.0) -> list[str]:
        keys: list[str] = []
        done = self._loop.create_future()
        rel = self._rel

        def on_reply(r: zenoh.Reply) -> None:  # Zenoh's thread
            if r.ok is not None:
                keys.append(rel(str(r.ok.key_expr)))

        self.session.liveliness().get(self._k(pattern), timeout=timeout,
                                      handler=self._cb(on_reply, lambda: self.bridge.push(_settle, done)))
        await done
        return keys

    def close(self) -> None:
        for h in self._open:
            h.close()
        self._open.clear()
        for p in self._pubs.values():
            try:
                p.undeclare()  # type: ignore[no-untyped-call]
            except Exception:
                pass
        self._pubs.clear()
        for t in list(self._tasks):
            t.cancel()


def _start_eagerly(loop: asyncio.AbstractEventLoop, coro: Coroutine[Any, Any, Any]) -> asyncio.Task[Any] | None:
    """Run a coroutine now, up to its first suspension, and the rest as a
    task (Python 3.12's eager tasks, by hand for 3.11): an answer that awaits
    nothing pending (the embedded planners, status) goes out from this loop
    iteration instead of the next, about 60 us sooner per query here."""
    try:
        first = coro.send(None)
    except StopIteration:
        return None
    return loop.create_task(_resume(coro, first))


async def _resume(coro: Coroutine[Any, Any, Any], waiting: Any) -> Any:
    """Drive a started coroutine on: wait for what it yielded (a future, or
    None for a bare yield), then send it on, as a task would; its result."""
    try:
        while True:
            if waiting is None:
                await asyncio.sleep(0)
            else:
                waiting._asyncio_future_blocking = False
                await asyncio.wait([waiting])  # its outcome is the coroutine's to read
            try:
                waiting = coro.send(None)
            except StopIteration as e:
                return e.value
    finally:
        coro.close()  # cancelled: its finally clauses still run (the query is dropped)


def _settle(done: asyncio.Future[Any]) -> None:
    if not done.done():
        done.set_result(None)


async def _until_done(loop: asyncio.AbstractEventLoop, done: asyncio.Future[Any], replies: list[Reply],
                      abandon: Callable[[], bool] | None) -> list[Reply] | None:
    """The replies once the get ends; None if `abandon()` turned true first
    (checked every 20 ms while the get lasts)."""
    if abandon is None:
        await done
        return replies
    check: asyncio.TimerHandle | None = None

    def poll() -> None:
        nonlocal check
        if done.done():
            return
        if abandon():
            done.set_result("abandoned")
            return
        check = loop.call_later(0.02, poll)

    check = loop.call_later(0.02, poll)
    try:
        return None if await done == "abandoned" else replies
    finally:
        check.cancel()
