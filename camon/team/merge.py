"""Merging what robots report into the global state S_g, the leader's
context from it, the coordination applied to it, and its invariants."""

from __future__ import annotations

import math

import msgspec

from camon.planning.state import Coordination, LeaderContext, Progress
from camon.protocol import (
    SEARCHED,
    AskRequest,
    GlobalState,
    Option,
    Proposal,
    RobotRecord,
    RoomRecord,
    Status,
)
from camon.team.checks import ROOMS_MAX

SAME_ROOM_M = 1.2  # two robots' rooms whose centroids are this close are one room
DETOUR = 1.4  # a path through a house is about this much longer than the straight line


def merge_status(state: GlobalState, st: Status, goals: list[str]) -> GlobalState:
    """S_g with one robot's status folded in: its record, its rooms (matched
    to known rooms by centroid), its finds. Locks on found goals are dropped.
    The record's room and target come in the robot's own ids and are kept in
    the team's, as every other room id in S_g is."""
    rooms = {r.id: r for r in state.rooms}
    aliases = dict(state.aliases)
    for room in st.rooms:
        key = f"{st.robot}:{room.id}"
        gid = aliases.get(key)
        if gid is None and len(rooms) >= ROOMS_MAX:
            continue  # no house has so many: an S_g past it would be refused by every receiver
        if gid is None:
            near = [r for r in rooms.values() if math.dist(r.centroid, room.centroid) < SAME_ROOM_M]
            gid = min(near, key=lambda r: math.dist(r.centroid, room.centroid)).id if near else \
                max([*rooms, -1]) + 1
            aliases[key] = gid
        old = rooms.get(gid)
        if old is None:
            rooms[gid] = RoomRecord(id=gid, type=room.type, description=room.description, explored=room.explored,
                                    objects=sorted(set(room.objects)), centroid=room.centroid,
                                    explored_by=sorted(set(room.explored_by)))
        else:
            better = room.explored >= old.explored
            rooms[gid] = RoomRecord(
                id=gid, type=room.type if better and room.type != "unknown" else old.type,
                description=room.description if better else old.description,
                explored=max(old.explored, room.explored), objects=sorted(set(old.objects) | set(room.objects)),
                centroid=old.centroid, explored_by=sorted(set(old.explored_by) | set(room.explored_by)))
    record = msgspec.structs.replace(st.record, room=_team_id(aliases, st.robot, st.record.room),
                                     target=_team_id(aliases, st.robot, st.record.target))
    robots = sorted([r for r in state.robots if r.id != st.robot] + [record], key=lambda r: r.id)
    found = sorted(set(state.found) | set(st.found))
    locks = [(g, rid) for g, rid in state.locks if g not in found and g in goals]
    return GlobalState(robots=robots, rooms=sorted(rooms.values(), key=lambda r: r.id), aliases=aliases,
                       found=found, locks=locks, steps=max(state.steps, st.steps),
                       max_steps=max(state.max_steps, st.max_steps))


def _team_id(aliases: dict[str, int], robot: int, local: int | None) -> int | None:
    return None if local is None else aliases.get(f"{robot}:{local}")


def to_local_room(state: GlobalState, robot: int, team_room: int | None) -> int | None:
    if team_room is None:
        return None
    for key, gid in state.aliases.items():
        r, _, local = key.partition(":")
        if gid == team_room and int(r) == robot:
            return int(local)
    return None


def rooms_known_to(state: GlobalState, robot: int) -> set[int]:
    """The team room ids this robot has an alias for (rooms on its own map)."""
    return {gid for key, gid in state.aliases.items() if key.partition(":")[0] == str(robot)}


