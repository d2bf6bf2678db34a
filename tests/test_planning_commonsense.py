"""The embedded planner's choices on hand-made situations, and the prompts."""

import asyncio
import json

import pytest

from camon.planning import (
    InvalidAnswer,
    LeaderContext,
    MemberContext,
    Option,
    Planner,
    Progress,
    Proposal,
    RobotRecord,
    RoomRecord,
)
from camon.planning.prompts import (
    coordination_schema,
    leader_prompt,
    member_prompt,
    proposal_schema,
    validate_coordination,
    validate_proposal,
)


def run(coro):
    return asyncio.run(coro)


def rooms(*specs):
    return [RoomRecord(id=i, type=t, explored=e, objects=list(o), centroid=c) for i, t, e, o, c in specs]


def opts(*specs):
    return [Option(room=i, type=t, distance=d) for i, t, d in specs]


def member(goals, options, robots=None, found=(), room_list=None, agent=0):
    return MemberContext(agent=agent, goals=goals, progress=Progress(found=list(found), steps=10, max_steps=500),
                         rooms=room_list or [], robots=robots or [RobotRecord(id=agent)], options=options)


def test_bed_is_sought_in_a_bedroom_before_a_kitchen():
    # The kitchen is nearer, the bedroom is where beds are.
    ctx = member(["bed"], opts((1, "kitchen", 2.0), (2, "bedroom", 6.0)))
    p = run(Planner().propose(ctx)).value
    assert p.action == 2 and p.locks == ["bed"]
    assert "bedroom" in p.thoughts


def test_toilet_goes_to_the_bathroom_and_unknown_rooms_rank_low():
    ctx = member(["toilet"], opts((1, "unknown", 1.0), (2, "bathroom", 3.0), (3, "office", 1.0)))
    assert run(Planner().propose(ctx)).value.action == 2


def test_a_seen_object_wins_over_priors():
    rl = rooms((1, "bedroom", 0.2, (), (0, 0)), (2, "office", 0.5, ("bed",), (5, 0)))
    ctx = member(["bed"], opts((1, "bedroom", 2.0), (2, "office", 5.0)), room_list=rl)
    assert run(Planner().propose(ctx)).value.action == 2


def test_a_goal_locked_by_another_robot_is_not_locked_again():
    robots = [RobotRecord(id=0), RobotRecord(id=1, target=5, locks=["bed"])]
    ctx = member(["bed", "toilet"], opts((2, "bedroom", 2.0), (3, "bathroom", 8.0)), robots=robots)
    p = run(Planner().propose(ctx)).value
    assert "bed" not in p.locks
    # With the bed taken, the bathroom's toilet is the open goal.
    assert p.action == 3 and p.locks == ["toilet"]


def test_a_lost_robots_lock_does_not_count():
    robots = [RobotRecord(id=0), RobotRecord(id=1, locks=["bed"], alive=False)]
    ctx = member(["bed"], opts((2, "bedroom", 2.0)), robots=robots)
    assert run(Planner().propose(ctx)).value.locks == ["bed"]


def test_a_found_goal_is_never_proposed():
    ctx = member(["bed", "sofa"], opts((2, "bedroom", 1.0), (3, "living_room", 9.0)), found=["bed"])
    p = run(Planner().propose(ctx)).value
    assert "bed" not in p.locks and p.action == 3 and p.locks == ["sofa"]
    # Even when a model proposes it, validation drops the lock.
    bad = json.dumps({"locks": ["bed", "sofa"], "action": 3, "thoughts": "x"})
    assert validate_proposal(bad, ctx).locks == ["sofa"]


def test_explored_rooms_are_worth_nothing():
    rl = rooms((2, "bedroom", 0.95, (), (0, 0)), (3, "bedroom", 0.0, (), (9, 0)))
    ctx = member(["bed"], opts((2, "bedroom", 1.0), (3, "bedroom", 9.0)), room_list=rl)
    assert run(Planner().propose(ctx)).value.action == 3


def test_no_options_is_an_error():
    with pytest.raises(ValueError):
        run(Planner().propose(member(["bed"], [])))


def leader(asker, proposal, goals, robots, room_list, options, found=()):
    return LeaderContext(asker=asker, proposal=proposal, goals=goals,
                         progress=Progress(found=list(found), steps=50, max_steps=500),
                         rooms=room_list, robots=robots, asker_options=options)


ROOMS = rooms((1, "bedroom", 0.0, (), (1, 0)), (2, "bedroom", 0.0, (), (6, 0)), (3, "bathroom", 0.0, (), (3, 3)),
              (4, "kitchen", 0.95, (), (0, 5)))


