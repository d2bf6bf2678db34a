"""Handoffs that cannot be lost, and claims that cannot be forged into a
stall: the leadership state machine with its clock as an input, no sleeping.

Lost, late, duplicated and forged grants, claims and asks; safety (at most one
leader per epoch, one lock per goal) and liveness (once the messages in
flight land and time passes, a live robot leads and serves)."""

import msgspec
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from camon.protocol import (
    EPOCH_MAX,
    AskReply,
    Claim,
    GlobalState,
    MalformedMessage,
    Option,
    Proposal,
    decode,
    epoch_for,
    lock_violations,
)
from camon.protocol.codec import SCHEMA_VERSION
from camon.team.leadership import Leadership, Timing
from tests.test_leadership import GOALS, ask, boot, coordinate, status, team

CONFIRM = Timing().confirm_s


def hand_over(server: Leadership, asker: Leadership, alive, now=0.0):
    """The asker asks, the server grants; the reply is returned, not delivered."""
    req = ask(asker, asker.me)
    ctx, refusal, state = server.serve(req, alive)
    assert refusal is None, refusal
    reply, _ = server.grant(req, ctx, state, coordinate(ctx), now=now)
    return reply


def test_a_lost_grant_is_taken_back_after_the_confirmation_window():
    robots = team(3)
    alive = {0, 1, 2}
    boot(robots, alive)
    reply = hand_over(robots[0], robots[1], alive, now=10.0)  # the reply never reaches robot 1
    assert robots[0].handing_over and not robots[0].leading
    assert robots[0].tick(10.0 + CONFIRM / 2) is None
    claim = robots[0].tick(10.0 + CONFIRM)
    assert claim is not None and claim.holder == 0 and claim.epoch == epoch_for(0, reply.epoch, 3)
    assert robots[0].leading and not robots[0].handing_over
    # The late grant can no longer make robot 1 lead: the take-back is newer.
    assert robots[1].on_claim(claim, alive) == "adopted"
    assert robots[1].on_reply(reply) is None


def test_the_grantees_claim_confirms_the_grant():
    robots = team(2)
    alive = {0, 1}
    boot(robots, alive)
    reply = hand_over(robots[0], robots[1], alive)
    claim = robots[1].on_reply(reply)
    assert robots[0].on_claim(claim, alive) == "confirmed"
    assert not robots[0].handing_over and robots[0].tick(100.0) is None


def test_a_duplicated_grant_is_taken_once():
    robots = team(2)
    alive = {0, 1}
    boot(robots, alive)
    reply = hand_over(robots[0], robots[1], alive)
    assert robots[1].on_reply(reply) is not None
    assert robots[1].on_reply(reply) is None


def test_the_grantee_asking_again_is_granted_again_higher():
    robots = team(3)
    alive = {0, 1, 2}
    boot(robots, alive)
    first = hand_over(robots[0], robots[1], alive)
    # Robot 1 gave up on that ask; robot 0 redirects others to it meanwhile.
    ctx, refusal, _ = robots[0].serve(ask(robots[2], 2), alive)
    assert refusal is not None and refusal.kind == "redirect" and refusal.holder == 1
    robots[2].on_redirect(refusal)
    assert robots[2].holder == 1
    second = hand_over(robots[0], robots[1], alive)
    assert second.kind == "grant" and second.epoch > first.epoch
    claim = robots[1].on_reply(second)
    assert claim.epoch == second.epoch and robots[1].leading


def test_a_forged_ask_in_a_live_robots_name_costs_one_window():
    robots = team(3)
    alive = {0, 1, 2}
    boot(robots, alive)
    forged = hand_over(robots[0], robots[2], alive, now=5.0)  # robot 2 never asked
    assert forged.holder == 2
    # Robot 1 asks meanwhile: redirected to 2, which does not lead.
    _, refusal, _ = robots[0].serve(ask(robots[1], 1), alive)
    assert refusal.kind == "redirect"
    # The window passes: robot 0 takes the lead back and serves robot 1.
    claim = robots[0].tick(5.0 + CONFIRM)
    assert claim.holder == 0
    robots[1].on_claim(claim, alive)
    robots[2].on_claim(claim, alive)
    reply = hand_over(robots[0], robots[1], alive)
    assert reply.kind == "grant" and robots[1].on_reply(reply) is not None


