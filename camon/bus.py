"""The narrow interface a robot's logic talks to: publish, subscribe,
request, serve, liveliness. `ZenohBus` runs it over a Zenoh session;
`LocalBus` in one process, for unit tests. Both count every message and
byte by kind, and time every request.

Zenoh's callbacks run on Zenoh's own threads, where nothing may block or call
Zenoh: handlers here only put work on queues. Queries are answered from a
server thread and always dropped after the reply, so no asker waits for its
full timeout.
"""

from __future__ import annotations

import logging
import queue
import threading
import time
from collections import Counter, defaultdict
from collections.abc import Callable
from dataclasses import dataclass, field

Handler = Callable[[str, bytes], None]  # (key, payload)
# (key, payload) -> (ok, reply) or (ok, reply, then): `then` runs after the reply is sent
Server = Callable[[str, bytes], tuple]  # (ok, reply bytes or None for no reply, [a follow-up to run after])


@dataclass
class Reply:
    ok: bool
    payload: bytes
    key: str = ""


@dataclass
class BusStats:
    sent: Counter = field(default_factory=Counter)  # messages by kind
    sent_bytes: Counter = field(default_factory=Counter)
    received: Counter = field(default_factory=Counter)
    received_bytes: Counter = field(default_factory=Counter)
    request_ms: dict[str, list[float]] = field(default_factory=lambda: defaultdict(list))
    serve_ms: dict[str, list[float]] = field(default_factory=lambda: defaultdict(list))  # handler time

    def out(self, kind: str, n: int) -> None:
        self.sent[kind] += 1
        self.sent_bytes[kind] += n

    def inc(self, kind: str, n: int) -> None:
        self.received[kind] += 1
        self.received_bytes[kind] += n


class Bus:
    """The interface. Keys are relative to the team root (camon/<team>/)."""

    stats: BusStats

    def publish(self, key: str, payload: bytes, kind: str) -> None: ...
    def subscribe(self, key: str, handler: Handler, kind: str) -> object: ...
    def request(self, key: str, payload: bytes, kind: str, timeout: float = 2.0,
                abandon: Callable[[], bool] | None = None) -> list[Reply]:
        """Replies to a get. With `abandon`, a get that is still waiting ends
        as soon as abandon() says so (the replier's token went)."""
    def serve(self, key: str, server: Server, kind: str) -> object: ...
    def later(self, fn: Callable[[], None]) -> None:
        """Run fn soon on the bus's own thread, in the order given, after
        the requests queued before it."""
    def token(self, key: str) -> object: ...
    def alive(self, pattern: str, timeout: float = 1.0) -> list[str]: ...
    def watch_alive(self, pattern: str, on_change: Callable[[str, bool], None]) -> object | None: ...
    def undeclare(self, handle: object) -> None: ...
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


