"""The leadership state machine, without processes: handoffs, fencing,
recovery through the chain, refusals; and random interleavings of asks,
deaths and delays that check the invariants."""

import asyncio

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from camon.planning.commonsense import CommonsensePlanner
from camon.planning.prompts import validate_coordination
from camon.protocol import (
    AskReply,
    Claim,
    GlobalState,
    Interrupt,
    Option,
    Proposal,
    RobotRecord,
    RoomRecord,
    Status,
    lock_violations,
)
from camon.team.leadership import Leadership
from camon.team.merge import merge_status

GOALS = ["bed", "toilet", "sofa"]
TYPES = ["bedroom", "bathroom", "living_room", "kitchen"]


def status(rid, found=(), rooms=None, target=None):
    rooms = rooms if rooms is not None else [
        RoomRecord(id=k, type=TYPES[(rid + k) % 4], explored=0.2, centroid=(4.0 * ((rid + k) % 4), 0.0))
        for k in range(2)]
    return Status(robot=rid, record=RobotRecord(id=rid, position=(4.0 * rid, 1.0), target=target), rooms=rooms,
                  found=list(found), steps=10, max_steps=500)


def ask(m: Leadership, rid, locks=("bed",), action=0, found=()):
    st_ = status(rid, found)
    opts = [Option(room=r.id, type=r.type, distance=3.0 + r.id) for r in st_.rooms]
    return m.make_ask(Proposal(locks=list(locks), action=action, thoughts="t"), st_, opts)


def coordinate(ctx):
    planner = CommonsensePlanner()
    return validate_coordination(planner.coordinate_answer(ctx), ctx)


def team(n):
    return {i: Leadership(i, GOALS, n) for i in range(n)}


def boot(robots, alive):
    claim = robots[0].bootstrap([status(i) for i in alive], alive)
    for r in robots.values():
        if r.me != 0:
            r.on_claim(claim)
    return claim


def test_bootstrap_by_the_lowest_id():
    robots = team(3)
    alive = {0, 1, 2}
    assert robots[1].bootstrap([status(1)], alive) is None
    claim = boot(robots, alive)
    # Epoch e belongs to robot e mod N: robot 0 of 3 starts at epoch 3.
    assert claim.holder == 0 and claim.epoch == 3 and robots[0].leading
    assert all(r.holder == 0 and r.epoch == 3 for r in robots.values())
    # Rooms of different robots with the same centroid are one team room.
    assert len(claim.state.rooms) == 4 and len(claim.state.aliases) == 6
    assert robots[0].bootstrap([status(0)], alive) is None  # once only


def test_ask_hands_leadership_over_with_the_state():
    robots = team(3)
    alive = {0, 1, 2}
    boot(robots, alive)
    req = ask(robots[1], 1)
    ctx, refusal, state = robots[0].serve(req, alive)
    assert refusal is None and ctx.asker == 1
    reply, interrupts = robots[0].grant(req, ctx, state, coordinate(ctx))
    assert reply.kind == "grant" and reply.epoch == 4 and reply.holder == 1 and reply.chain == [0]
    assert not robots[0].leading and robots[0].handed is not None
    claim = robots[1].on_reply(reply)
    assert claim.holder == 1 and claim.epoch == 4 and robots[1].leading
    assert ("bed", 1) in claim.state.locks
    assert robots[2].on_claim(claim, alive) == "adopted"
    assert robots[2].holder == 1 and robots[2].epoch == 4
    # The response speaks the asker's own room ids.
    assert reply.response.action in {o.room for o in req.options}


