"""Token counts of the planner's calls: the tokenizer against OpenAI's
published counts, the counts of every kind of call, the server's `usage`
read from a real chat-completions server on 127.0.0.1 beside them, and the
context budget on prompts built to overflow."""

import asyncio
import json

import msgspec
import numpy as np
import pytest

from camon.planning import ContextBudget, Planner
from camon.planning.chat import ChatClient
from camon.planning.examples import leader_context, member_context
from camon.planning.log import ConversationLog, read_log
from camon.planning.prompts import answer_json, leader_prompt, member_prompt, proposal_schema
from camon.planning.state import Proposal, RoomRecord, Turn
from camon.planning.tokens import (
    TokenLedger,
    count_messages,
    count_text,
    image_tokens,
    sum_by_kind,
    total,
)
from camon.protocol import LlmCounts
from camon.robot.describe import Describer
from tests.helpers.chat_server import ChatServer

# OpenAI's cookbook, "How to count tokens with tiktoken": the example chat
# of six messages, two with names, is 129 prompt tokens for gpt-4 (cl100k_base)
# and 124 for gpt-4o (o200k_base), as the API itself counted them.
COOKBOOK_MESSAGES = [
    {"role": "system", "content": "You are a helpful, pattern-following assistant that translates corporate "
                                  "jargon into plain English."},
    {"role": "system", "name": "example_user", "content": "New synergies will help drive top-line growth."},
    {"role": "system", "name": "example_assistant", "content": "Things working well together will increase revenue."},
    {"role": "system", "name": "example_user", "content": "Let's circle back when we have more bandwidth to touch "
                                                          "base on opportunities for increased leverage."},
    {"role": "system", "name": "example_assistant", "content": "Let's talk later when we're less busy about how to "
                                                               "do better."},
    {"role": "user", "content": "This late pivot means we don't have time to boil the ocean for the client "
                                "deliverable."},
]


def test_the_tokenizer_gives_the_published_counts():
    from camon.planning.tokens import _encoding

    assert _encoding("cl100k_base").encode("tiktoken is great!") == [83, 1609, 5963, 374, 2294, 0]
    assert _encoding("o200k_base").encode("tiktoken is great!") == [83, 8251, 2488, 382, 2212, 0]
    assert count_text("tiktoken is great!") == 6
    # The cookbook's comparison of encodings.
    assert [count_text(s, "cl100k_base") for s in ("antidisestablishmentarianism", "2 + 2 = 4", "お誕生日おめでとう")] \
        == [6, 7, 9]
    assert count_text("お誕生日おめでとう") == 8
    assert count_messages(COOKBOOK_MESSAGES, "cl100k_base") == 129
    assert count_messages(COOKBOOK_MESSAGES) == 124
    # One user message the API counted as 17 prompt tokens for gpt-4o-mini.
    assert count_messages([{"role": "user", "content": "Who won the World Cup in 2022?"}]) == 17
    assert count_text("") == 0
    # A special-token marker in a robot's text is text, not a special token.
    assert count_text("<|endoftext|>") > 1


def test_image_tokens_follow_the_published_rule():
    # OpenAI's vision guide: 1024x1024 at high detail is 4 tiles, 765 tokens;
    # 2048x4096 is fitted to 1024x2048, then 768x1536: 6 tiles, 1105 tokens;
    # any image at low detail is 85.
    assert image_tokens(1024, 1024, "high") == 765
    assert image_tokens(2048, 4096, "high") == 1105
    assert image_tokens(4096, 8192, "low") == 85
    assert image_tokens(320, 240) == 255  # a simulator frame: one tile
    with pytest.raises(ValueError):
        image_tokens(0, 240)


