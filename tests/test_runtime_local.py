"""The team runtime over the in-process bus, on one asyncio loop as in a
robot process: bootstrap, handoff, claims, interrupt plumbing, and queries
that must change nothing."""

import asyncio
import dataclasses
import time

import msgspec

from camon.bus import LocalBus
from camon.planning import MemberContext, Option, Planner, Progress, Proposal, RobotRecord, RoomRecord
from camon.protocol import AskReply, Claim, Interrupt, Status, TeamKeys, decode, encode
from camon.team import TeamRuntime

GOALS = ["bed", "toilet", "sofa"]
ROOMS = [RoomRecord(id=k, type=t, explored=0.2, centroid=(3.0 * k, 0.0))
         for k, t in enumerate(["bedroom", "bathroom", "living_room"])]
OPTIONS = [Option(room=r.id, type=r.type, distance=2.0 + r.id) for r in ROOMS]


class Scratch:
    def __init__(self):
        self.history = []


async def team(n, org="camon", clock=time.monotonic):
    net = LocalBus.Net()
    rts = []
    for i in range(n):
        bus = LocalBus(net)
        token = bus.token(TeamKeys.alive_agent(i))
        rt = TeamRuntime(bus, i, GOALS, n, org, Planner(robot=i), clock=clock)
        rt.token = token
        rt.status = (lambda i=i: Status(robot=i, record=RobotRecord(id=i, position=(float(i), 0.0)), rooms=ROOMS,
                                        steps=5, max_steps=100))
        rt.start()
        rts.append(rt)
    await net.settle()
    return net, rts


async def led_by_0(clock=time.monotonic):
    """A team of 3 whose robot 0 took the lead at the bootstrap."""
    net, rts = await team(3, clock=clock)
    await rts[0].maybe_bootstrap()
    await net.settle()
    return net, rts


async def serve_ask(server, asker):
    """`asker`'s ask on the leader key as `server` serves it: (ok, the decoded reply or None)."""
    req = asker.lead.make_ask(Proposal(locks=[], action=0), asker.status(), OPTIONS)
    ok, raw = await server.organization._serve(req, recovering=False)
    return ok, None if raw is None else decode(raw, AskReply)


async def decide(rt, net, locks=("bed",)):
    """Robot `rt` proposes the planner's room, locking `locks`, and asks."""
    ctx = MemberContext(agent=rt.me, goals=GOALS, progress=Progress(steps=5, max_steps=100), rooms=ROOMS,
                        robots=[RobotRecord(id=rt.me)], options=OPTIONS)
    proposal = await rt.planner.propose(ctx)
    proposal = dataclasses.replace(proposal, value=msgspec.structs.replace(proposal.value, locks=list(locks)))
    a = await rt.decide(Scratch(), ctx, proposal)
    await net.settle()
    return a


def run(coro):
    return asyncio.run(coro)


def test_bootstrap_and_handoff_over_the_bus():
    async def go():
        net, (r0, r1, r2) = await team(3)
        await r0.maybe_bootstrap()
        await net.settle()
        assert r0.lead.leading and r0.lead.epoch == 3  # epoch e is robot (e mod 3)'s
        assert r1.lead.holder == 0 and r2.lead.holder == 0  # the claim reached them
        # The bootstrap costs one message, the claim: S_g starts from robot
        # 0's own status, and learns the others' from their asks.
        assert sum(sum(rt.bus.stats.sent.values()) for rt in (r0, r1, r2)) == 1 and r0.bus.stats.sent["claim"] == 1
        assert [r.id for r in r0.lead.state.robots] == [0]
        a = await decide(r1, net)
        assert a.source == "leader" and a.room in {o.room for o in OPTIONS}
        assert r1.lead.leading and r1.lead.epoch == 4 and not r0.lead.leading
        assert [r.id for r in r1.lead.state.robots] == [0, 1]
        assert r2.lead.holder == 1 and r2.lead.epoch == 4
        # Robot 1's claim confirmed the grant: robot 0 holds nothing pending.
        assert not r0.lead.handing_over
        # The leader's queryable moved with the role.
        leaders = [s for s in net.servers if s[0] == TeamKeys.LEADER_ASKS]
        assert len(leaders) == 1 and leaders[0][3] is r1.bus.stats
        # Robot 2 asks the new holder; robot 1's lock on bed is kept from robot 2.
        b = await decide(r2, net, locks=("bed",))
        assert b.source == "leader" and "bed" not in b.locks
        assert r2.lead.epoch == 5 and r0.lead.holder == 2
        assert r1.stats.handoffs == 1 and r0.stats.handoffs == 1

    run(go())


