"""Hostile values in every field of every team message, sent by a client that
is no robot onto a live team's keys (the in-process bus, the robots' own
receive path: the runtime's listeners and its ask server). Whatever arrives,
no handler raises, and nothing a robot acts on holds a point outside the
house, a NaN, a goal the episode does not have or a robot the team does not
have; what was refused is counted."""

from __future__ import annotations

import asyncio
import math

import msgspec
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from camon.bus import LocalBus
from camon.protocol import (
    AskRequest,
    Claim,
    Finding,
    GlobalState,
    Interrupt,
    Proposal,
    RobotRecord,
    RoomRecord,
    Status,
    TeamKeys,
    Traffic,
    decode,
    encode,
)
from camon.team.checks import House, state_problem
from tests.test_runtime_local import GOALS, OPTIONS, ROOMS, team

BOUNDS = (-1.0, -1.0, 12.0, 9.0)
HOSTILE = [math.nan, math.inf, -math.inf, 1e308, -1e308, 1e4, -1e4, 100.0, -50.0, 999.0, 2**63, -(2**63), 2**53 + 1,
           -1, 7, 10**6, "", "x" * 20_000, "☃" * 5_000, None, True, [], [math.nan] * 3, {"a": math.nan}, [0] * 5_000]


def _valid(me: int) -> dict[str, object]:
    room = RoomRecord(id=9, type="kitchen", description="Tiles.", explored=0.3, objects=["sofa"], centroid=(4.0, 2.0),
                      explored_by=[me])
    record = RobotRecord(id=me, position=(1.0, 1.0), room=9, target=9, locks=["bed"])
    state = GlobalState(robots=[record], rooms=[room], aliases={f"{me}:9": 9}, found=["toilet"], locks=[("bed", me)],
                        steps=9, max_steps=100)
    status = Status(robot=me, record=record, rooms=[room], found=["toilet"], steps=9, max_steps=100)
    return {
        "interrupt": Interrupt(epoch=50, by=me, robot=0, room=9, local_room=0, point=(4.0, 2.0), locks=["sofa"],
                               thoughts="Go."),
        "finding": Finding(robot=me, category="sofa", kind="sighted", round=9, position=(4.0, 2.0)),
        "traffic": Traffic(robot=me, round=9, x=4.0, y=2.0, yaw=0.5, path=[(4.25, 2.0), (4.5, 2.0)]),
        "claim": Claim(holder=me, epoch=50 + (me - 50) % 3, chain=[0], state=state, why="grant", round=9),
        "ask": AskRequest(asker=me, epoch_seen=2, proposal=Proposal(locks=["sofa"], action=9, thoughts="Here."),
                          status=status, options=OPTIONS),
    }


def _plain(msg: msgspec.Struct) -> object:
    """A message as the wire holds it: dicts, lists, numbers, strings."""
    return msgspec.msgpack.decode(encode(msg))


def _paths(value: object, prefix: tuple = ()) -> list[tuple]:
    """Every field path of a message as plain data (dict keys, list indexes)."""
    out = [prefix] if prefix else []
    if isinstance(value, dict):
        for k, v in value.items():
            out += _paths(v, (*prefix, k))
    elif isinstance(value, list):
        for i, v in enumerate(value):
            out += _paths(v, (*prefix, i))
    return out


def _set(data: object, path: tuple, new: object) -> object:
    if not path:
        return new
    head, rest = path[0], path[1:]
    if isinstance(data, dict):
        return {**data, head: _set(data[head], rest, new)}
    assert isinstance(data, list)
    return [_set(v, rest, new) if i == head else v for i, v in enumerate(data)]


def _believable(rt, house: House) -> None:
    pending = rt._pending_interrupt
    if pending is not None:
        assert house.inside(pending.point) and all(math.isfinite(c) for c in pending.point or ())
        assert house.all_goals(pending.locks)
    if rt.state is not None:
        assert state_problem(rt.state, house) is None, rt.state
    assert rt.found() <= set(GOALS)
    for goal, (robot, where) in rt.knowledge.sightings.items():
        assert goal in GOALS and 0 <= robot < rt.agents and house.inside(where)
    for mate in rt.traffic_view.heard.values():
        assert 0 <= mate.robot < rt.agents and all(house.inside(p) and all(map(math.isfinite, p))
                                                   for p in [(mate.x, mate.y), *mate.path])


KINDS = sorted(_valid(1))


async def _send(net: LocalBus.Net, kind: str, payload: bytes, sender: int = 1) -> None:
    """As any client can (no robot's token), on the keys of robot `sender`."""
    stray = LocalBus(net)
    if kind == "interrupt":
        stray.put(TeamKeys.interrupt(0, sender), payload, "interrupt")
    elif kind == "finding":
        stray.put(TeamKeys.finding(sender), payload, "finding")
    elif kind == "traffic":
        stray.put(TeamKeys.traffic(sender), payload, "traffic")
    elif kind == "claim":
        stray.put(TeamKeys.claim(sender), payload, "claim")
    else:
        await stray.request(TeamKeys.leader_ask(sender), payload, "ask")
    await net.settle()