def test_the_ledger_adds_up_by_kind_and_robot():
    a, b = TokenLedger(), TokenLedger()
    a.record("proposal", 100, 10)
    a.record("proposal", 120, 12, usage=(130, 11))
    a.record("coordination", 300, 40, shortened=True)
    b.record("proposal", 90, 9, over_budget=True)
    assert a.snapshot()["proposal"] == LlmCounts(calls=2, prompt_tokens=220, completion_tokens=22, usage_calls=1,
                                                 usage_prompt_tokens=130, usage_completion_tokens=11)
    team = sum_by_kind([a.snapshot(), b.snapshot()])
    assert team["proposal"].calls == 3 and team["proposal"].prompt_tokens == 310
    assert team["proposal"].over_budget == 1 and team["coordination"].shortened == 1
    t = total(team)
    assert (t.calls, t.prompt_tokens, t.completion_tokens) == (4, 610, 71)


def test_the_embedded_planner_counts_the_prompts_it_answers(tmp_path):
    log = ConversationLog(tmp_path / "conv.jsonl")
    p = Planner.from_name("commonsense", robot=0, log=log)
    m = member_context()
    d = asyncio.run(p.propose(m))
    c = asyncio.run(p.coordinate(leader_context(d.value)))
    b = asyncio.run(p.coordinate(leader_context(d.value), kind="broadcast"))
    log.close()
    snap = p.tokens.snapshot()
    assert set(snap) == {"proposal", "coordination", "broadcast"}
    assert snap["proposal"].prompt_tokens == count_messages(member_prompt(m)) == d.prompt_tokens
    assert snap["proposal"].completion_tokens == count_text(answer_json(d.value)) == d.completion_tokens
    assert snap["coordination"].prompt_tokens == count_messages(leader_prompt(leader_context(d.value)))
    assert snap["broadcast"] == snap["coordination"]  # the same prompt, counted under its own kind
    assert snap["proposal"].usage_calls == 0 and c.usage is None and b.source == "commonsense"
    entries = read_log(tmp_path / "conv.jsonl")
    assert [e["kind"] for e in entries] == ["proposal", "coordination", "broadcast"]
    # The log's figure is the count of the messages it holds.
    assert all(e["prompt_tokens"] == count_messages(e["messages"]) for e in entries)


def _openai(server, tmp_path, budget=None):
    chat = ChatClient(server.base_url, "test-model", timeout_s=20.0, max_retries=0)
    return Planner.from_name("openai", robot=0, chat=chat, log=ConversationLog(tmp_path / "conv.jsonl"),
                             budget=budget)


VALID = json.dumps({"locks": ["toilet"], "action": 3, "thoughts": "The bathroom, for the toilet."})


def test_server_usage_is_recorded_beside_the_counted_tokens(tmp_path):
    with ChatServer([("content", VALID)], usage={"prompt_tokens": 321, "completion_tokens": 17,
                                                 "total_tokens": 338}) as srv:
        p = _openai(srv, tmp_path)
        d = asyncio.run(p.propose(member_context()))
        sent = srv.requests[0]["messages"]
    c = p.tokens.snapshot()["proposal"]
    # Counted on what the server received, and the server's own word beside it.
    assert c.prompt_tokens == count_messages(sent) and c.completion_tokens == count_text(VALID)
    assert (c.usage_calls, c.usage_prompt_tokens, c.usage_completion_tokens) == (1, 321, 17)
    assert d.usage == (321, 17)


def test_a_server_without_usage_and_an_invalid_answer_are_still_counted(tmp_path):
    with ChatServer([("content", "room three, I think"), ("content", VALID)], usage=None) as srv:
        p = _openai(srv, tmp_path)
        bad = asyncio.run(p.propose(member_context()))
        good = asyncio.run(p.propose(member_context()))
    c = p.tokens.snapshot()["proposal"]
    assert bad.fallback == "not_json" and good.source == "openai"
    # The model's invalid answer cost tokens too; the fallback's costs none.
    assert c.calls == 2 and c.completion_tokens == count_text("room three, I think") + count_text(VALID)
    assert c.usage_calls == 0 and good.usage is None