def test_a_proposal_the_leader_can_only_support_is_not_asked():
    async def go():
        net, (r0, r1, r2) = await team(3)
        await r0.maybe_bootstrap()
        await net.settle()
        # Robot 1's first decision: S_g's rooms are robot 0's, which robot 1
        # has no id for yet, so the leader could send it elsewhere: it asks.
        await decide(r1, net)
        assert r1.stats.asks == 1 and r1.lead.leading
        await decide(r2, net)  # robot 2 leads now
        assert ("toilet", 2) in r1.state.locks
        sent = sum(sum(rt.bus.stats.sent.values()) for rt in (r0, r1, r2))
        # One option, and every room of S_g is one of robot 1's: nothing to
        # choose. It goes ahead without a message, leaving out the goal
        # robot 2 holds.
        one = MemberContext(agent=1, goals=GOALS, progress=Progress(steps=9, max_steps=100), rooms=ROOMS,
                            robots=[RobotRecord(id=1)], options=OPTIONS[:1])
        prop = Proposal(locks=["bed", "toilet"], action=OPTIONS[0].room, thoughts="only room left")
        a = await r1.decide(Scratch(), one, type("P", (), {"value": prop})())
        await net.settle()
        assert (a.room, a.locks, a.source) == (OPTIONS[0].room, ["bed"], "self")
        assert r1.stats.foregone == 1 and r1.stats.asks == 1
        assert sum(sum(rt.bus.stats.sent.values()) for rt in (r0, r1, r2)) == sent
        # A room only teammates know, not yet searched: the leader could send
        # robot 1 there, so the same proposal is asked.
        study = RoomRecord(id=3, type="office", explored=0.2, centroid=(20.0, 0.0))
        r2.status = lambda: Status(robot=2, record=RobotRecord(id=2, position=(2.0, 0.0)), rooms=[*ROOMS, study],
                                   steps=9, max_steps=100)
        await decide(r2, net)  # robot 2 leads: it decides for itself, S_g holds the study
        await decide(r0, net)  # robot 0's ask moves the lead: the claim brings the study to every robot
        a = await r1.decide(Scratch(), one, type("P", (), {"value": prop})())
        await net.settle()
        assert r1.stats.asks == 2 and r1.stats.foregone == 1

    run(go())


def test_queries_that_are_not_from_a_live_robot_change_nothing():
    async def go():
        net, (r0, r1) = await team(2)
        await r0.maybe_bootstrap()
        await net.settle()
        stray = LocalBus(net)  # any client, no robot token
        for payload in (b"", b"\x00garbage", msgspec.msgpack.encode({"asker": 1})):
            (reply,) = await stray.request(TeamKeys.leader_ask(1), payload, "ask")
            assert not reply.ok and decode(reply.payload, AskReply).kind == "error"
        # A well-formed request in the name of a robot the team does not have.
        req = r1.lead.make_ask(Proposal(locks=[], action=0), r1.status(), OPTIONS)
        ghost = msgspec.structs.replace(req, asker=7, status=msgspec.structs.replace(req.status, robot=7,
                                                                                   record=RobotRecord(id=7)))
        (reply,) = await stray.request(TeamKeys.leader_ask(7), encode(ghost), "ask")
        assert not reply.ok and "ask_robot" in decode(reply.payload, AskReply).reason
        assert r0.stats.dropped["ask_robot"] == 1
        # Robot 1's ask on a key that names another robot: the key is who asks.
        (reply,) = await stray.request(TeamKeys.leader_ask(0), encode(req), "ask")
        assert not reply.ok and "must come from the robot it names" in decode(reply.payload, AskReply).reason
        assert r0.lead.leading and r0.lead.epoch == 2 and r0.stats.handoffs == 0
        assert r0.stats.dropped["malformed_ask"] == 3 and r0.stats.dropped["ask_not_from_asker"] == 1

    run(go())


