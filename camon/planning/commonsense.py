"""The embedded planner: deterministic, no network. Object-room priors, the
rooms' exploration, distances and the team state decide the room and the
locks; as leader it resolves conflicts and interrupts robots whose target was
explored by another. It answers with the same JSON a model would, and the
answer goes through the same validation."""

from __future__ import annotations

import math
from typing import Literal

from camon.planning.priors import prior
from camon.planning.prompts import answer_json, validate_coordination, validate_proposal
from camon.planning.state import (
    Coordination,
    Directive,
    LeaderContext,
    MemberContext,
    Option,
    Proposal,
    Response,
    RoomRecord,
)
from camon.protocol.settings import SEARCHED

EXPLORED = SEARCHED  # a room this explored has nothing left to find
DISTANCE_SCALE_M = 6.0  # a room this far away is worth half as much
LOCK_AT = 0.5  # lock a goal when the room very likely holds it
SHARED_ROOM_PENALTY = 0.3  # a room another robot is heading to is worth this much
SEEN = 2.0  # the worth of a goal already seen in a room, against a prior of at most 1


def goal_chance(goal: str, room_type: str, room: RoomRecord | None) -> float:
    """How likely the room still holds a `goal` we can go and find."""
    if room is not None and goal in room.objects:
        # Seen: certain, and its spot is known, so it needs no search.
        return SEEN

    explored = room.explored if room is not None else 0.0
    if explored >= EXPLORED:
        return 0.0
    return prior(goal, room_type) * (1.0 - explored)


def room_value(goals: list[str], option: Option, room: RoomRecord | None, heading_there: int) -> float:
    v = sum(goal_chance(g, option.type, room) for g in goals)
    # A little for unexplored space even when no open goal is likely there:
    # a robot is never idle, and room types can be wrong.
    v += 0.05 * (1.0 - (room.explored if room is not None else 0.0))
    v *= SHARED_ROOM_PENALTY ** heading_there
    return v / (1.0 + option.distance / DISTANCE_SCALE_M)


def _rank(goals: list[str], options: list[Option], rooms: dict[int, RoomRecord],
          heading: dict[int, int]) -> list[tuple[float, Option]]:
    scored = [(room_value(goals, o, rooms.get(o.room), heading.get(o.room, 0)), o) for o in options]
    return sorted(scored, key=lambda t: (-t[0], t[1].distance, t[1].room))


def _locks_for(goals: list[str], option: Option, room: RoomRecord | None) -> list[str]:
    chances = sorted(((goal_chance(g, option.type, room), g) for g in goals), key=lambda t: (-t[0], t[1]))
    return [g for c, g in chances if c >= LOCK_AT]


def _why(goals: list[str], option: Option, room: RoomRecord | None, locks: list[str]) -> str:
    seen = [g for g in goals if room is not None and g in room.objects]
    kind = option.type.replace("_", " ")
    if seen:
        reason = f"a {seen[0].replace('_', ' ')} was seen in room {option.room}"
    else:
        best = max(goals, key=lambda g: goal_chance(g, option.type, room), default=None)
        if best is not None and goal_chance(best, option.type, room) > 0:
            reason = (f"room {option.room} looks like a {kind}, where a {best.replace('_', ' ')} is likely "
                      f"({prior(best, option.type):.0%})")
        else:
            reason = f"room {option.room} ({kind}) is the nearest unexplored space"
    lock = f" I lock {', '.join(locks)}." if locks else ""
    return f"{reason[0].upper()}{reason[1:]}, {option.distance:.1f} m away.{lock}"