class ZenohBus(Bus):
    def __init__(self, session, root: str):
        import zenoh

        self._z = zenoh
        self.session = session
        self.root = root.rstrip("/")
        self.stats = BusStats()
        self._pubs: dict[str, object] = {}
        self._jobs: queue.SimpleQueue = queue.SimpleQueue()
        self._servers: dict[object, Server] = {}
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._serve_loop, name="bus-server", daemon=True)
        self._thread.start()
        self._handles: list = []

    def _k(self, key: str) -> str:
        return f"{self.root}/{key}"

    def _rel(self, key: str) -> str:
        return key[len(self.root) + 1:] if key.startswith(self.root + "/") else key

    def publish(self, key: str, payload: bytes, kind: str) -> None:
        pub = self._pubs.get(key)
        if pub is None:
            pub = self._pubs[key] = self.session.declare_publisher(
                self._k(key), congestion_control=self._z.CongestionControl.BLOCK)
        pub.put(payload)
        self.stats.out(kind, len(payload))

    def subscribe(self, key: str, handler: Handler, kind: str) -> object:
        q: queue.SimpleQueue = queue.SimpleQueue()
        stats = self.stats

        def on_sample(s) -> None:  # Zenoh's thread: count and hand over, nothing else
            data = s.payload.to_bytes()
            stats.inc(kind, len(data))
            q.put((self._rel(str(s.key_expr)), data))

        sub = self.session.declare_subscriber(self._k(key), self._z.handlers.Callback(on_sample, None,
                                                                                     indirect=False))
        worker = threading.Thread(target=self._dispatch, args=(q, handler), name=f"sub-{kind}", daemon=True)
        worker.start()
        self._handles.append(sub)
        return sub

    def _dispatch(self, q: queue.SimpleQueue, handler: Handler) -> None:
        while not self._stop.is_set():
            try:
                key, data = q.get(timeout=0.2)
            except queue.Empty:
                continue
            try:
                handler(key, data)
            except Exception:  # a bad message must not stop the robot
                logging.getLogger("camon.bus").exception("handler failed on %s", key)

    def request(self, key: str, payload: bytes, kind: str, timeout: float = 2.0,
                abandon: Callable[[], bool] | None = None) -> list[Reply]:
        t0 = time.perf_counter()
        self.stats.out(kind, len(payload))
        out = []
        if abandon is None:
            replies = self.session.get(self._k(key), payload=payload, timeout=timeout)
        else:
            replies = self._abandonable(key, payload, timeout, abandon, kind)
        for r in replies:
            if r.ok is not None:
                data = r.ok.payload.to_bytes()
                out.append(Reply(True, data, self._rel(str(r.ok.key_expr))))
            else:
                data = r.err.payload.to_bytes()
                out.append(Reply(False, data))
            self.stats.inc(kind + "_reply", len(data))
        self.stats.request_ms[kind].append((time.perf_counter() - t0) * 1000)
        return out

    def _abandonable(self, key: str, payload: bytes, timeout: float, abandon: Callable[[], bool], kind: str):
        """The replies of a get, given up when abandon() turns true (checked
        every 20 ms while none comes). Zenoh's thread only queues the replies,
        and the end of the get; no polling, so a healthy ask costs nothing more."""
        q: queue.SimpleQueue = queue.SimpleQueue()
        end = object()
        self.session.get(self._k(key), payload=payload, timeout=timeout,
                         handler=self._z.handlers.Callback(q.put, lambda: q.put(end), indirect=False))
        while True:
            try:
                r = q.get(timeout=0.02)
            except queue.Empty:
                if abandon():
                    self.stats.inc(kind + "_abandoned", 0)
                    return
                continue
            if r is end:
                return
            yield r

    def serve(self, key: str, server: Server, kind: str) -> object:
        stats = self.stats
        jobs = self._jobs

        def on_query(q) -> None:  # Zenoh's thread
            data = q.payload.to_bytes() if q.payload is not None else b""
            stats.inc(kind, len(data))
            jobs.put(lambda: self._answer(q, data, server, kind, key))

        qa = self.session.declare_queryable(self._k(key), self._z.handlers.Callback(on_query, None,
                                                                                   indirect=False))
        self._handles.append(qa)
        return qa

    def later(self, fn: Callable[[], None]) -> None:
        self._jobs.put(fn)

    def _serve_loop(self) -> None:
        # One thread runs the answers to queries and the deferred calls, in
        # the order they came: declaring and undeclaring stay in order.
        while not self._stop.is_set():
            try:
                job = self._jobs.get(timeout=0.2)
            except queue.Empty:
                continue
            try:
                job()
            except Exception:
                logging.getLogger("camon.bus").exception("a call on the bus thread failed")

    def _answer(self, q, data: bytes, server: Server, kind: str, served: str) -> None:
        after = None
        with q:  # always dropped: the asker never waits for its timeout
            t0 = time.perf_counter()
            try:
                ok, reply, *rest = server(self._rel(str(q.key_expr)), data)
                after = rest[0] if rest else None
            except Exception as e:  # a bad request gets an error reply, never a crash
                ok, reply = False, f"server error: {e}".encode()
            self.stats.serve_ms[kind].append((time.perf_counter() - t0) * 1000)
            if reply is None:  # nothing to say: the query ends without a reply from here
                pass
            elif ok:
                q.reply(self._k(concrete(self._rel(str(q.key_expr)), served)), reply)
            else:
                q.reply_err(reply)
        if reply is not None:
            self.stats.out(kind + "_reply", len(reply))
        if after is not None:  # the server's follow-up, once the asker has its answer
            after()

    def token(self, key: str) -> object:
        t = self.session.liveliness().declare_token(self._k(key))
        self._handles.append(t)
        return t

    def watch_alive(self, pattern: str, on_change: Callable[[str, bool], None]) -> object:
        """on_change(key, present) for every liveliness token matching, the
        ones already there included. Runs on Zenoh's thread: keep it tiny."""
        z = self._z

        def cb(s) -> None:
            on_change(self._rel(str(s.key_expr)), s.kind == z.SampleKind.PUT)

        sub = self.session.liveliness().declare_subscriber(self._k(pattern), z.handlers.Callback(cb, None,
                                                                                                 indirect=False),
                                                            history=True)
        self._handles.append(sub)
        return sub

    def alive(self, pattern: str, timeout: float = 1.0) -> list[str]:
        return [self._rel(str(r.ok.key_expr)) for r in self.session.liveliness().get(self._k(pattern),
                                                                                     timeout=timeout)
                if r.ok is not None]

    def undeclare(self, handle: object) -> None:
        try:
            handle.undeclare()
        except Exception:
            pass
        if handle in self._handles:
            self._handles.remove(handle)

    def close(self) -> None:
        self._stop.set()
        for h in list(self._handles):
            self.undeclare(h)
        for p in self._pubs.values():
            self.undeclare(p)
        self._pubs.clear()