def test_a_failed_request_counts_its_prompt_and_no_answer(tmp_path):
    with ChatServer([("status", 400)]) as srv:
        p = _openai(srv, tmp_path)
        d = asyncio.run(p.propose(member_context()))
    c = p.tokens.snapshot()["proposal"]
    assert d.fallback == "http_400" and c.calls == 1 and c.prompt_tokens > 0 and c.completion_tokens == 0


def test_the_describer_counts_its_text_and_image(tmp_path):
    answer = json.dumps({"room_type": "kitchen", "objects": ["sink"], "description": "A kitchen."})
    ledger = TokenLedger()
    with ChatServer([("content", answer)]) as srv:
        d = Describer("openai", ChatClient(srv.base_url, "vision-model", timeout_s=20.0, max_retries=0),
                      tokens=ledger)
        rgb = np.zeros((240, 320, 3), np.uint8)
        note, source = asyncio.run(d.describe(rgb, None, [], 1.0))
        body = srv.requests[0]
    assert source == "openai" and note.room_type == "kitchen"
    c = ledger.snapshot()["description"]
    text = body["messages"][0]["content"][0]["text"]
    # 3 per message + "user" + the text + the 320x240 frame's one tile + 3 for the reply.
    assert c.prompt_tokens == 3 + count_text("user") + count_text(text) + 255 + 3
    assert c.completion_tokens == count_text(answer) and c.usage_prompt_tokens == 100


def _overflowing_member():
    """Robot 0 with a long conversation and many rooms: far over 600 tokens."""
    m = member_context()
    history = [Turn(speaker="leader" if i % 2 else "robot 0", text=f"Turn {i}: robot {i % 3} goes to room "
                    f"{i % 5}, locks nothing, after searching the rooms it was sent to.") for i in range(40)]
    extra = [RoomRecord(id=10 + i, type=["garage", "kitchen", "bedroom", "hallway"][i % 4], explored=0.5 + i / 100,
                        objects=["cabinet"], description=f"Room {10 + i}, described at length for the test.")
             for i in range(20)]
    # A room where a remaining goal (the toilet) was seen: the last to go.
    seen = RoomRecord(id=99, type="garage", explored=1.0, objects=["toilet"], description="An odd garage.")
    return msgspec.structs.replace(m, history=history, rooms=[*m.rooms, *extra, seen])


def test_the_budget_drops_old_turns_first_then_unlikely_rooms():
    m = _overflowing_member()
    full = count_messages(member_prompt(m))
    # A budget that the history alone can meet: only turns go, the oldest first.
    no_turns = count_messages(member_prompt(msgspec.structs.replace(m, history=[])))
    budget = (full + no_turns) // 2
    ctx, messages, fit = ContextBudget(budget).fit(m, member_prompt)
    assert fit.tokens == count_messages(messages) <= budget < full
    assert fit.dropped_turns > 0 and fit.dropped_rooms == 0 and fit.shortened and not fit.over_budget
    assert ctx.history == m.history[fit.dropped_turns:]
    # One turn fewer dropped would not fit: no more was dropped than needed.
    more = msgspec.structs.replace(m, history=m.history[fit.dropped_turns - 1:])
    assert count_messages(member_prompt(more)) > budget
    # A tighter budget: every turn, then rooms, the least likely first.
    tight = no_turns - 150
    ctx, messages, fit = ContextBudget(tight).fit(m, member_prompt)
    assert fit.dropped_turns == 40 and fit.dropped_rooms > 0 and count_messages(messages) <= tight
    kept = {r.id for r in ctx.rooms}
    assert 99 in kept  # where the toilet was seen
    assert {o.room for o in ctx.options} == {o.room for o in m.options}  # the choices stay
    # Garages (no remaining goal is likely there) go before bedrooms (the bed is).
    gone = {r.id for r in m.rooms} - kept
    assert all(next(r for r in m.rooms if r.id == g).type in ("garage", "hallway", "living_room", "office")
               for g in gone), gone
    # Whole lines only: every room line left is one of the full prompt's.
    full_lines = set(member_prompt(m)[1]["content"].splitlines())
    assert set(messages[1]["content"].splitlines()) <= full_lines


