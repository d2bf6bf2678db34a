"""The member template Pr(i, P_i, S_i, G, H_i, A_i) and the leader template
Pr*(Ps_i, P_g, S_g, G) as readable text, the JSON schemas of their answers,
and the validation every answer goes through, whichever backend wrote it."""

from __future__ import annotations

import json

import msgspec

from camon.planning.state import (
    Coordination,
    Directive,
    LeaderContext,
    MemberContext,
    Option,
    Proposal,
    Response,
    RobotRecord,
    RoomRecord,
)


class InvalidAnswer(ValueError):
    """An answer that does not parse, breaks the schema, or picks what was not
    offered. `reason` is a short fixed name for counting."""

    def __init__(self, message: str, reason: str = "invalid"):
        super().__init__(message)
        self.reason = reason


MEMBER_SYSTEM = (
    "You are one robot of a team searching a house for a shared set of object categories. "
    "Each goal counts once for the whole team, whoever finds it. A goal locked by a teammate is theirs: "
    "do not lock it. Propose the next room to search, chosen only from the optional actions, and the goals "
    "you lock for yourself there. Answer with JSON only, matching the schema."
)

LEADER_SYSTEM = (
    "You are the leader of a team of robots searching a house for a shared set of object categories. "
    "A robot has sent you its proposal. Support it, or oppose it and give it another room from the rooms it "
    "may be sent to (these include rooms only its teammates have seen): oppose a room the team has already "
    "searched or another robot is heading to, and prefer a room where a remaining goal was seen that nobody "
    "goes for. Then decide for every other robot whether to interrupt it: interrupt a robot only to change "
    "its target room, when that room was already explored or another robot heads there, and give it a new "
    "room and locks. No goal may be locked by two robots, and a found goal is never locked. Answer with JSON "
    "only, matching the schema."
)


def _room_line(r: RoomRecord) -> str:
    objs = ", ".join(sorted(set(r.objects))) or "nothing of note yet"
    desc = f' "{r.description}"' if r.description else ""
    return (f"- room {r.id} ({r.type.replace('_', ' ')}), {r.explored:.0%} explored, seen: {objs}.{desc}")


def _robot_line(r: RobotRecord, me: int | None = None) -> str:
    who = "you" if r.id == me else f"robot {r.id}"
    if not r.alive:
        return f"- {who}: lost contact."
    where = f"in room {r.room}" if r.room is not None else "between rooms"
    target = f", heading to room {r.target}" if r.target is not None else ""
    locks = f", locked: {', '.join(r.locks)}" if r.locks else ""
    return f"- {who}: {where}{target}{locks}."


def _option_line(o: Option) -> str:
    desc = f' "{o.description}"' if o.description else ""
    return f"- room {o.room} ({o.type.replace('_', ' ')}), {o.distance:.1f} m away.{desc}"


def _progress_text(goals: list[str], found: list[str], steps: int, max_steps: int) -> str:
    remaining = [g for g in goals if g not in found]
    budget = f" after {steps} of {max_steps} steps" if max_steps else ""
    return (f"Found {len(found)} of {len(goals)}{budget}: found {', '.join(found) or 'none'}; "
            f"remaining {', '.join(remaining) or 'none'}.")


def member_prompt(ctx: MemberContext) -> list[dict]:
    """Pr(i, P_i, S_i, G, H_i, A_i) as chat messages."""
    lines = [
        f"You are robot {ctx.agent}.",
        f"Goals (G): {', '.join(ctx.goals)}.",
        f"Progress (P_{ctx.agent}): " + _progress_text(ctx.goals, ctx.progress.found, ctx.progress.steps,
                                                       ctx.progress.max_steps),
        "",
        f"Rooms you know (S_{ctx.agent}):",
        *(_room_line(r) for r in ctx.rooms),
        "",
        "Robots:",
        *(_robot_line(r, ctx.agent) for r in ctx.robots),
    ]
    if ctx.current_room is not None:
        lines += ["", f"You have finished searching room {ctx.current_room}."]
    if ctx.history:
        lines += ["", f"Conversation so far (H_{ctx.agent}):", *(f"- {t.speaker}: {t.text}" for t in ctx.history)]
    lines += ["", f"Optional actions (A_{ctx.agent}):", *(_option_line(o) for o in ctx.options), "",
              'Answer as {"locks": [goals you lock], "action": room id, "thoughts": "why, in one or two sentences"}.']
    return [{"role": "system", "content": MEMBER_SYSTEM}, {"role": "user", "content": "\n".join(lines)}]