def test_fencing_refuses_stale_and_foreign_requests():
    robots = team(3)
    alive = {0, 1, 2}
    boot(robots, alive)
    r0 = robots[0]
    # Not a live robot of the team.
    req = ask(robots[1], 1)
    _, refusal, _ = r0.serve(req, {0, 2})
    assert refusal.kind == "error" and "not a live robot" in refusal.reason
    # A status that is not the asker's own.
    bad = Leadership(2, GOALS, 3).make_ask(Proposal(locks=[], action=0), status(1), [Option(room=0, type="x")])
    assert r0.serve(bad, alive)[1].kind == "error"
    # A room not among its options; a lock on a goal the team does not have.
    assert r0.serve(ask(robots[1], 1, action=9), alive)[1].kind == "error"
    assert r0.serve(ask(robots[1], 1, locks=("unicorn",)), alive)[1].kind == "error"
    # A member that is not the leader redirects to the holder it knows.
    red = robots[2].serve(ask(robots[1], 1), alive)[1]
    assert red.kind == "redirect" and red.holder == 0
    # An asker that has seen a newer epoch than a member is redirected.
    newer = ask(robots[1], 1)
    newer.epoch_seen = 7
    assert robots[2].serve(newer, alive)[1].kind == "redirect"
    # Nothing of this changed the leadership.
    assert r0.leading and r0.epoch == 3
    # The leader itself serves it, above the epoch the asker saw (a claim it
    # never made, or one it missed): the grant outranks it.
    ctx, refusal, state = r0.serve(newer, alive)
    assert refusal is None
    reply, _ = r0.grant(newer, ctx, state, coordinate(ctx))
    assert reply.epoch == 10 and reply.holder == 1


def test_an_old_leader_steps_down_on_a_newer_claim():
    robots = team(2)
    boot(robots, {0, 1})
    assert robots[0].on_claim(Claim(holder=1, epoch=5, chain=[0], state=GlobalState()), {0, 1}) == "stepped_down"
    assert not robots[0].leading and robots[0].holder == 1
    # An older claim is ignored.
    assert robots[0].on_claim(Claim(holder=1, epoch=3), {0, 1}) == "stale"
    assert robots[0].holder == 1 and robots[0].epoch == 5
    # Only a leader has a claim to send again (to a robot that rejoins).
    assert robots[0].current_claim() is None and robots[1].current_claim() is None


def test_the_current_claim_is_the_one_made_on_taking_the_lead():
    robots = team(2)
    claim = boot(robots, {0, 1})
    assert robots[0].current_claim() == claim
    assert robots[1].current_claim() is None


def test_stale_interrupts_are_ignored():
    m = Leadership(1, GOALS, 2)
    assert m.on_claim(Claim(holder=0, epoch=4), {0, 1}) == "adopted"
    assert not m.on_interrupt(Interrupt(epoch=3, by=0, robot=1))
    assert not m.on_interrupt(Interrupt(epoch=4, by=0, robot=2))
    assert m.on_interrupt(Interrupt(epoch=4, by=0, robot=1))


def test_recovery_through_the_chain():
    robots = team(4)
    alive = {0, 1, 2, 3}
    boot(robots, alive)

    def handoff(frm, to):
        req = ask(robots[to], to, locks=())
        ctx, refusal, state = robots[frm].serve(req, alive)
        assert refusal is None, refusal
        reply, _ = robots[frm].grant(req, ctx, state, coordinate(ctx))
        claim = robots[to].on_reply(reply)
        for r in robots.values():
            if r.me != to:
                r.on_claim(claim, alive)

    handoff(0, 1)
    handoff(1, 2)  # chain [0, 1], holder 2
    alive.discard(2)  # the holder is killed
    asker = robots[3]
    assert asker.next_target(alive) == ("agent", 1)
    req = asker.make_ask(Proposal(locks=["sofa"], action=0), status(3), [Option(room=0, type="living_room")],
                         recover_from=2)
    # Robot 1 resumes from the state it handed over and serves at a higher epoch.
    ctx, refusal, state = robots[1].serve(req, alive, recovering=True)
    assert refusal is None
    reply, _ = robots[1].grant(req, ctx, state, coordinate(ctx))
    # Epochs so far: 4 (robot 0), 5 (1), 6 (2); the next of robot 3 is 7.
    assert reply.epoch == 7 and reply.holder == 3
    assert robots[3].on_reply(reply).epoch == 7
    # The dead robot's locks are gone from S_g.
    assert all(rid != 2 for _, rid in reply.state.locks)
    # Recovery is refused while the holder is alive.
    req2 = robots[0].make_ask(Proposal(locks=[], action=0), status(0), [Option(room=0, type="x")], recover_from=3)
    assert robots[1].serve(req2, alive, recovering=True)[1].kind == "redirect"
    # With the whole chain dead, the asker takes the lead alone.
    lone = Leadership(5, GOALS, 6)
    assert lone.on_claim(Claim(holder=4, epoch=10, chain=[2, 3]), {4, 5}) == "adopted"
    assert lone.next_target({5}) == ("self", None)
    # Two askers never both lead alone: the lowest live id does.
    assert lone.next_target({1, 5}) == ("agent", 1)
    claim = lone.take_lead_alone(status(5))
    assert claim.epoch == 11 and claim.holder == 5 and claim.chain == [2, 3, 4]