class CommonsensePlanner:
    """The `commonsense` backend. Methods are async like every backend's."""

    name = "commonsense"

    def propose_answer(self, ctx: MemberContext) -> str:
        if not ctx.options:
            raise ValueError("a proposal needs at least one optional action")
        taken = set(ctx.progress.found) | ctx.others_locks()
        open_goals = [g for g in ctx.goals if g not in taken]
        # All goals held by others: still search, for what they may miss.
        search = open_goals or [g for g in ctx.goals if g not in ctx.progress.found]
        rooms = {r.id: r for r in ctx.rooms}
        heading: dict[int, int] = {}
        for r in ctx.robots:
            if r.id != ctx.agent and r.alive and r.target is not None:
                heading[r.target] = heading.get(r.target, 0) + 1
        _, best = _rank(search, ctx.options, rooms, heading)[0]
        locks = _locks_for(open_goals, best, rooms.get(best.room))
        return answer_json(Proposal(locks=locks, action=best.room, thoughts=_why(search, best, rooms.get(best.room),
                                                                                  locks)))

    def coordinate_answer(self, ctx: LeaderContext) -> str:
        found = set(ctx.progress.found)
        rooms = {r.id: r for r in ctx.rooms}
        live_others = [r for r in ctx.robots if r.id != ctx.asker and r.alive]
        remaining = [g for g in ctx.goals if g not in found]
        # Locks held by the others stay theirs, except found goals; a lost
        # robot's locks are released.
        held = {g: r.id for r in live_others for g in r.locks if g not in found}
        directives: dict[int, Directive] = {}

        def open_for(rid: int) -> list[str]:
            return [g for g in remaining if held.get(g, rid) == rid]

        # The asker: its proposal is supported unless the team has searched
        # that room, another robot heads there, or a room where a remaining
        # goal was seen is on offer (the asker's options carry every team
        # room it may be sent to, not only the ones it knows).
        targets = {r.target: r.id for r in live_others if r.target is not None}
        proposal = ctx.proposal
        chosen = next(o for o in ctx.asker_options if o.room == proposal.action)
        wanted = open_for(ctx.asker) or remaining

        def searched(rid: int) -> bool:
            return rid in rooms and rooms[rid].explored >= EXPLORED

        def sighting(rid: int) -> str | None:
            return next((g for g in wanted if rid in rooms and g in rooms[rid].objects), None)

        free = [o for o in ctx.asker_options if o.room not in targets and not searched(o.room)]
        stance: Literal["support", "oppose"] = "support"
        thoughts = f"Go to room {chosen.room} as you propose."
        alt = _rank(wanted, free, rooms, {})[0][1] if free else None
        if alt is not None and alt.room != chosen.room:
            kind = alt.type.replace("_", " ")
            if searched(chosen.room):
                stance = "oppose"
                thoughts = f"Room {chosen.room} has been searched by the team; search room {alt.room} ({kind}) instead."
            elif chosen.room in targets:
                stance = "oppose"
                thoughts = (f"Robot {targets[chosen.room]} is already heading to room {chosen.room}; "
                            f"search room {alt.room} ({kind}) instead.")
            elif sighting(alt.room) is not None and sighting(chosen.room) is None:
                stance = "oppose"
                thoughts = (f"A {sighting(alt.room).replace('_', ' ')} was seen in room {alt.room} and nobody "
                            f"goes for it; go there instead of room {chosen.room}.")
            if stance == "oppose":
                chosen = alt
        if stance == "support":
            locks = [g for g in proposal.locks if g in remaining and held.get(g, ctx.asker) == ctx.asker]
        else:
            locks = _locks_for(open_for(ctx.asker), chosen, rooms.get(chosen.room))
        for g in locks:
            held[g] = ctx.asker
        targets_now = {chosen.room} | set(targets)

        # The others: a robot whose target was explored is sent elsewhere;
        # locks on goals already found are released.
        for r in sorted(live_others, key=lambda r: r.id):
            target_room = rooms.get(r.target) if r.target is not None else None
            stale_target = target_room is not None and target_room.explored >= EXPLORED
            stale_locks = [g for g in r.locks if g in found]
            if not stale_target and not stale_locks:
                directives[r.id] = Directive(robot=r.id, interrupt=False, locks=[g for g in r.locks])
                continue
            for g in r.locks:
                if held.get(g) == r.id:
                    del held[g]
            action = r.target
            why = f"Goal {', '.join(stale_locks)} was found; your lock is released." if stale_locks else ""
            if stale_target or action is None:
                candidates = [
                    Option(room=rm.id, type=rm.type, description=rm.description,
                           distance=math.dist(r.position, rm.centroid))
                    for rm in ctx.rooms if rm.explored < EXPLORED and rm.id not in targets_now
                ]
                if candidates:
                    _, best = _rank(open_for(r.id) or remaining, candidates, rooms, {})[0]
                    action = best.room
                    why = (f"Room {r.target} has been explored already; go to room {best.room} "
                           f"({best.type.replace('_', ' ')}) instead. " + why).strip()
                else:
                    why = (f"Room {r.target} has been explored already and no other room is open; "
                           f"keep going. " + why).strip()
            new_room = rooms.get(action) if action is not None else None
            new_locks = [] if new_room is None else _locks_for(
                open_for(r.id), Option(room=new_room.id, type=new_room.type), new_room)
            # Interrupted only when its target changes: a released lock needs no
            # message (finds reach every robot on their own).
            changed = action is not None and action != r.target
            if not changed:
                new_locks = [g for g in r.locks if g not in found]
            for g in new_locks:
                held[g] = r.id
            if action is not None:
                targets_now.add(action)
            directives[r.id] = Directive(robot=r.id, interrupt=changed, action=action if changed else None,
                                         locks=new_locks, thoughts=why)
        for r in ctx.robots:
            if r.id != ctx.asker and not r.alive:
                directives[r.id] = Directive(robot=r.id, interrupt=False, locks=[],
                                             thoughts="Lost contact: its locks are released.")
        response = Response(action=chosen.room, stance=stance, locks=locks, thoughts=thoughts)
        return answer_json(Coordination(response=response, others=[directives[k] for k in sorted(directives)]))

    async def propose(self, ctx: MemberContext) -> Proposal:
        return validate_proposal(self.propose_answer(ctx), ctx)

    async def coordinate(self, ctx: LeaderContext) -> Coordination:
        return validate_coordination(self.coordinate_answer(ctx), ctx)