def test_two_robots_asking_for_one_room_get_different_rooms():
    planner = Planner()
    robots = [RobotRecord(id=0, position=(0, 0)), RobotRecord(id=1, position=(7, 0))]
    o = opts((1, "bedroom", 1.0), (2, "bedroom", 6.0), (3, "bathroom", 4.0))
    # Robot 0 asks first for room 1: supported.
    c0 = run(planner.coordinate(leader(0, Proposal(locks=["bed"], action=1), ["bed", "toilet"], robots, ROOMS,
                                       o))).value
    assert c0.response.stance == "support" and c0.response.action == 1 and c0.response.locks == ["bed"]
    # Robot 1 then asks for room 1 too, while robot 0 heads there holding bed.
    robots = [RobotRecord(id=0, position=(0, 0), target=1, locks=["bed"]), RobotRecord(id=1, position=(7, 0))]
    c1 = run(planner.coordinate(leader(1, Proposal(locks=["bed"], action=1), ["bed", "toilet"], robots, ROOMS,
                                       opts((1, "bedroom", 6.0), (2, "bedroom", 1.0), (3, "bathroom", 4.0))))).value
    assert c1.response.stance == "oppose" and c1.response.action != 1
    assert "bed" not in c1.response.locks  # robot 0 keeps its lock
    d0 = next(d for d in c1.others if d.robot == 0)
    assert not d0.interrupt and d0.locks == ["bed"]


def test_the_only_open_room_is_shared_rather_than_refused():
    robots = [RobotRecord(id=0, target=None), RobotRecord(id=1, target=1)]
    c = run(Planner().coordinate(leader(0, Proposal(locks=[], action=1), ["bed"], robots, ROOMS,
                                        opts((1, "bedroom", 2.0))))).value
    assert c.response.action == 1 and c.response.stance == "support"


def test_a_robot_whose_target_was_explored_is_interrupted():
    robots = [RobotRecord(id=0, position=(0, 0)), RobotRecord(id=1, position=(0, 4), target=4, locks=["toilet"])]
    c = run(Planner().coordinate(leader(0, Proposal(locks=["bed"], action=1), ["bed", "toilet"], robots, ROOMS,
                                        opts((1, "bedroom", 1.0))))).value
    d = next(d for d in c.others if d.robot == 1)
    assert d.interrupt and d.action in (2, 3) and d.action != 1
    assert d.action == 3 and d.locks == ["toilet"]  # the bathroom, for its toilet
    assert "explored" in d.thoughts


def test_found_goals_lose_their_locks():
    robots = [RobotRecord(id=0), RobotRecord(id=1, target=3, locks=["toilet"])]
    c = run(Planner().coordinate(leader(0, Proposal(locks=["toilet", "bed"], action=1), ["bed", "toilet"], robots,
                                        ROOMS, opts((1, "bedroom", 1.0)), found=["toilet"]))).value
    assert "toilet" not in c.response.locks
    d = next(d for d in c.others if d.robot == 1)
    # Its target stands, so no interrupt goes out: finds reach every robot
    # on their own, and the state releases the lock.
    assert not d.interrupt and d.locks == [] and d.action is None


def test_an_interrupt_goes_only_to_a_robot_whose_target_changes():
    # Robot 1 heads for a room still open, robot 2 for the explored kitchen.
    robots = [RobotRecord(id=0, position=(0, 0)), RobotRecord(id=1, position=(6, 1), target=2, locks=["bed"]),
              RobotRecord(id=2, position=(0, 4), target=4)]
    c = run(Planner().coordinate(leader(0, Proposal(locks=[], action=3), ["bed", "toilet"], robots, ROOMS,
                                        opts((3, "bathroom", 2.0))))).value
    by = {d.robot: d for d in c.others}
    assert not by[1].interrupt and by[1].locks == ["bed"]
    assert by[2].interrupt and by[2].action not in (4, 2, 3)
    # Nothing open but its own target: kept, not interrupted to the same room.
    robots = [RobotRecord(id=0, position=(0, 0)), RobotRecord(id=1, position=(0, 4), target=4)]
    only = rooms((1, "bedroom", 0.0, (), (1, 0)), (4, "kitchen", 0.95, (), (0, 5)))
    c = run(Planner().coordinate(leader(0, Proposal(locks=[], action=1), ["bed"], robots, only,
                                        opts((1, "bedroom", 1.0))))).value
    assert [d.interrupt for d in c.others] == [False]


def test_a_proposal_for_a_room_the_team_searched_is_opposed():
    # The asker's own map has kitchen 4 as open; the team has seen 95% of it.
    c = run(Planner().coordinate(leader(0, Proposal(locks=[], action=4), ["bed"], [RobotRecord(id=0)], ROOMS,
                                        opts((4, "kitchen", 1.0), (2, "bedroom", 5.0))))).value
    assert c.response.stance == "oppose" and c.response.action == 2
    assert "searched" in c.response.thoughts
    # With nothing else on offer it is supported rather than refused.
    c = run(Planner().coordinate(leader(0, Proposal(locks=[], action=4), ["bed"], [RobotRecord(id=0)], ROOMS,
                                        opts((4, "kitchen", 1.0))))).value
    assert c.response.stance == "support" and c.response.action == 4