class LocalBus(Bus):
    """All robots of a test in one process: synchronous, exact, no network."""

    class Net:
        def __init__(self):
            self.subs: list[tuple[str, Handler, str, BusStats]] = []
            self.servers: list[tuple[str, Server, str, BusStats]] = []
            self.tokens: set[str] = set()

    def __init__(self, net: LocalBus.Net | None = None):
        self.net = net or LocalBus.Net()
        self.stats = BusStats()

    @staticmethod
    def _intersects(a: str, b: str) -> bool:
        """Whether two key expressions of single-part wildcards share a key."""
        pa, pb = a.split("/"), b.split("/")
        return len(pa) == len(pb) and all(x == y or "*" in (x, y) for x, y in zip(pa, pb, strict=True))

    @staticmethod
    def _match(pattern: str, key: str) -> bool:
        p, k = pattern.split("/"), key.split("/")
        if p and p[-1] == "**":
            return len(k) >= len(p) - 1 and all(a == "*" or a == b for a, b in zip(p[:-1], k, strict=False))
        return len(p) == len(k) and all(a == "*" or a == b for a, b in zip(p, k, strict=True))

    def publish(self, key: str, payload: bytes, kind: str) -> None:
        self.stats.out(kind, len(payload))
        for pattern, handler, k, st in list(self.net.subs):
            if self._match(pattern, key):
                st.inc(k, len(payload))
                handler(key, payload)

    def subscribe(self, key: str, handler: Handler, kind: str) -> object:
        entry = (key, handler, kind, self.stats)
        self.net.subs.append(entry)
        return ("sub", entry)

    def request(self, key: str, payload: bytes, kind: str, timeout: float = 2.0,
                abandon: Callable[[], bool] | None = None) -> list[Reply]:
        t0 = time.perf_counter()
        self.stats.out(kind, len(payload))
        out = []
        for pattern, server, k, st in list(self.net.servers):
            if self._intersects(pattern, key):
                st.inc(k, len(payload))
                ok, data, *rest = server(key, payload)
                if data is not None:
                    out.append(Reply(ok, data, pattern))
                    self.stats.inc(kind + "_reply", len(data))
                if rest:
                    rest[0]()
        self.stats.request_ms[kind].append((time.perf_counter() - t0) * 1000)
        return out

    def serve(self, key: str, server: Server, kind: str) -> object:
        entry = (key, server, kind, self.stats)
        self.net.servers.append(entry)
        return ("srv", entry)

    def later(self, fn: Callable[[], None]) -> None:
        fn()

    def token(self, key: str) -> object:
        self.net.tokens.add(key)
        return ("tok", key)

    def alive(self, pattern: str, timeout: float = 1.0) -> list[str]:
        return [t for t in self.net.tokens if self._match(pattern, t)]

    def watch_alive(self, pattern: str, on_change: Callable[[str, bool], None]) -> object | None:
        return None  # alive() is exact here

    def undeclare(self, handle: object) -> None:
        kind, entry = handle
        if kind == "sub" and entry in self.net.subs:
            self.net.subs.remove(entry)
        elif kind == "srv" and entry in self.net.servers:
            self.net.servers.remove(entry)
        elif kind == "tok":
            self.net.tokens.discard(entry)

    def close(self) -> None:
        pass