def test_merge_status_drops_locks_on_found_goals():
    s = GlobalState(locks=[("bed", 1), ("sofa", 2)])
    s = merge_status(s, status(1, found=["bed"]), GOALS)
    assert s.found == ["bed"] and s.locks == [("sofa", 2)]


def test_robot_records_in_the_global_state_use_team_room_ids():
    """A robot reports its room and target in its own ids; S_g (and the
    leader reading it) must see them in the team's. Robot 1's local room 0 is
    the team's room 1: when robot 0 proposes that room, the leader sees
    robot 1 heading there and sends robot 0 to the other free room."""
    from camon.team.merge import leader_context
    bedroom, bathroom, kitchen = (0.0, 0.0), (4.0, 0.0), (12.0, 0.0)
    s = merge_status(GlobalState(), status(0, rooms=[
        RoomRecord(id=0, type="bedroom", explored=0.1, centroid=bedroom),
        RoomRecord(id=1, type="bathroom", explored=0.1, centroid=bathroom)]), GOALS)
    one = Status(robot=1, record=RobotRecord(id=1, position=(12.0, 1.0), room=1, target=0),
                 rooms=[RoomRecord(id=0, type="bathroom", explored=0.1, centroid=bathroom),
                        RoomRecord(id=1, type="kitchen", explored=0.1, centroid=kitchen)],
                 found=[], steps=10, max_steps=500)
    s = merge_status(s, one, GOALS)
    assert s.aliases == {"0:0": 0, "0:1": 1, "1:0": 1, "1:1": 2}
    assert (s.robot(1).room, s.robot(1).target) == (2, 1)
    m = Leadership(0, GOALS, 2)
    st0 = status(0, rooms=s.rooms[:2])
    req = m.make_ask(Proposal(locks=["toilet"], action=1, thoughts="a bathroom"), st0,
                     [Option(room=0, type="bedroom", distance=2.0), Option(room=1, type="bathroom", distance=3.0)])
    ctx = leader_context(s, req, GOALS)
    assert {r.id: r.target for r in ctx.robots}[1] == 1
    c = coordinate(ctx)
    assert c.response.stance == "oppose" and c.response.action == 0


# ------------------------------------------------------------------ properties

events = st.lists(st.tuples(st.sampled_from(["ask", "deliver", "kill", "find", "deliver", "ask"]),
                            st.integers(0, 7), st.integers(0, 2)), min_size=5, max_size=60)