def leader_context(state: GlobalState, req: AskRequest, goals: list[str]) -> LeaderContext:
    """Pr*'s input in team-wide room ids (S_g's robot records are in them
    already), each robot with its current locks from S_g."""
    held: dict[int, list[str]] = {}
    for g, rid in state.locks:
        held.setdefault(rid, []).append(g)
    robots = [msgspec.structs.replace(r, locks=sorted(held.get(r.id, []))) for r in state.robots]
    options = []
    seen = set()
    for o in req.options:
        gid = _team_id(state.aliases, req.asker, o.room)
        if gid is None or gid in seen:
            continue
        seen.add(gid)
        options.append(Option(room=gid, type=o.type, description=o.description, distance=o.distance))
    # Rooms only teammates know are options too (the asker is sent to their
    # centroid): a room it knows but did not offer it has searched or cannot
    # reach, so those stay out.
    known_to_asker = rooms_known_to(state, req.asker)
    here = req.status.record.position
    for room in state.rooms:
        if room.id in seen or room.id in known_to_asker or room.explored >= SEARCHED:
            continue
        options.append(Option(room=room.id, type=room.type, description=room.description or "known to the team",
                              distance=round(DETOUR * math.dist(here, room.centroid), 2)))
    prop = req.proposal
    action = _team_id(state.aliases, req.asker, prop.action)
    proposal = Proposal(locks=prop.locks, action=action if action is not None else (options[0].room if options
                                                                                    else -1),
                        thoughts=prop.thoughts)
    return LeaderContext(asker=req.asker, proposal=proposal, goals=goals,
                         progress=Progress(found=list(state.found), steps=state.steps, max_steps=state.max_steps),
                         rooms=list(state.rooms), robots=robots, asker_options=options)


def apply_coordination(state: GlobalState, ctx: LeaderContext, c: Coordination) -> GlobalState:
    """S_g after the leader's decision: targets and locks as decided."""
    locks = {g: rid for g, rid in state.locks}
    for g in [g for g, rid in locks.items() if rid == ctx.asker]:
        del locks[g]
    for g in c.response.locks:
        locks[g] = ctx.asker
    targets: dict[int, int | None] = {ctx.asker: c.response.action}
    for d in c.others:
        if d.interrupt:
            for g in [g for g, rid in locks.items() if rid == d.robot]:
                del locks[g]
            for g in d.locks:
                locks[g] = d.robot
            targets[d.robot] = d.action
    robots = []
    for r in state.robots:
        if r.id in targets:
            r = msgspec.structs.replace(r, target=targets[r.id])
        if not r.alive:
            for g in [g for g, rid in locks.items() if rid == r.id]:
                del locks[g]
        robots.append(r)
    return msgspec.structs.replace(state, robots=robots, locks=sorted(locks.items()))


# ------------------------------------------------------------------ the machine


def mark_alive(state: GlobalState, alive: set[int]) -> GlobalState:
    robots = [msgspec.structs.replace(r, alive=r.id in alive) for r in state.robots]
    locks = [(g, rid) for g, rid in state.locks if rid in alive]
    return msgspec.structs.replace(state, robots=robots, locks=locks)


def teammates(st: GlobalState | None, me: int, sightings: dict[str, int], alive: set[int]) -> list[RobotRecord]:
    """The other robots as robot `me` sees them in S_g: where they are,
    their targets in its own room ids (where it knows the room), and their
    locks, a goal a teammate saw and goes for counting as locked by it."""
    held: dict[int, list[str]] = {}
    for g, rid in (st.locks if st is not None else []):
        held.setdefault(rid, []).append(g)
    for g, rid in sightings.items():
        if g not in held.get(rid, []):
            held.setdefault(rid, []).append(g)
    robots = {r.id: r for r in st.robots} if st is not None else {}
    return [RobotRecord(id=rid, position=robots[rid].position if rid in robots else (0.0, 0.0),
                        target=to_local_room(st, me, robots[rid].target) if st is not None and rid in robots
                        else None,
                        locks=sorted(held.get(rid, [])),
                        alive=robots[rid].alive if rid in robots else rid in alive)
            for rid in sorted(set(robots) | set(held)) if rid != me]