async def _led_team():
    """Three robots in the house of BOUNDS, robot 0 leading."""
    net, rts = await team(3)
    for rt in rts:
        rt.lead.house = House(tuple(GOALS), 3, BOUNDS)
    await rts[0].maybe_bootstrap()
    await net.settle()
    return net, rts


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(kind=st.sampled_from(KINDS), pick=st.integers(min_value=0), value=st.sampled_from(HOSTILE),
       more=st.lists(st.tuples(st.integers(min_value=0), st.sampled_from(HOSTILE)), max_size=3))
def test_hostile_values_in_any_field_change_nothing_a_robot_acts_on(kind, pick, value, more):
    async def go():
        net, rts = await _led_team()
        sender = 1
        data = _plain(_valid(sender)[kind])
        for p, v in [(pick, value), *more]:
            paths = _paths(data)  # of the message as changed so far
            data = _set(data, paths[p % len(paths)], v)
        await _send(net, kind, msgspec.msgpack.encode(data))
        house = House(tuple(GOALS), 3, BOUNDS)
        for rt in rts:
            assert rt.stats.dropped["handler_error"] == 0, rt.stats.dropped
            _believable(rt, house)
        for rt in rts:
            rt.close()

    asyncio.run(go())


ATTACKS = [  # the ones seen to kill robots or poison S_g, by field path
    ("interrupt", ("point", 0), math.nan),
    ("interrupt", ("point", 1), 100.0),
    ("interrupt", ("locks",), ["not-a-goal"]),
    ("finding", ("position", 0), 500.0),
    ("finding", ("category",), "x" * 20_000),
    ("traffic", ("path", 0, 0), math.nan),
    ("traffic", ("x",), 500.0),
    ("traffic", ("robot",), 7),
    ("claim", ("state", "rooms", 0, "centroid", 0), math.nan),
    ("claim", ("state", "robots", 0, "position", 1), -60.0),
    ("ask", ("status", "rooms", 0, "centroid", 0), math.nan),
    ("ask", ("status", "rooms", 0, "centroid", 1), 80.0),
    ("ask", ("status", "record", "position", 0), math.inf),
    ("ask", ("options", 0, "distance"), math.nan),
]


@pytest.mark.parametrize(("kind", "path", "value"), ATTACKS,
                         ids=[f"{k}-{'.'.join(map(str, p))}" for k, p, _ in ATTACKS])
def test_the_attacks_seen_are_refused_and_counted(kind, path, value):
    async def go():
        net, rts = await _led_team()
        before = sum(sum(rt.stats.dropped.values()) for rt in rts)
        await _send(net, kind, msgspec.msgpack.encode(_set(_plain(_valid(1)[kind]), path, value)))
        house = House(tuple(GOALS), 3, BOUNDS)
        for rt in rts:
            _believable(rt, house)
        assert sum(sum(rt.stats.dropped.values()) for rt in rts) > before
        for rt in rts:
            rt.close()

    asyncio.run(go())


def test_every_message_kind_has_a_size_limit_and_a_20_mb_ask_is_refused_unread():
    async def go():
        net, rts = await team(3)
        await rts[0].maybe_bootstrap()
        await net.settle()
        big = msgspec.structs.replace(_valid(1)["ask"], proposal=Proposal(locks=[], action=9, thoughts="x"))
        data = _plain(big)
        data["status"]["rooms"][0]["description"] = "a very long room " * 1_250_000  # 21 MB
        payload = msgspec.msgpack.encode(data)
        assert len(payload) > 20_000_000
        stray = LocalBus(net)
        (reply,) = await stray.request(TeamKeys.leader_ask(1), payload, "ask")
        assert not reply.ok
        assert rts[0].stats.dropped["oversize_ask"] == 1
        assert rts[0].lead.state is not None and len(encode(rts[0].lead.state)) < 10_000
        for rt in rts:
            rt.close()

    asyncio.run(go())
    for kind in (Interrupt, Finding, Claim, AskRequest, Traffic):
        assert kind.max_bytes < 2_000_000, kind
    # A real message of each kind is far under its limit: the limits are margins, not cuts.
    for kind, msg in _valid(1).items():
        assert len(encode(msg)) * 10 < type(msg).max_bytes, kind
        assert decode(encode(msg), type(msg)) == msg


def test_rooms_for_the_options_are_within_the_house():
    house = House(tuple(GOALS), 3, BOUNDS)
    assert all(house.inside(r.centroid) for r in ROOMS)
    assert not house.inside((math.nan, 0.0)) and not house.inside((40.0, 0.0))
