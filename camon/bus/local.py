"""The bus in one process: the same robots, no network, and the same
contract as `ZenohBus` (tests/test_bus_contract.py): a handler's exception is
an error reply, a get ends at its timeout or when abandoned with the replies
it has, and an answer that awaits nothing goes out within the call."""

from __future__ import annotations

import asyncio
import functools
import logging
import time
from collections.abc import Callable

from camon.bus import Answer, BusStats, Handle, Presence, Reply, Sample, Server, Subscription, concrete
from camon.bus.zenoh import _resume

log = logging.getLogger("camon.bus")


class LocalBus:
    """All robots of a test in one process and one loop: exact, no network.
    Puts are delivered to the subscriptions' queues at once; `await
    net.settle()` lets every consumer run until nothing is left to deliver."""

    class Net:
        def __init__(self) -> None:
            self.subs: list[tuple[str, Subscription[Sample], str, BusStats]] = []
            self.servers: list[tuple[str, Server, str, BusStats]] = []
            self.tokens: dict[str, int] = {}
            self.watches: list[tuple[str, Subscription[Presence]]] = []

        async def settle(self, rounds: int = 50) -> None:
            for _ in range(rounds):
                await asyncio.sleep(0)
                if not any(s.pending() for _, s, _, _ in self.subs) and \
                        not any(w.pending() for _, w in self.watches):
                    await asyncio.sleep(0)
                    return

    def __init__(self, net: LocalBus.Net | None = None, root: str = "camon/local"):
        self.net = net or LocalBus.Net()
        self.stats = BusStats()
        self.root = root  # what ZenohBus prefixes to every key: wire_kind reads kinds off full keys

    @staticmethod
    def _intersects(a: str, b: str) -> bool:
        """Whether two key expressions share a key (`*` a part, `**` a tail)."""
        pa, pb = a.split("/"), b.split("/")
        for i, (x, y) in enumerate(zip(pa, pb, strict=False)):
            if "**" in (x, y):
                return True
            if x != y and "*" not in (x, y):
                return False
            if i == min(len(pa), len(pb)) - 1 and len(pa) != len(pb):
                rest = (pa if len(pa) > len(pb) else pb)[i + 1:]
                return rest == ["**"]
        return len(pa) == len(pb)

    def put(self, key: str, payload: bytes, kind: str, *, lossy: bool = False) -> None:
        # One process, no queue to a peer that could fill: nothing is dropped.
        self.stats.out(kind, len(payload))
        for pattern, sub, k, st in list(self.net.subs):
            if self._intersects(pattern, key):
                st.inc(k, len(payload))
                sub.push(Sample(key, payload))

    def subscribe(self, key: str, kind: str) -> Subscription[Sample]:
        sub: Subscription[Sample] = Subscription()
        entry = (key, sub, kind, self.stats)
        self.net.subs.append(entry)
        sub._closer = lambda: self.net.subs.remove(entry) if entry in self.net.subs else None
        return sub

    async def request(self, key: str, payload: bytes, kind: str, timeout: float = 2.0,
                      abandon: Callable[[], bool] | None = None,
                      enough: Callable[[Reply], bool] | None = None) -> list[Reply]:
        t0 = time.perf_counter()
        self.stats.out(kind, len(payload))
        out = []
        loop = asyncio.get_running_loop()
        deadline = loop.time() + timeout
        for pattern, server, k, st in list(self.net.servers):
            if not self._intersects(pattern, key):
                continue
            st.inc(k, len(payload))
            answer = _answer(server, key, payload)
            try:
                # Started here, as ZenohBus starts an answer: one that awaits
                # nothing is done within this call.
                waiting = answer.send(None)
            except StopIteration as e:
                ok, data = e.value
                _count_reply(st, k, data)
            else:
                task = loop.create_task(_resume(answer, waiting))
                # Its reply is sent whether or not anyone still waits, as over Zenoh.
                task.add_done_callback(functools.partial(_count_late_reply, st, k))
                late = await _until(task, deadline, abandon)
                if late == "abandoned":
                    self.stats.inc(kind + "_abandoned", 0)
                    break
                if late == "timeout":
                    continue
                ok, data = task.result()
            if data is not None:
                out.append(Reply(ok, data, concrete(key, pattern)))
                self.stats.inc(kind + "_reply", len(data))
                if enough is not None and enough(out[-1]):
                    break
        self.stats.request_ms[kind].append((time.perf_counter() - t0) * 1000)
        return out

    def serve(self, key: str, server: Server, kind: str) -> Handle:
        entry = (key, server, kind, self.stats)
        self.net.servers.append(entry)
        return Handle(lambda: self.net.servers.remove(entry) if entry in self.net.servers else None)

    def token(self, key: str) -> Handle:
        self.net.tokens[key] = self.net.tokens.get(key, 0) + 1
        if self.net.tokens[key] == 1:
            self._notify(key, True)

        def gone() -> None:
            n = self.net.tokens.get(key, 0) - 1
            if n <= 0:
                self.net.tokens.pop(key, None)
                self._notify(key, False)
            else:
                self.net.tokens[key] = n

        return Handle(gone)

    def _notify(self, key: str, present: bool) -> None:
        for pattern, sub in list(self.net.watches):
            if self._intersects(pattern, key):
                sub.push(Presence(key, present))

    def watch(self, pattern: str) -> Subscription[Presence]:
        sub: Subscription[Presence] = Subscription()
        entry = (pattern, sub)
        self.net.watches.append(entry)
        sub._closer = lambda: self.net.watches.remove(entry) if entry in self.net.watches else None
        for key in list(self.net.tokens):
            if self._intersects(pattern, key):
                sub.push(Presence(key, True))
        return sub

    async def alive(self, pattern: str, timeout: float = 1.0) -> list[str]:
        return [t for t in self.net.tokens if self._intersects(pattern, t)]

    def close(self) -> None:
        pass


async def _answer(server: Server, key: str, payload: bytes) -> Answer:
    try:
        return await server(key, payload)
    except Exception as e:  # a bad request gets an error reply, never a crash
        log.exception("serving %s failed", key)
        return False, f"server error: {e}".encode()


def _count_reply(st: BusStats, kind: str, data: bytes | None) -> None:
    if data is not None:
        st.out(kind + "_reply", len(data))  # the server's message, as ZenohBus counts it


def _count_late_reply(st: BusStats, kind: str, task: asyncio.Task[Answer]) -> None:
    if not task.cancelled():
        _count_reply(st, kind, task.result()[1])


async def _until(task: asyncio.Task[Answer], deadline: float, abandon: Callable[[], bool] | None) -> str | None:
    """None once `task` is done; "timeout" at the deadline, "abandoned" as
    soon as abandon() says so (checked every 20 ms), the task going on."""
    loop = asyncio.get_running_loop()
    while not task.done():
        left = deadline - loop.time()
        if left <= 0:
            return "timeout"
        await asyncio.wait({task}, timeout=min(left, 0.02) if abandon is not None else left)
        if not task.done() and abandon is not None and abandon():
            return "abandoned"
    return None