def leader_prompt(ctx: LeaderContext) -> list[dict]:
    """Pr*(Ps_i, P_g, S_g, G) as chat messages."""
    p = ctx.proposal
    others = [r for r in ctx.robots if r.id != ctx.asker]
    lines = [
        f"Goals (G): {', '.join(ctx.goals)}.",
        "Team progress (P_g): " + _progress_text(ctx.goals, ctx.progress.found, ctx.progress.steps,
                                                 ctx.progress.max_steps),
        "",
        "Rooms (S_g):",
        *(_room_line(r) for r in ctx.rooms),
        "",
        "Robots (S_g):",
        *(_robot_line(r) for r in ctx.robots),
        "",
        f"Proposal of robot {ctx.asker} (Ps_{ctx.asker}): go to room {p.action}, lock "
        f"{', '.join(p.locks) or 'nothing'}. Its thoughts: \"{p.thoughts}\"",
        "",
        f"Rooms robot {ctx.asker} may be sent to:",
        *(_option_line(o) for o in ctx.asker_options),
        "",
        "Answer as {\"response\": {\"action\": room id, \"stance\": \"support\" or \"oppose\", \"locks\": [...], "
        "\"thoughts\": \"...\"}, \"others\": [{\"robot\": id, \"interrupt\": true or false, \"action\": room id or "
        "null, \"locks\": [...], \"thoughts\": \"...\"}]}"
        + (f", one entry for each of robots {', '.join(str(r.id) for r in others)}." if others else
           ", with an empty list of others."),
    ]
    return [{"role": "system", "content": LEADER_SYSTEM}, {"role": "user", "content": "\n".join(lines)}]


# ------------------------------------------------------------------ schemas
# Strict JSON schemas (every property required, no extras), with the offered
# rooms and the goals as enums, so a model with structured outputs cannot
# even write an invalid choice.


def proposal_schema(ctx: MemberContext) -> dict:
    return {
        "type": "object",
        "additionalProperties": False,
        "required": ["locks", "action", "thoughts"],
        "properties": {
            "locks": {"type": "array", "items": {"type": "string", "enum": list(ctx.goals)}},
            "action": {"type": "integer", "enum": [o.room for o in ctx.options]},
            "thoughts": {"type": "string"},
        },
    }


def coordination_schema(ctx: LeaderContext) -> dict:
    rooms = sorted({r.id for r in ctx.rooms} | {o.room for o in ctx.asker_options})
    locks = {"type": "array", "items": {"type": "string", "enum": list(ctx.goals)}}
    others = [r.id for r in ctx.robots if r.id != ctx.asker] or [-1]
    return {
        "type": "object",
        "additionalProperties": False,
        "required": ["response", "others"],
        "properties": {
            "response": {
                "type": "object",
                "additionalProperties": False,
                "required": ["action", "stance", "locks", "thoughts"],
                "properties": {
                    "action": {"type": "integer", "enum": [o.room for o in ctx.asker_options]},
                    "stance": {"type": "string", "enum": ["support", "oppose"]},
                    "locks": locks,
                    "thoughts": {"type": "string"},
                },
            },
            "others": {
                "type": "array",
                "items": {
                    "type": "object",
                    "additionalProperties": False,
                    "required": ["robot", "interrupt", "action", "locks", "thoughts"],
                    "properties": {
                        "robot": {"type": "integer", "enum": others},
                        "interrupt": {"type": "boolean"},
                        "action": {"anyOf": [{"type": "integer", "enum": rooms}, {"type": "null"}]},
                        "locks": locks,
                        "thoughts": {"type": "string"},
                    },
                },
            },
        },
    }


# ------------------------------------------------------------------ validation


def _parse(text: str | bytes | dict, kind: type):
    try:
        if isinstance(text, dict):
            return msgspec.convert(text, kind)
        return msgspec.json.decode(text, type=kind)
    except msgspec.ValidationError as e:  # a subclass of DecodeError: first
        raise InvalidAnswer(f"breaks the {kind.__name__} schema: {e}", "schema") from e
    except msgspec.DecodeError as e:
        raise InvalidAnswer(f"not JSON: {e}", "not_json") from e