def test_a_room_where_a_teammate_saw_a_remaining_goal_beats_a_guess():
    # Robot 1 saw a toilet in room 3 and went elsewhere; nobody holds it.
    seen = rooms((1, "bedroom", 0.0, (), (1, 0)), (3, "office", 0.6, ("toilet",), (3, 3)))
    robots = [RobotRecord(id=0, position=(0, 0)), RobotRecord(id=1, position=(9, 9), target=None)]
    c = run(Planner().coordinate(leader(0, Proposal(locks=[], action=1), ["toilet"], robots, seen,
                                        opts((1, "bedroom", 1.0), (3, "office", 8.0))))).value
    assert c.response.stance == "oppose" and c.response.action == 3 and c.response.locks == ["toilet"]
    assert "toilet was seen in room 3" in c.response.thoughts
    # Held by robot 1 (it goes for it): the asker keeps its own choice.
    robots = [RobotRecord(id=0, position=(0, 0)), RobotRecord(id=1, position=(9, 9), target=3, locks=["toilet"])]
    c = run(Planner().coordinate(leader(0, Proposal(locks=[], action=1), ["toilet"], robots, seen,
                                        opts((1, "bedroom", 1.0), (3, "office", 8.0))))).value
    assert c.response.stance == "support" and c.response.action == 1


def test_a_lost_robots_locks_are_released():
    robots = [RobotRecord(id=0), RobotRecord(id=1, target=1, locks=["bed"], alive=False)]
    c = run(Planner().coordinate(leader(0, Proposal(locks=["bed"], action=1), ["bed"], robots, ROOMS,
                                        opts((1, "bedroom", 1.0))))).value
    assert c.response.locks == ["bed"] and c.response.stance == "support"


def test_coordination_validation_keeps_the_invariants():
    robots = [RobotRecord(id=0), RobotRecord(id=1, target=2, locks=["bed"])]
    ctx = leader(0, Proposal(locks=[], action=1), ["bed", "toilet"], robots, ROOMS, opts((1, "bedroom", 1.0)),
                 found=["toilet"])

    def answer(response=None, others=()):
        return json.dumps({"response": {"action": 1, "stance": "support", "locks": [], "thoughts": "",
                                        **(response or {})}, "others": list(others)})

    assert validate_coordination(answer(), ctx).response.action == 1
    cases = [
        (answer({"action": 9}), "not_offered"),
        (answer({"locks": ["bed"]}), "lock_conflict"),  # robot 1 keeps bed
        (answer({"locks": ["toilet"]}), "lock_conflict"),  # found already
        (answer(others=[{"robot": 0, "interrupt": False, "action": None, "locks": [], "thoughts": ""}]),
         "invalid"),
        (answer(others=[{"robot": 1, "interrupt": True, "action": None, "locks": [], "thoughts": ""}]),
         "not_offered"),
        (answer({"stance": "maybe"}), "schema"),
        ("{nope", "not_json"),
    ]
    for text, reason in cases:
        with pytest.raises(InvalidAnswer) as e:
            validate_coordination(text, ctx)
        assert e.value.reason == reason, text
    # Interrupting robot 1 frees its lock for the asker.
    ok = answer({"locks": ["bed"]}, [{"robot": 1, "interrupt": True, "action": 3, "locks": [], "thoughts": ""}])
    assert validate_coordination(ok, ctx).response.locks == ["bed"]


def test_prompts_carry_the_state_and_schemas_the_options():
    from camon.planning.examples import leader_context, member_context

    m = member_context()
    text = member_prompt(m)[1]["content"]
    for part in ("You are robot 0", "Goals (G): bed, toilet, tv_monitor", "room 2 (bedroom)", "locked: bed",
                 "Optional actions (A_0)", "6.9 m away", "leader: Robot 1 goes to room 2"):
        assert part in text
    assert proposal_schema(m)["properties"]["action"]["enum"] == [1, 2, 3, 4]
    lctx = leader_context(Proposal(locks=["toilet"], action=3, thoughts="bathroom"))
    ltext = leader_prompt(lctx)[1]["content"]
    assert "Proposal of robot 0 (Ps_0): go to room 3, lock toilet" in ltext
    assert "one entry for each of robots 1, 2" in ltext
    schema = coordination_schema(lctx)
    assert schema["properties"]["others"]["items"]["properties"]["robot"]["enum"] == [1, 2]


def test_docs_worked_example_is_up_to_date():
    import os

    from camon.planning.examples import worked_example

    path = os.path.join(os.path.dirname(__file__), "..", "docs", "prompts.md")
    with open(path, encoding="utf-8") as f:
        assert f.read() == worked_example(), "regenerate: python -m camon.planning.examples > docs/prompts.md"