@settings(max_examples=400, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(n=st.integers(2, 5), evs=events)
def test_invariants_under_random_interleavings(n, evs):
    robots = team(n)
    alive = set(range(n))
    claims = [boot(robots, alive)]
    claims_alive = [(claims[0], set(alive))]
    pending = []  # (kind, to, message), delivered in any order
    found: set[str] = set()
    states = [claims[0].state]

    def send_claim(c):
        claims.append(c)
        claims_alive.append((c, set(alive)))
        states.append(c.state)
        for r in robots:
            if r != c.holder:
                pending.append(("claim", r, c))

    def check_live_leaders():
        leading = [(r.epoch, r.me) for r in robots.values() if r.leading and r.me in alive]
        assert len({e for e, _ in leading}) == len(leading), leading

    for kind, a, b in evs:
        check_live_leaders()
        if kind == "kill" and len(alive) > 1:
            alive.discard(sorted(alive)[a % len(alive)])
        elif kind == "find":
            found.add(GOALS[b])
        elif kind == "deliver" and pending:
            what, to, msg = pending.pop(a % len(pending))
            if to not in alive:
                continue
            if what == "claim":
                robots[to].on_claim(msg, alive)
            elif what == "reply":
                c = robots[to].on_reply(msg)
                if c is not None:
                    send_claim(c)
        elif kind == "ask":
            me = sorted(alive)[a % len(alive)]
            m = robots[me]
            target, who = m.next_target(alive)
            req = m.make_ask(Proposal(locks=[GOALS[b]], action=0), status(me, sorted(found)),
                             [Option(room=0, type="bedroom"), Option(room=1, type="bathroom")],
                             recover_from=m.holder if target == "agent" else None)
            if target in ("self", "agent") and not m.leading:
                # The runtime waits a grace period before any recovery: what
                # was in flight (a grant from the dead holder, its claims) lands.
                while pending:
                    what, to, msg = pending.pop(0)
                    if to not in alive:
                        continue
                    if what == "claim":
                        robots[to].on_claim(msg, alive)
                    else:
                        c = robots[to].on_reply(msg)
                        if c is not None:
                            send_claim(c)
                target, who = m.next_target(alive)
                req = m.make_ask(req.proposal, req.status, req.options,
                                 recover_from=m.holder if target == "agent" else None)
            if target == "self" or (target == "leader" and who == me):
                if m.leading:
                    ctx, state = m.own_context(req, alive)
                    if ctx is not None:
                        m.decide_as_leader(ctx, state, coordinate(ctx))
                        states.append(m.state)
                else:
                    send_claim(m.take_lead_alone(req.status))
                continue
            if who is None or who not in alive:
                continue
            server = robots[who]
            ctx, refusal, state = server.serve(req, alive, recovering=target == "agent")
            if refusal is not None:
                assert refusal.kind in ("redirect", "error")
                continue
            reply, _ = server.grant(req, ctx, state, coordinate(ctx))
            assert isinstance(reply, AskReply)
            states.append(reply.state)
            pending.append(("reply", me, reply))
    # At most one leader per epoch among the robots alive when it was claimed.
    holders: dict[int, set[int]] = {}
    for c, live in claims_alive:
        holders.setdefault(c.epoch, set()).add(c.holder)
        others = holders[c.epoch] - {c.holder}
        assert not (others & live), (c.epoch, holders[c.epoch], live)
    check_live_leaders()
    # At most one lock per goal, and a found goal is never locked.
    for s in states:
        if s is not None:
            assert lock_violations(s) == (0, 0), s.locks


def test_planner_answers_in_team_room_ids():
    robots = team(2)
    boot(robots, {0, 1})
    req = ask(robots[1], 1, action=1)
    ctx, _, _ = robots[0].serve(req, {0, 1})
    team_ids = {r.id for r in ctx.rooms}
    assert {o.room for o in ctx.asker_options} <= team_ids
    asyncio.run(CommonsensePlanner().coordinate(ctx))


def test_a_lockstep_consultation_ends_after_its_asks_not_at_a_deadline():
    from camon.team.leadership import Consultation, Timing

    t = Timing.lockstep()
    c = Consultation(t, now=40.0)  # rounds: no round passes while it waits
    assert [c.open(40.0) for _ in range(t.max_asks + 2)] == [True] * t.max_asks + [False, False]
    # The realtime one has no bound on asks, only its deadline in seconds.
    r = Consultation(Timing(), now=0.0)
    assert all(r.open(1.0) for _ in range(50)) and not r.open(Timing().decide_deadline_s)