@pytest.mark.parametrize("epoch", [2**64 - 1, EPOCH_MAX, 10**9, 0, -5])
def test_claims_outside_the_epoch_range_change_nothing(epoch):
    robots = team(3)
    alive = {0, 1, 2}
    boot(robots, alive)
    before = (robots[1].epoch, robots[1].holder)
    out = robots[1].on_claim(Claim(holder=2, epoch=epoch), alive)
    assert out == "dropped:epoch_range"
    assert (robots[1].epoch, robots[1].holder) == before


def test_a_claim_for_a_ghost_or_with_a_broken_state_changes_nothing():
    robots = team(3)
    alive = {0, 1, 2}
    boot(robots, alive)
    assert robots[1].on_claim(Claim(holder=99, epoch=5), alive) == "dropped:holder_not_live"
    assert robots[1].on_claim(Claim(holder=-1, epoch=5), alive) == "dropped:holder_not_live"
    # Epoch 6 belongs to robot 0 (6 mod 3), not to robot 2.
    assert robots[1].on_claim(Claim(holder=2, epoch=6), alive) == "dropped:epoch_not_holders"
    double = GlobalState(locks=[("bed", 1), ("bed", 2)])
    assert robots[1].on_claim(Claim(holder=2, epoch=5, state=double), alive) == "dropped:state_invariants"
    on_found = GlobalState(found=["bed"], locks=[("bed", 2)])
    assert robots[1].on_claim(Claim(holder=2, epoch=5, state=on_found), alive) == "dropped:state_invariants"
    foreign = GlobalState(found=GOALS + ["unicorn"])
    assert robots[1].on_claim(Claim(holder=2, epoch=5, state=foreign), alive) == "dropped:state_invariants"
    assert robots[1].holder == 0 and robots[1].epoch == 3


def test_a_claim_of_another_schema_version_does_not_decode():
    data = msgspec.msgpack.encode({"v": SCHEMA_VERSION + 1, "holder": 1, "epoch": 3})
    with pytest.raises(MalformedMessage, match="schema version"):
        decode(data, Claim)
    assert decode(msgspec.msgpack.encode({"holder": 1, "epoch": 3}), Claim).v == SCHEMA_VERSION


def test_a_forged_claim_in_a_live_robots_name_is_refuted_above_it():
    robots = team(3)
    alive = {0, 1, 2}
    boot(robots, alive)
    forged = Claim(holder=2, epoch=500, state=GlobalState())  # 500 mod 3 = 2: robot 2's on its face
    # The others take it (it is valid on its face) ...
    assert robots[1].on_claim(forged, alive) == "adopted"
    assert robots[0].on_claim(forged, alive) == "stepped_down"
    # ... but robot 2 never made it, and leads above it at once.
    assert robots[2].on_claim(forged, alive) == "refute"
    refutation = robots[2].refute(forged, status(2))
    assert refutation.holder == 2 and refutation.epoch == 503 and robots[2].leading
    for r in (0, 1):
        assert robots[r].on_claim(refutation, alive) == "adopted"
        assert robots[r].next_target(alive) == ("leader", 2)
    # Its own claim coming back is not refuted again.
    assert robots[2].on_claim(refutation, alive) == "stale"


def test_a_redirect_never_names_the_asker_as_holder():
    robots = team(2)
    boot(robots, {0, 1})
    robots[1].on_redirect(AskReply(kind="redirect", epoch=5, holder=1))
    assert robots[1].holder == 0


# ------------------------------------------------------------------ properties

EVENTS = ["ask", "deliver", "deliver", "lose", "dup", "tick", "forge_claim", "forge_ask", "kill", "ask"]
events = st.lists(st.tuples(st.sampled_from(EVENTS), st.integers(0, 7), st.integers(0, 2)), min_size=5,
                  max_size=60)