def test_broadcast_asks_everyone_and_fixed_leader_keeps_the_lead():
    async def go():
        net, rts = await team(4, "broadcast")
        before = sum(rt.bus.stats.sent["broadcast_ask"] for rt in rts)
        a = await decide(rts[2], net)
        assert a.source == "leader"
        assert sum(rt.bus.stats.sent["broadcast_ask"] for rt in rts) - before == 3  # N - 1 asks
        net, rts = await team(3, "fixed-leader")
        a = await decide(rts[1], net)
        assert a.source == "leader" and rts[0].lead.leading and not rts[1].lead.leading

    run(go())


def test_no_leader_left_falls_back_to_the_proposal():
    async def go():
        net, (r0, r1) = await team(2, "fixed-leader")
        net.servers.clear()
        a = await decide(r1, net)
        assert a.source == "fallback" and r1.stats.fallbacks["no_leader"] == 1

    run(go())


def test_a_dead_teammate_is_seen_at_once_through_the_watch():
    async def go():
        net, (r0, r1) = await team(2)
        assert r1.alive() == {0, 1}
        r0.token.close()  # robot 0 is gone
        await net.settle()
        assert r1.alive() == {1}

    run(go())


def test_claims_and_interrupts_on_another_robots_key_change_nothing():
    async def go():
        net, (r0, r1, r2) = await team(3)
        await r0.maybe_bootstrap()
        await net.settle()
        stray = LocalBus(net)
        # Robot 1's claim at an epoch of its own, but put on robot 2's key.
        stray.put(TeamKeys.claim(2), encode(Claim(holder=1, epoch=4, state=r0.lead.state)), "claim")
        await net.settle()
        assert r0.lead.leading and r2.lead.holder == 0 and r2.lead.epoch == 3
        assert r2.stats.dropped["claim_not_from_holder"] == 1
        # An interrupt signed by the leader, put on robot 1's key.
        stray.put(TeamKeys.interrupt(2, 1), encode(Interrupt(epoch=3, by=0, robot=2, room=1)), "interrupt")
        await net.settle()
        assert r2._pending_interrupt is None and r2.stats.dropped["interrupt_not_from_sender"] == 1
        # The same interrupt on the leader's own key is taken.
        stray.put(TeamKeys.interrupt(2, 0), encode(Interrupt(epoch=3, by=0, robot=2, room=1)), "interrupt")
        await net.settle()
        assert r2._pending_interrupt is not None

    run(go())


def test_the_claim_tells_each_robot_the_rooms_only_its_teammates_have_mapped():
    async def go():
        net, (r0, r1, r2) = await team(3)
        study = RoomRecord(id=3, type="office", explored=0.6, centroid=(20.0, 0.0))
        r0.status = lambda: Status(robot=0, record=RobotRecord(id=0, position=(0.0, 0.0)), rooms=[*ROOMS, study],
                                   steps=5, max_steps=100)
        await r0.maybe_bootstrap()
        await net.settle()
        for rt in (r1, r2):  # their asks bring their own rooms into S_g
            await decide(rt, net, locks=())
        # Robot 0 mapped the study; robots 1 and 2 know it only from S_g (its
        # team id, centroid and explored share), robot 0 has an id for it.
        assert r0.unknown_rooms() == []
        for rt in (r1, r2):
            (room,) = rt.unknown_rooms()
            assert room.centroid == (20.0, 0.0) and room.explored == 0.6 and room.type == "office"
        for rt in (r0, r1, r2):
            rt.close()
        await net.settle()

    run(go())


