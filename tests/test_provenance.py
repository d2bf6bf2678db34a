"""Team knowledge on whose word: a find counts only where the simulator's
score shows it (or the robot found it itself), and a finding in a robot's
name that it never put is refuted by that robot, its teammates going back
to what they knew before. Hand-built cases of `TeamKnowledge`, then real
team runtimes over the in-process bus with another client's puts."""

import asyncio

import msgspec

from camon.bus import LocalBus
from camon.planning import Proposal
from camon.protocol import AskReply, Finding, Score, TeamKeys, decode, encode
from camon.team.knowledge import TeamKnowledge
from tests.test_runtime_local import GOALS, OPTIONS, team


def _score(found, episode=1, round=5):
    return Score(episode=episode, round=round, done=False, goals=GOALS, found=list(found), metrics={}, robots=[],
                 dropped={})


def test_a_find_counts_on_the_score_or_on_the_robots_own_word():
    k = TeamKnowledge(0, GOALS, episode=1)
    counted = []
    k.know_found(["bed"], 3, count=counted.append)
    assert k.found == {"bed"} and counted == []  # no score yet: a teammate's word stands
    k.on_score(_score(["bed"]), 4)
    k.know_found(["toilet", "sofa"], 4, count=counted.append)
    assert k.found == {"bed"} and k.doubted == {"toilet", "sofa"} and counted == ["found_unconfirmed"] * 2
    k.know_found(["toilet"], 5, count=counted.append)
    assert len(counted) == 2  # a doubt is counted once
    k.know_found(["sofa"], 6, own=True)
    assert k.found == {"bed", "sofa"} and k.found_rounds == {"bed": 3, "sofa": 6}
    assert not k.on_score(_score(GOALS, episode=2), 7) and "toilet" not in k.found  # another episode's score
    k.on_score(_score(["bed", "toilet"]), 8)
    assert k.found == set(GOALS) and k.found_rounds["toilet"] == 8 and not k.doubted


def test_a_refuted_sighting_falls_back_on_the_one_it_overwrote():
    k = TeamKnowledge(0, GOALS)
    k.sighted(2, "bed", (1.0, 1.0))
    k.sighted(1, "bed", (5.0, 5.0))  # forged in robot 1's name
    assert k.sightings["bed"] == (1, (5.0, 5.0))
    k.refuted(1, "bed")
    assert k.sightings["bed"] == (2, (1.0, 1.0))
    k.refuted(2, "bed")
    assert "bed" not in k.sightings
    # gave_up keeps its meaning: only the latest sighter withdraws, and all of it.
    k.sighted(2, "sofa", None)
    k.sighted(1, "sofa", None)
    k.gave_up(2, "sofa")
    assert k.sightings["sofa"][0] == 1
    k.gave_up(1, "sofa")
    assert "sofa" not in k.sightings
    k.know_found(["toilet"], 1, own=True)
    k.sighted(1, "toilet", None)
    assert "toilet" not in k.sightings  # a found goal is nobody's to go for


def test_a_robot_answers_a_finding_in_its_name_with_the_truth_once_a_round():
    k = TeamKnowledge(1, GOALS)
    mine = Finding(robot=1, category="bed", kind="sighted", round=3, position=(2.0, 2.0))
    payload = k.said(mine)
    assert k.answer_to(payload, mine, 3) is None  # our own, back from the bus
    forged = Finding(robot=1, category="bed", kind="gave_up", round=3)
    assert k.answer_to(encode(forged), forged, 4) == mine  # what it last said
    assert k.answer_to(encode(forged), forged, 4) is None  # once a round
    other = Finding(robot=1, category="sofa", kind="found", round=3)
    answer = k.answer_to(encode(other), other, 4)
    assert answer is not None and answer.kind == "refuted" and answer.category == "sofa" and answer.robot == 1


class Stray:
    """Another Zenoh client: puts in a robot's name, on the team's keys."""

    def __init__(self, net):
        self.bus = LocalBus(net)

    def finding(self, robot, category, kind, position=None):
        self.bus.put(TeamKeys.finding(robot), encode(Finding(robot=robot, category=category, kind=kind, round=1,
                                                             position=position)), "finding")

    def score(self, found, episode=None):
        self.bus.put(TeamKeys.SCORE, encode(_score(found, episode=episode or 1)), "score")


def test_forged_finds_and_sightings_in_every_robots_name_change_nothing_a_robot_acts_on():
    async def go():
        net, rts = await team(3)
        stray = Stray(net)
        stray.score([])
        await net.settle()
        for rid in range(3):
            for goal in GOALS:
                stray.finding(rid, goal, "found")
                stray.finding(rid, goal, "sighted", (1.0, 1.0))
        await net.settle()
        for rt in rts:  # the next step: what a robot could not answer at once
            rt.answer_forgeries()
        await net.settle()
        for rt in rts:
            assert rt.found() == set(), rt.me
            assert rt.sightings() == {}, (rt.me, rt.knowledge.sightings)  # each named robot refuted
            assert rt.stats.dropped["found_unconfirmed"] == 3
            assert rt.stats.dropped["finding_forged"] == 6
        sent = [rt.bus.stats.sent["finding"] for rt in rts]
        assert all(3 <= n <= 6 for n in sent), sent  # at most two answers a goal a step
        # A real find: the robot's own, then its finding; the score shows it.
        stray.score(["bed"])
        await net.settle()
        rts[1].knowledge.know_found(["bed"], 2, own=True)
        rts[1]._tell(Finding(robot=1, category="bed", kind="found", round=2))
        await net.settle()
        assert all(rt.found() == {"bed"} for rt in rts)
        # A real sighting, then a forged one over it: back to the real one.
        rts[2]._tell(Finding(robot=2, category="sofa", kind="sighted", round=2, position=(2.0, 3.0)))
        await net.settle()
        stray.finding(1, "sofa", "sighted", (9.0, 9.0))
        await net.settle()
        rts[1].answer_forgeries()  # robot 1 answered for sofa this step already: at its next one
        await net.settle()
        assert rts[0].sightings() == {"sofa": 2} and rts[0].knowledge.sightings["sofa"] == (2, (2.0, 3.0))

    asyncio.run(go())


def test_the_leader_takes_no_find_from_an_ask_that_the_score_does_not_show():
    async def go():
        net, (r0, r1, r2) = await team(3)
        stray = Stray(net)
        stray.score(["bed"])
        await r0.maybe_bootstrap()
        await net.settle()
        req = r1.lead.make_ask(Proposal(locks=[], action=0), r1.status(), OPTIONS)
        forged = msgspec.structs.replace(req, status=msgspec.structs.replace(req.status, found=list(GOALS)))
        (reply,) = await stray.bus.request(TeamKeys.leader_ask(1), encode(forged), "ask")
        assert reply.ok and decode(reply.payload, AskReply).kind != "error"
        await net.settle()
        assert r0.stats.dropped["ask_found_unconfirmed"] == 1
        for rt in (r0, r1, r2):
            assert rt.state is None or set(rt.state.found) <= {"bed"}, (rt.me, rt.state.found)
            assert rt.found() <= {"bed"}

    asyncio.run(go())