def test_a_prompt_that_cannot_fit_is_sent_whole_of_what_must_stay_and_counted():
    m = _overflowing_member()
    ctx, messages, fit = ContextBudget(50).fit(m, member_prompt)
    assert fit.over_budget and fit.dropped_turns == 40 and fit.dropped_rooms == len(m.rooms)
    assert ctx.options == m.options and ctx.robots == m.robots and ctx.goals == m.goals
    with pytest.raises(ValueError, match="positive"):
        ContextBudget(0)


def test_the_budget_fits_the_leader_prompt_too():
    lctx = leader_context(Proposal(locks=[], action=3, thoughts="bathroom"))
    full = count_messages(leader_prompt(lctx))
    ctx, messages, fit = ContextBudget(full - 30).fit(lctx, leader_prompt)
    assert fit.dropped_rooms >= 1 and fit.dropped_turns == 0 and count_messages(messages) <= full - 30
    assert ctx.proposal == lctx.proposal and ctx.asker_options == lctx.asker_options


def test_a_shortened_prompt_goes_out_with_the_full_schema_and_is_counted(tmp_path):
    m = _overflowing_member()
    budget = count_messages(member_prompt(msgspec.structs.replace(m, history=[]))) - 150
    with ChatServer([("content", VALID)]) as srv:
        p = _openai(srv, tmp_path, budget=ContextBudget(budget))
        d = asyncio.run(p.propose(m))
        p.log.close()
        assert not srv.invalid  # the request passed the official client's request types
        body = srv.requests[0]
    assert d.source == "openai" and d.value.action == 3
    assert count_messages(body["messages"]) <= budget
    # The schema is the full context's: every option, every goal; valid JSON in the request.
    assert body["response_format"]["json_schema"]["schema"] == proposal_schema(m)
    json.loads(json.dumps(body["response_format"]))
    c = p.tokens.snapshot()["proposal"]
    assert c.shortened == 1 and c.over_budget == 0 and c.prompt_tokens == count_messages(body["messages"])
    (entry,) = read_log(tmp_path / "conv.jsonl")
    assert entry["shortened"]["turns"] == 40 and entry["shortened"]["rooms"] > 0
    assert entry["messages"] == body["messages"]


@pytest.mark.slow
def test_a_budget_on_a_real_episode_shortens_prompts_and_changes_nothing_the_robots_do(tmp_path):
    """The same lockstep episode with and without --context-tokens: the
    embedded planner decides from the context, not the text, so the episode
    is the same; only the counted prompts are shorter, and each shortening
    is counted."""
    import subprocess
    import sys

    from camon.tools.compare import compare

    def run(*extra):
        out = tmp_path / f"r{len(extra)}.json"
        r = subprocess.run([sys.executable, "-m", "camon.tools.cli", "run", "--in-process", "--agents", "3",
                            "--seed", "1", "--max-steps", "150", "--quiet", "--out", str(out),
                            "--log-dir", str(tmp_path / f"logs{len(extra)}"), *extra],
                           capture_output=True, text=True, timeout=600)
        assert r.returncode == 0, r.stderr[-3000:]
        return json.loads(out.read_text()), r.stdout

    free, _ = run()
    budget = 250  # below every member prompt of this episode (258 and 266 tokens since the traffic)
    tight, table = run("--context-tokens", str(budget))
    assert compare({"e": tight}, {"e": free}) == (["e"], {})
    assert tight["config"]["context_tokens"] == budget
    lt, lf = tight["llm"], free["llm"]
    assert lt["calls"] == lf["calls"] and lt["shortened"] + lt["over_budget"] > 0 and lf["shortened"] == 0
    assert lt["prompt_tokens"] < lf["prompt_tokens"]
    assert "context budget:" in table
    r = subprocess.run([sys.executable, "-m", "camon.tools.cli", "run", "--context-tokens", "0"],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "--context-tokens" in r.stderr and "positive" in r.stderr
