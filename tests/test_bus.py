"""The Zenoh bus's own mechanics: answers started eagerly, and gets that end
at their final reply or when the replier is given up, over a real session."""

from __future__ import annotations

import asyncio
import time

from camon.bus import ZenohBus
from camon.bus.zconf import make_config, open_session
from camon.bus.zenoh import _start_eagerly


def test_an_answer_that_awaits_nothing_completes_within_the_call():
    log: list[str] = []

    async def quick() -> None:
        log.append("quick")

    async def main() -> None:
        assert _start_eagerly(asyncio.get_running_loop(), quick()) is None
        assert log == ["quick"]

    asyncio.run(main())


def test_an_answer_that_suspends_goes_on_as_a_task_and_sees_what_it_awaited():
    log: list[str] = []

    async def slow() -> None:
        log.append("started")
        await asyncio.sleep(0.01)
        fut = asyncio.get_running_loop().create_future()
        asyncio.get_running_loop().call_later(0.01, fut.set_exception, ValueError("late"))
        try:
            await fut
        except ValueError as e:
            log.append(f"raised {e}")
        await asyncio.sleep(0)  # a bare yield
        log.append("done")

    async def forever() -> None:
        try:
            await asyncio.sleep(10)
        finally:
            log.append("closed")

    async def main() -> None:
        loop = asyncio.get_running_loop()
        task = _start_eagerly(loop, slow())
        assert log == ["started"] and task is not None
        await task
        assert log == ["started", "raised late", "done"]
        task = _start_eagerly(loop, forever())
        await asyncio.sleep(0.01)
        task.cancel()
        try:
            await task
        except asyncio.CancelledError:
            pass
        assert log[-1] == "closed"  # cancelled: its finally clauses ran

    asyncio.run(main())


def test_gets_end_with_their_replies_or_when_given_up(endpoint):
    async def main(session) -> None:
        bus = ZenohBus(session, "camon/bustest")

        async def answer(key: str, payload: bytes) -> tuple[bool, bytes]:
            return True, payload[::-1]

        bus.serve("echo/*", answer, "echo")
        # A replier that keeps the query and never answers (a hung robot),
        # in a session of its own as a robot would be.
        import zenoh

        held = []
        other = zenoh.open(make_config("client", connect=[endpoint]))
        silent = other.declare_queryable("camon/bustest/silent", zenoh.handlers.Callback(held.append, None,
                                                                                         indirect=False))
        await asyncio.sleep(0.3)
        replies = await bus.request("echo/1", b"abc", "echo", timeout=2.0)
        assert [(r.ok, r.payload, r.key) for r in replies] == [(True, b"cba", "echo/1")]
        give_up_at = time.monotonic() + 0.1
        replies = await bus.request("silent", b"x", "silent", timeout=3.0,
                                    abandon=lambda: time.monotonic() > give_up_at)
        # Given up before the timeout.
        assert replies == []
        assert bus.stats.received["silent_abandoned"] == 1
        # Timed out: Zenoh's own error reply is no reply, not a bad one.
        assert await bus.request("silent", b"x", "silent", timeout=0.5) == []
        assert await bus.alive("nothing/**", timeout=0.3) == []
        bus.token("alive/me")
        await asyncio.sleep(0.2)
        assert await bus.alive("alive/**") == ["alive/me"]
        assert held, "the silent replier never saw the get"
        held.clear()
        silent.undeclare()
        other.close()
        bus.close()

    with open_session(make_config("peer", listen=[endpoint])) as session:
        asyncio.run(main(session))


def test_a_handled_subscription_runs_its_handler_before_later_items_are_queued():
    from camon.bus import Subscription

    async def scenario() -> list:
        order: list = []
        inbox: asyncio.Queue = asyncio.Queue()
        handled, forwarded = Subscription(), Subscription()
        handled.push("queued before")
        forwarded.forward_to(inbox, "obs")
        handled.handle_with(lambda item: order.append(("handled", item, inbox.qsize())))
        handled.push("interrupt")
        forwarded.push("observation")
        handled.push("claim")
        while not inbox.empty():
            order.append(("inbox", *inbox.get_nowait()))
        return order

    assert asyncio.run(scenario()) == [("handled", "queued before", 0), ("handled", "interrupt", 0),
                                       ("handled", "claim", 1), ("inbox", "obs", "observation")]