def test_a_grant_overtaken_by_a_newer_claim_closes_the_leader_queryable():
    """Robot 0 grants the lead to robot 1, and before robot 1's claim comes a
    newer claim from robot 2 (robot 1 had granted on at once: a team of 32
    asking four times a second). Robot 0 neither leads nor hands over: its
    `leader` queryable must go, or it answers every ask on the leader key
    with a redirect from then on (two robots of 32 answered 17,000 asks so)."""
    async def go():
        net, (r0, r1, r2) = await led_by_0()
        ok, reply = await serve_ask(r0, r1)
        assert ok and reply.kind == "grant"
        assert r0.lead.handing_over and not r0.lead.leading
        stray = LocalBus(net)
        stray.put(TeamKeys.claim(2), encode(Claim(holder=2, epoch=8, chain=[0, 1], state=r0.lead.handed)), "claim")
        await net.settle()
        assert r0.lead.holder == 2 and not r0.lead.handing_over and not r0.lead.leading
        assert not [s for s in net.servers if s[0] == TeamKeys.LEADER_ASKS and s[3] is r0.bus.stats]

    run(go())


def test_a_robot_that_asks_while_handing_over_takes_the_grant_and_not_its_own_refusal():
    """Robot 0 grants the lead to robot 1 and, before robot 1's claim comes,
    consults again: its ask on the leader key reaches robot 1 (the new
    holder) and its own queryable, still up while it hands over. It takes
    robot 1's grant; its own queryable stays silent (it answered "a robot does
    not ask itself" before, and that refusal ended the consultation with the
    grant unclaimed: a team of 32 fell back so, and the leader key went
    silent for a second)."""
    async def go():
        net, (r0, r1, r2) = await led_by_0()
        ok, reply = await serve_ask(r0, r1)
        granted = r1.lead.on_reply(reply)
        assert granted is not None
        # Robot 1 leads and its queryable is up; its claim is still on its
        # way to robot 0.
        org1 = r1.organization
        r1.state = granted.state
        org1._leader_q = r1.bus.serve(TeamKeys.LEADER_ASKS, org1._serve_leader, "leader_ask")
        assert r0.lead.handing_over and r1.lead.leading
        served_before = r0.bus.stats.sent.get("leader_ask_reply", 0)
        a = await decide(r0, net)
        assert a.source == "leader" and r0.lead.leading and r0.lead.holder == 0
        assert r0.bus.stats.sent.get("leader_ask_reply", 0) == served_before  # nothing from its own queryable
        assert not r0.stats.fallbacks

    run(go())


def test_an_ask_met_while_handing_over_is_held_and_answered_when_the_handoff_ends():
    """Realtime: robot 0 has granted the lead to robot 1, whose claim is not
    here yet. Robot 2's ask on the leader key is held, not left unanswered
    (silence had the asker retry blind, with a doubling backoff), and
    answered once the handoff ends: a redirect to robot 1 when its claim comes;
    served by robot 0 itself when it takes the grant back."""
    async def go():
        now = [0.0]
        net, (r0, r1, r2) = await led_by_0(clock=lambda: now[0])

        async def grant_unclaimed(granter, grantee):
            ok, reply = await serve_ask(granter, grantee)
            granted = grantee.lead.on_reply(reply)
            assert granted is not None and granter.lead.handing_over
            return granted

        def hold(server, asker):
            return asyncio.create_task(serve_ask(server, asker))

        # The claim comes: the held ask is redirected to robot 1.
        granted = await grant_unclaimed(r0, r1)
        held = hold(r0, r2)
        await asyncio.sleep(0.01)
        assert not held.done()
        r1.organization._became_leader(granted)
        await net.settle()
        ok, reply = await asyncio.wait_for(held, 1.0)
        assert ok and reply.kind == "redirect" and reply.holder == 1

        # No claim comes: robot 1 takes its grant to robot 2 back, and serves
        # the ask it held.
        await grant_unclaimed(r1, r2)
        held = hold(r1, r0)
        await asyncio.sleep(0.01)
        assert not held.done()
        now[0] += 2 * r1.lead.timing.confirm_s
        r1.organization.tick()
        ok, reply = await asyncio.wait_for(held, 1.0)
        assert ok and reply.kind == "grant" and reply.holder == 0 and r1.stats.grants_taken_back == 1

    run(go())