@settings(max_examples=400, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(n=st.integers(2, 5), evs=events)
def test_safety_and_liveness_with_lost_duplicated_and_forged_messages(n, evs):
    robots = team(n)
    alive = set(range(n))
    claims = [(boot(robots, alive), set(alive))]
    pending: list[tuple[str, int, object]] = []
    states = []
    now = 0.0

    def publish(c):
        claims.append((c, set(alive)))
        states.append(c.state)
        for r in robots:
            pending.append(("claim", r, c))

    def deliver(what, to, msg):
        if to not in alive:
            return
        m = robots[to]
        if what == "claim":
            if m.on_claim(msg, alive) == "refute":
                publish(m.refute(msg, status(to)))
        else:
            c = m.on_reply(msg)
            if c is not None:
                publish(c)

    def flush():
        while pending:
            deliver(*pending.pop(0))

    def advance(dt):
        """Time passes for everyone: grants never confirmed are taken back."""
        nonlocal now
        now += dt
        for r in sorted(alive):
            c = robots[r].tick(now)
            if c is not None:
                publish(c)

    def ask_once(me):
        m = robots[me]
        target, who = m.next_target(alive)
        req = m.make_ask(Proposal(locks=["bed"], action=0), status(me),
                         [Option(room=0, type="bedroom"), Option(room=1, type="bathroom")],
                         recover_from=m.holder if target == "agent" else None)
        if target == "self":
            if not m.leading:
                publish(m.take_lead_alone(req.status))
            return True
        if target == "leader" and who == me:
            return m.leading
        if who is None or who not in alive:
            return False
        if target == "leader" and not (robots[who].leading or robots[who].handing_over):
            # Nobody serves the `leader` key there: no reply at all.
            c = m.on_silence(now, req.status)
            if c is not None:
                publish(c)
            return False
        m.on_answer()
        ctx, refusal, state = robots[who].serve(req, alive, recovering=target == "agent")
        if refusal is not None:
            if refusal.kind == "redirect":
                m.on_redirect(refusal)
            return False
        reply, _ = robots[who].grant(req, ctx, state, coordinate(ctx), now=now)
        states.append(reply.state)
        pending.append(("reply", me, reply))
        return True

    for kind, a, b in evs:
        if kind == "kill" and len(alive) > 2:
            alive.discard(sorted(alive)[a % len(alive)])
        elif kind == "deliver" and pending:
            deliver(*pending.pop(a % len(pending)))
        elif kind == "lose" and pending:
            pending.pop(a % len(pending))
        elif kind == "dup" and pending:
            pending.append(pending[a % len(pending)])
        elif kind == "tick":
            advance(CONFIRM * (0.4 + b))
        elif kind == "forge_claim":
            # Another client's claim in a live robot's name, at a plausible epoch.
            victim = sorted(alive)[a % len(alive)]
            top = max(r.epoch for r in robots.values())
            forged = Claim(holder=victim, epoch=epoch_for(victim, top + b, n), state=GlobalState())
            for r in robots:
                pending.append(("claim", r, forged))
        elif kind == "forge_ask":
            # A well-formed ask in a live robot's name: the holder grants, nobody receives it.
            holders = [r for r in alive if robots[r].leading]
            victims = sorted(alive - set(holders))
            if holders and victims:
                h = robots[holders[0]]
                v = victims[a % len(victims)]
                ctx, refusal, state = h.serve(ask(robots[v], v), alive)
                if refusal is None:
                    reply, _ = h.grant(ask(robots[v], v), ctx, state, coordinate(ctx), now=now)
                    states.append(reply.state)
        elif kind == "ask":
            ask_once(sorted(alive)[a % len(alive)])
        leading = [(r.epoch, r.me) for r in robots.values() if r.leading and r.me in alive]
        assert len({e for e, _ in leading}) == len(leading), leading

    # Safety: one holder per epoch among robots alive at the claim; invariants on every state.
    holders: dict[int, set[int]] = {}
    for c, live in claims:
        holders.setdefault(c.epoch, set()).add(c.holder)
        assert not ((holders[c.epoch] - {c.holder}) & live), (c.epoch, holders[c.epoch])
    for s in states:
        if s is not None:
            assert lock_violations(s) == (0, 0), s.locks

    # Liveness: let what is in flight land, let time pass, and every live
    # robot's ask is served within a few rounds.
    for _ in range(6):
        flush()
        advance(CONFIRM)
    flush()
    for me in sorted(alive):
        served = False
        for _ in range(2 * Timing().supersede_after):
            served = ask_once(me)
            flush()
            if served:
                break
            advance(CONFIRM)
            flush()
        assert served, (me, {r: (m.epoch, m.holder, m.leading, m.granted) for r, m in robots.items()}, alive)


def test_a_silence_widens_the_epoch_range_only_as_fast_as_real_handoffs_could():
    robots = team(3)
    alive = {0, 1, 2}
    boot(robots, alive)
    far = Claim(holder=2, epoch=epoch_for(2, 20_000, 3), state=GlobalState())
    m = robots[1]
    assert m.on_claim(Claim(holder=0, epoch=6), alive, now=100.0) == "adopted"
    # A claim 1 s ago: a jump of 20000 epochs is more than the team could make ...
    t = Timing()
    assert m.epoch_allowance(101.0) == t.max_epoch_jump + int(t.epoch_rate * 9 * 1.0) < 20_000
    assert m.on_claim(far, alive, now=101.0) == "dropped:epoch_range"
    # ... but not after a few seconds of silence (a robot rejoining after a cut).
    assert m.on_claim(far, alive, now=103.0) == "adopted"
    # A claim just under the ceiling is out of range after any silence, however long.
    ceiling = Claim(holder=2, epoch=epoch_for(2, EPOCH_MAX - 8, 3))
    assert ceiling.epoch < EPOCH_MAX
    assert m.on_claim(ceiling, alive, now=102.0 + 3600.0) == "dropped:epoch_range"
    # A robot that cannot judge (no claim, no start) takes an epoch below half the ceiling only.
    fresh = Leadership(1, GOALS, 3)
    assert fresh.on_claim(far, alive, now=0.0) == "adopted"
    assert fresh.on_claim(ceiling, alive, now=1.0) == "dropped:epoch_range"
    assert fresh.on_claim(Claim(holder=2, epoch=EPOCH_MAX + 2), alive, now=1.0) == "dropped:epoch_range"
    # One that joined at round 0 (lockstep) judges from there.
    joined = Leadership(1, GOALS, 3, Timing.lockstep())
    joined.started_at = 0.0
    assert joined.epoch_allowance(5.0) == 1024 + 16 * 9 * 5
    assert joined.on_claim(ceiling, alive, now=5.0) == "dropped:epoch_range"


def test_whatever_a_robot_takes_its_refutation_is_taken_by_those_that_took_it():
    """The range check and the refutation agree: a forged claim in robot 2's
    name at the very edge of every robot's range is refuted above it, and
    the refutation is in range for each robot that took the forged claim,
    however long it had been silent."""
    for silence in (0.0, 1.0, 30.0, 3600.0):
        robots = team(3)
        alive = {0, 1, 2}
        boot(robots, alive)
        for m in robots.values():
            m.on_claim(Claim(holder=0, epoch=robots[0].epoch), alive, now=0.0)
        edge = min(m.epoch + m.epoch_allowance(silence) for m in robots.values())
        forged = Claim(holder=2, epoch=max(e for e in range(edge - 3, edge + 1) if e % 3 == 2))
        outcomes = {rid: m.on_claim(forged, alive, now=silence) for rid, m in robots.items()}
        assert outcomes == {0: "stepped_down", 1: "adopted", 2: "refute"}, (silence, outcomes)
        refutation = robots[2].refute(forged, status(2))
        assert refutation.epoch > forged.epoch
        for rid in (0, 1):
            assert robots[rid].on_claim(refutation, alive, now=silence) == "adopted", (silence, rid)
            assert robots[rid].holder == 2
