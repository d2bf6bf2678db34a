"""The bus contract: what every `Bus` implementation does, run against
`ZenohBus` (two real sessions on 127.0.0.1, as two processes would hold) and
`LocalBus` (one process). The robots and the simulator are written against
this, so a test over one bus says something about the other."""

from __future__ import annotations

import asyncio
import contextlib

import pytest

from camon.bus import Bus, LocalBus, ZenohBus
from camon.bus.zconf import free_port, make_config, open_session

ROOT = "camon/contract"


@contextlib.asynccontextmanager
async def _local():
    net = LocalBus.Net()
    a, b = LocalBus(net, ROOT), LocalBus(net, ROOT)

    async def settle() -> None:
        await net.settle()

    yield a, b, settle
    a.close()
    b.close()


@contextlib.asynccontextmanager
async def _zenoh():
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    with open_session(make_config("peer", listen=[endpoint])) as s1, \
            open_session(make_config("client", connect=[endpoint]), wait_s=10.0) as s2:
        a, b = ZenohBus(s1, ROOT), ZenohBus(s2, ROOT)

        async def settle() -> None:
            await asyncio.sleep(0.3)  # declarations and samples cross the link

        await settle()
        try:
            yield a, b, settle
        finally:
            a.close()
            b.close()


BUSES = {"local": _local, "zenoh": _zenoh}


def contract(test):
    """Run `test(a, b, settle)` on each bus: a and b are two parties."""
    @pytest.mark.parametrize("bus", sorted(BUSES))
    def run(bus):
        async def main() -> None:
            async with BUSES[bus]() as (a, b, settle):
                await test(a, b, settle)

        asyncio.run(main())

    run.__name__ = test.__name__
    run.__doc__ = test.__doc__
    return run


@contract
async def test_lossy_puts_arrive_in_order_where_nothing_is_congested(a: Bus, b: Bus, settle):
    """`lossy` lets a bus drop a superseded message for a peer that does not
    read (tests/test_netns.py cuts one); one that reads gets every one, in
    order, as with a held put, counted under the same kind."""
    sub = b.subscribe("state/*", "state")
    await settle()
    for i in range(50):
        a.put(f"state/{i % 2}", bytes([i]), "state", lossy=True)
    got = [await sub.get(timeout=5.0) for _ in range(50)]
    assert [s.payload[0] for s in got] == list(range(50))
    assert a.stats.sent["state"] == 50 and b.stats.received["state"] == 50
    sub.close()


@contract
async def test_puts_arrive_in_order_and_are_counted(a: Bus, b: Bus, settle):
    sub = b.subscribe("news/*", "news")
    await settle()
    for i in range(50):
        a.put(f"news/{i % 3}", bytes([i]), "news")
    got = [await sub.get(timeout=5.0) for _ in range(50)]
    assert [s.payload[0] for s in got] == list(range(50))
    assert [s.key for s in got[:3]] == ["news/0", "news/1", "news/2"]
    assert a.stats.sent["news"] == 50 and a.stats.sent_bytes["news"] == 50
    assert b.stats.received["news"] == 50 and b.stats.received_bytes["news"] == 50
    sub.close()
    a.put("news/0", b"late", "news")
    await settle()
    assert await sub.get(timeout=0.2) is None  # a closed subscription delivers nothing more


@contract
async def test_a_request_gets_its_answer_on_the_concrete_key_and_both_sides_count(a: Bus, b: Bus, settle):
    async def echo(key: str, payload: bytes):
        return True, key.encode() + b":" + payload

    b.serve("agent/*/status/*", echo, "status")
    await settle()
    replies = await a.request("agent/1/status/0", b"hi", "status")
    assert [(r.ok, r.payload, r.key) for r in replies] == [(True, b"agent/1/status/0:hi", "agent/1/status/0")]
    assert a.stats.sent["status"] == 1 and a.stats.received["status_reply"] == 1
    assert b.stats.received["status"] == 1 and b.stats.sent["status_reply"] == 1


@contract
async def test_every_server_of_a_key_is_heard_even_when_they_answer_on_one_key(a: Bus, b: Bus, settle):
    """In a handoff the old holder (a redirect) and the new one (the grant)
    both answer an ask on the leader key, on the same concrete key: the asker
    gets both. (Zenoh's default consolidation kept only the first reply per
    key, and a lost grant left the team's leader key silent for a second.)"""
    async def old(key: str, payload: bytes):
        return True, b"redirect"

    async def new(key: str, payload: bytes):
        return True, b"grant"

    a.serve("leader/ask/*", old, "leader_ask")
    b.serve("leader/ask/*", new, "leader_ask")
    await settle()
    for _ in range(3):
        replies = await a.request("leader/ask/7", b"x", "ask")
        assert sorted((r.payload, r.key) for r in replies) == [(b"grant", "leader/ask/7"),
                                                               (b"redirect", "leader/ask/7")]