def extract_json(text: str) -> str:
    """The JSON object in a model's reply, without a Markdown code fence."""
    t = text.strip()
    if t.startswith("```"):
        t = t.split("\n", 1)[1] if "\n" in t else ""
        t = t.rsplit("```", 1)[0]
    return t.strip()


def validate_proposal(answer: str | bytes | dict, ctx: MemberContext) -> Proposal:
    """A Proposal that picks an offered room. Locks on goals that are not
    open to this robot (found, or a teammate's) are dropped, not fatal: the
    leader has the last word on locks."""
    p = _parse(extract_json(answer) if isinstance(answer, str) else answer, Proposal)
    offered = {o.room for o in ctx.options}
    if p.action not in offered:
        raise InvalidAnswer(f"room {p.action} is not among the offered rooms {sorted(offered)}", "not_offered")
    unknown = [g for g in p.locks if g not in ctx.goals]
    if unknown:
        raise InvalidAnswer(f"locks {unknown} are not goals")
    taken = set(ctx.progress.found) | ctx.others_locks()
    locks = list(dict.fromkeys(g for g in p.locks if g not in taken))
    return Proposal(locks=locks, action=p.action, thoughts=p.thoughts.strip())


def validate_coordination(answer: str | bytes | dict, ctx: LeaderContext) -> Coordination:
    """A Coordination that keeps the invariants: the asker's room is among its
    options, every interrupted robot gets a known room, no goal is locked by two
    robots, and no found goal is locked."""
    c = _parse(extract_json(answer) if isinstance(answer, str) else answer, Coordination)
    offered = {o.room for o in ctx.asker_options}
    if c.response.action not in offered:
        raise InvalidAnswer(f"room {c.response.action} is not among robot {ctx.asker}'s options {sorted(offered)}",
                            "not_offered")
    known_rooms = {r.id for r in ctx.rooms} | offered
    robots = {r.id for r in ctx.robots}
    seen: set[int] = set()
    for d in c.others:
        if d.robot == ctx.asker or d.robot not in robots:
            raise InvalidAnswer(f"a directive for robot {d.robot}, which is not another robot of the team")
        if d.robot in seen:
            raise InvalidAnswer(f"two directives for robot {d.robot}")
        seen.add(d.robot)
        if d.interrupt and (d.action is None or d.action not in known_rooms):
            raise InvalidAnswer(f"robot {d.robot} is interrupted without a known room (got {d.action})",
                                    "not_offered")
    holders: dict[str, int] = {}
    found = set(ctx.progress.found)
    # Robots the answer does not mention keep their locks.
    mentioned = {d.robot: d for d in c.others}
    assignments = [(ctx.asker, c.response.locks)]
    for r in ctx.robots:
        if r.id == ctx.asker:
            continue
        d = mentioned.get(r.id)
        # A robot kept to its target keeps its locks, less the goals found
        # (the state releases those on its own).
        kept = [g for g in r.locks if g not in found] if r.alive else []
        assignments.append((r.id, d.locks if d is not None and d.interrupt else kept))
    for rid, locks in assignments:
        for g in locks:
            if g not in ctx.goals:
                raise InvalidAnswer(f"lock {g!r} is not a goal")
            if g in found:
                raise InvalidAnswer(f"lock {g!r} is a goal already found", "lock_conflict")
            if holders.get(g, rid) != rid:
                raise InvalidAnswer(f"goal {g!r} locked by robots {holders[g]} and {rid}", "lock_conflict")
            holders[g] = rid
    response = Response(action=c.response.action, stance=c.response.stance,
                        locks=list(dict.fromkeys(c.response.locks)), thoughts=c.response.thoughts.strip())
    others = [Directive(robot=d.robot, interrupt=d.interrupt, action=d.action if d.interrupt else None,
                        locks=list(dict.fromkeys(d.locks)), thoughts=d.thoughts.strip()) for d in c.others]
    return Coordination(response=response, others=others)


def answer_json(obj) -> str:
    """The JSON text a backend returns, as a model would write it."""
    return json.dumps(msgspec.to_builtins(obj))