@contract
async def test_a_handler_that_raises_is_an_error_reply_and_serving_goes_on(a: Bus, b: Bus, settle):
    calls = []

    async def fragile(key: str, payload: bytes):
        calls.append(payload)
        if payload == b"bad":
            raise ValueError("no such thing")
        return True, b"fine"

    b.serve("ask", fragile, "ask")
    await settle()
    (bad,) = await a.request("ask", b"bad", "ask")
    assert not bad.ok and bad.payload.startswith(b"server error") and b"no such thing" in bad.payload
    assert [(r.ok, r.payload) for r in await a.request("ask", b"good", "ask")] == [(True, b"fine")]
    assert calls == [b"bad", b"good"]


@contract
async def test_a_refusal_is_an_error_reply_and_no_answer_is_no_reply(a: Bus, b: Bus, settle):
    async def refuse(key: str, payload: bytes):
        return False, b"not the leader"

    async def silent(key: str, payload: bytes):
        return True, None

    b.serve("refuse", refuse, "refuse")
    b.serve("silent", silent, "silent")
    await settle()
    assert [(r.ok, r.payload) for r in await a.request("refuse", b"x", "refuse")] == [(False, b"not the leader")]
    assert await a.request("silent", b"x", "silent") == []
    assert await a.request("nobody/serves/this", b"x", "none", timeout=0.5) == []


@contract
async def test_a_request_ends_at_its_timeout_and_the_late_answer_goes_nowhere(a: Bus, b: Bus, settle):
    release = asyncio.Event()
    finished = []

    async def slow(key: str, payload: bytes):
        await release.wait()
        finished.append(payload)
        return True, b"late"

    b.serve("slow", slow, "slow")
    await settle()
    assert await a.request("slow", b"1", "slow", timeout=0.3) == []
    assert finished == []  # it ended before the handler did, not after
    release.set()
    await settle()
    assert finished == [b"1"] and a.stats.received["slow_reply"] == 0


@contract
async def test_a_request_with_enough_ends_at_the_reply_it_wants(a: Bus, b: Bus, settle):
    """`enough` ends a get at the first reply it accepts, without waiting for
    a server that has not answered (a robot that stepped down as the ask went
    out): the replies up to it, that one last."""
    release = asyncio.Event()
    finished = []

    async def grant(key: str, payload: bytes):
        return True, b"grant"

    async def hung(key: str, payload: bytes):
        await release.wait()
        finished.append(payload)
        return True, b"late"

    a.serve("leader/ask/*", grant, "leader_ask")
    b.serve("leader/ask/*", hung, "leader_ask")
    await settle()
    replies = await a.request("leader/ask/3", b"x", "ask", timeout=30.0, enough=lambda r: r.payload == b"grant")
    assert [(r.ok, r.payload) for r in replies] == [(True, b"grant")]
    assert finished == []  # it ended before the hung server answered
    # None it wants: it waits for every server, as without `enough`.
    asyncio.get_running_loop().call_later(0.2, release.set)
    not_it = await a.request("leader/ask/4", b"y", "ask", timeout=30.0, enough=lambda r: r.payload == b"nothing")
    assert sorted(r.payload for r in not_it) == [b"grant", b"late"] and finished


@contract
async def test_an_abandoned_request_ends_when_its_condition_turns_true(a: Bus, b: Bus, settle):
    gone = asyncio.Event()

    async def hung(key: str, payload: bytes):
        await asyncio.sleep(30)
        return True, b"never"

    b.serve("hung", hung, "hung")
    await settle()
    asyncio.get_running_loop().call_later(0.2, gone.set)
    assert await a.request("hung", b"x", "hung", timeout=30.0, abandon=gone.is_set) == []
    assert gone.is_set() and a.stats.received["hung_abandoned"] == 1


@contract
async def test_an_answer_that_awaits_nothing_is_there_within_the_call(a: Bus, b: Bus, settle):
    order = []

    async def quick(key: str, payload: bytes):
        order.append("answered")
        return True, b"ok"

    b.serve("quick", quick, "quick")
    await settle()
    replies = await a.request("quick", b"", "quick")
    order.append("replied")
    assert order == ["answered", "replied"] and replies[0].payload == b"ok"


@contract
async def test_liveliness_tokens_are_watched_and_listed(a: Bus, b: Bus, settle):
    early = a.token("alive/agent/0")
    await settle()
    watch = b.watch("alive/agent/*")
    assert await watch.get(timeout=5.0) == ("alive/agent/0", True)  # those already there first
    later = a.token("alive/agent/1")
    assert await watch.get(timeout=5.0) == ("alive/agent/1", True)
    await settle()  # a get at once may miss the newest token (see Bus.alive)
    assert sorted(await b.alive("alive/agent/*")) == ["alive/agent/0", "alive/agent/1"]
    early.close()
    assert await watch.get(timeout=5.0) == ("alive/agent/0", False)
    later.close()
    assert await watch.get(timeout=5.0) == ("alive/agent/1", False)
    watch.close()


@contract
async def test_a_closed_handle_serves_no_more(a: Bus, b: Bus, settle):
    async def answer(key: str, payload: bytes):
        return True, b"here"

    h = b.serve("once", answer, "once")
    await settle()
    assert len(await a.request("once", b"", "once")) == 1
    h.close()
    await settle()
    assert await a.request("once", b"", "once", timeout=0.5) == []
