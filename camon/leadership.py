"""Comm-triggered dynamic leadership (DESIGN section 4) as a pure state
machine: events in, messages and state out. No Zenoh, no threads, no clocks:
the process code (camon/runtime.py) feeds it and sends what it returns.

- Bootstrap: the robot with the lowest id collects every robot's first status
  and becomes leader at epoch 1.
- Ask: a member sends its proposal and its own state to the holder; the
  holder merges the state into the global state S_g, coordinates (the planner
  runs outside, between `serve` and `grant`), and replies with the response,
  S_g and leadership at epoch + 1. It sends the interrupts it decided. The
  asker takes the lead and publishes a claim.
- Fencing: everything carries an epoch; anything older than the highest
  epoch seen is refused or ignored, so two robots never act as leader for the
  same epoch.
- Crash: when the holder is gone, the asker turns to the previous holders in
  the chain, newest first; one of them resumes from the state it handed over,
  merged with the asker's, and hands leadership on at a higher epoch. With
  nobody alive in the chain the asker takes the lead with its own state.
"""

from __future__ import annotations

import math
from typing import Literal

import msgspec

from camon.planning.state import (
    Coordination,
    Directive,
    LeaderContext,
    Option,
    Progress,
    Proposal,
    Response,
    RobotRecord,
    RoomRecord,
)

SAME_ROOM_M = 1.2  # two robots' rooms whose centroids are this close are one room
CHAIN_MAX = 8


class _M(msgspec.Struct, kw_only=True, forbid_unknown_fields=False):
    v: int = 1


class GlobalState(_M):
    """S_g: what the team knows. Rooms have team-wide ids; `aliases` maps a
    robot's own room id ("robot:room") to the team-wide one. Locks are a list
    of (goal, robot) so that a double lock is visible on the wire."""

    robots: list[RobotRecord] = []
    rooms: list[RoomRecord] = []
    aliases: dict[str, int] = {}
    found: list[str] = []
    locks: list[tuple[str, int]] = []
    steps: int = 0
    max_steps: int = 0

    def robot(self, rid: int) -> RobotRecord | None:
        return next((r for r in self.robots if r.id == rid), None)

    def holder_of(self, goal: str) -> int | None:
        return next((rid for g, rid in self.locks if g == goal), None)


class Status(_M):
    """A robot's state, sent with every ask and served for the bootstrap."""

    robot: int
    record: RobotRecord
    rooms: list[RoomRecord] = []
    found: list[str] = []
    steps: int = 0
    max_steps: int = 0


class AskRequest(_M):
    asker: int
    epoch_seen: int
    proposal: Proposal
    status: Status
    options: list[Option]
    recover_from: int | None = None  # the dead holder, when asking a previous one


class AskReply(_M):
    """grant: the response and leadership; answer: the response only (the
    fixed leader); status: a robot's state (broadcast); redirect, error."""

    kind: Literal["grant", "answer", "status", "redirect", "error"]
    epoch: int = 0
    holder: int | None = None
    chain: list[int] = []
    response: Response | None = None
    state: GlobalState | None = None
    status: Status | None = None
    reason: str = ""


class Claim(_M):
    holder: int
    epoch: int
    chain: list[int] = []
    state: GlobalState | None = None


class Interrupt(_M):
    epoch: int
    by: int
    robot: int
    room: int | None = None  # team-wide room id
    local_room: int | None = None  # the robot's own id for it, when known
    point: tuple[float, float] | None = None  # the room's centroid
    locks: list[str] = []
    thoughts: str = ""


# ------------------------------------------------------------------ merging


def merge_status(state: GlobalState, st: Status, goals: list[str]) -> GlobalState:
    """S_g with one robot's status folded in: its record, its rooms (matched
    to known rooms by centroid), its finds. Locks on found goals are dropped."""
    robots = [r for r in state.robots if r.id != st.robot] + [st.record]
    robots.sort(key=lambda r: r.id)
    rooms = {r.id: r for r in state.rooms}
    aliases = dict(state.aliases)
    for room in st.rooms:
        key = f"{st.robot}:{room.id}"
        gid = aliases.get(key)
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
    found = sorted(set(state.found) | set(st.found))
    locks = [(g, rid) for g, rid in state.locks if g not in found and g in goals]
    return GlobalState(robots=robots, rooms=sorted(rooms.values(), key=lambda r: r.id), aliases=aliases,
                       found=found, locks=locks, steps=max(state.steps, st.steps),
                       max_steps=max(state.max_steps, st.max_steps))


def _to_team_room(state: GlobalState, robot: int, local: int | None) -> int | None:
    return None if local is None else state.aliases.get(f"{robot}:{local}")


def _to_local_room(state: GlobalState, robot: int, team_room: int | None) -> int | None:
    if team_room is None:
        return None
    for key, gid in state.aliases.items():
        r, _, local = key.partition(":")
        if gid == team_room and int(r) == robot:
            return int(local)
    return None


def leader_context(state: GlobalState, req: AskRequest, goals: list[str]) -> LeaderContext:
    """Pr*'s input in team-wide room ids. The asker's robot record points at
    team rooms too, and each robot carries its current locks from S_g."""
    held: dict[int, list[str]] = {}
    for g, rid in state.locks:
        held.setdefault(rid, []).append(g)
    robots = []
    for r in state.robots:
        target = _to_team_room(state, r.id, r.target) if r.id == req.asker else r.target
        room = _to_team_room(state, r.id, r.room) if r.id == req.asker else r.room
        robots.append(RobotRecord(id=r.id, position=r.position, room=room, target=target,
                                  locks=sorted(held.get(r.id, [])), alive=r.alive))
    options = []
    seen = set()
    for o in req.options:
        gid = _to_team_room(state, req.asker, o.room)
        if gid is None or gid in seen:
            continue
        seen.add(gid)
        options.append(Option(room=gid, type=o.type, description=o.description, distance=o.distance))
    prop = req.proposal
    action = _to_team_room(state, req.asker, prop.action)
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
    targets = {ctx.asker: c.response.action}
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


class Leadership:
    """One robot's view of the leadership."""

    def __init__(self, me: int, goals: list[str], team_size: int):
        self.me = me
        self.goals = list(goals)
        self.team_size = team_size
        self.epoch = 0  # the highest epoch seen
        self.holder: int | None = None
        self.chain: list[int] = []  # previous holders, oldest first
        self.leading = False
        self.state: GlobalState | None = None  # S_g while leading
        self.handed: GlobalState | None = None  # S_g as last handed over (for recovery)
        self.handed_epoch = 0

    # ------------------------------------------------------------- bootstrap

    def is_bootstrapper(self, alive: set[int]) -> bool:
        return self.me == min(alive | {self.me})

    def bootstrap(self, statuses: list[Status], alive: set[int]) -> Claim | None:
        """The lowest-id live robot takes the lead at epoch 1 from everyone's
        first status. Nothing happens once any leadership was seen."""
        if self.epoch > 0 or not self.is_bootstrapper(alive):
            return None
        state = GlobalState()
        for st in sorted(statuses, key=lambda s: s.robot):
            state = merge_status(state, st, self.goals)
        return self._lead(1, state, [])

    def _lead(self, epoch: int, state: GlobalState, chain: list[int]) -> Claim:
        self.epoch = epoch
        self.holder = self.me
        self.chain = list(chain)[-CHAIN_MAX:]
        self.leading = True
        self.state = state
        return self.current_claim()

    # ------------------------------------------------------------- claims

    def current_claim(self) -> Claim | None:
        """This robot's claim as it stands, while it leads (else None): sent
        again when a robot rejoins that may have missed the newer claims."""
        if not (self.leading and self.holder == self.me):
            return None
        return Claim(holder=self.me, epoch=self.epoch, chain=list(self.chain), state=self.state)

    def on_claim(self, claim: Claim) -> bool:
        """A claim at a higher epoch wins; a leader at a lower one steps down
        (True when this robot just stepped down)."""
        # Claims are ordered by (epoch, holder), like ballots: two robots that
        # took the lead alone at the same epoch (the second after the first
        # died, before its claim arrived) resolve to one.
        if (claim.epoch, claim.holder) <= (self.epoch, self.holder if self.holder is not None else -1):
            return False
        stepped_down = self.leading and claim.holder != self.me
        if stepped_down:
            self.handed, self.handed_epoch = self.state, self.epoch
            self.leading = False
            self.state = None
        self.epoch = claim.epoch
        self.holder = claim.holder
        self.chain = list(claim.chain)
        return stepped_down

    # ------------------------------------------------------------- asking

    def make_ask(self, proposal: Proposal, status: Status, options: list[Option],
                 recover_from: int | None = None) -> AskRequest:
        return AskRequest(asker=self.me, epoch_seen=self.epoch, proposal=proposal, status=status, options=options,
                          recover_from=recover_from)

    def next_target(self, alive: set[int]) -> tuple[str, int | None]:
        """Whom to ask: ("leader", holder) while the holder lives (or is not
        known yet), ("agent", r) for the newest live previous holder when it is
        gone, ("self", None) when nobody in the chain is left."""
        if self.holder is None or self.holder in alive or self.holder == self.me:
            return "leader", self.holder
        for r in reversed(self.chain):
            if r in alive and r != self.me:
                return "agent", r
        # Nobody who led is left. The lowest live id takes the lead, as at the
        # bootstrap, so that two askers cannot both lead alone.
        lowest = min(alive | {self.me})
        if lowest == self.me:
            return "self", None
        return "agent", lowest

    def take_lead_alone(self, status: Status) -> Claim:
        """Nobody who led is left: lead with what this robot knows."""
        base = self.handed if self.handed is not None else GlobalState()
        state = merge_status(base, status, self.goals)
        chain = [*self.chain, self.holder] if self.holder is not None else list(self.chain)
        return self._lead(self.epoch + 1, state, chain)

    def on_reply(self, reply: AskReply) -> Claim | None:
        """The asker takes the lead granted by a reply (unless a newer epoch
        was seen meanwhile, then the grant is stale and ignored)."""
        if reply.kind != "grant" or reply.state is None or reply.epoch <= self.epoch:
            return None
        return self._lead(reply.epoch, reply.state, reply.chain)

    # ------------------------------------------------------------- serving

    def check(self, req: AskRequest, alive: set[int], recovering: bool = False) -> AskReply | None:
        """An error or redirect reply for a request that must not be served
        (None: serve it). Leadership never passes to something that is not a
        live robot of the team with a valid request."""
        if req.asker == self.me:
            return AskReply(kind="error", reason="a robot does not ask itself over the network")
        if req.asker not in alive:
            return AskReply(kind="error", reason=f"robot {req.asker} is not a live robot of this team")
        if not 0 <= req.asker < 10_000 or req.status.robot != req.asker or req.status.record.id != req.asker:
            return AskReply(kind="error", reason="the status is not the asker's own")
        bad = [g for g in req.proposal.locks if g not in self.goals]
        if bad:
            return AskReply(kind="error", reason=f"locks on goals {bad} that the team does not have")
        if not req.options or req.proposal.action not in {o.room for o in req.options}:
            return AskReply(kind="error", reason="the proposal's room is not among its options")
        if req.epoch_seen > self.epoch:
            return AskReply(kind="redirect", epoch=self.epoch, holder=self.holder,
                            reason=f"epoch {req.epoch_seen} is newer than mine ({self.epoch})")
        if recovering and not self.leading:
            if req.recover_from is None or req.recover_from in alive:
                return AskReply(kind="redirect", epoch=self.epoch, holder=self.holder,
                                reason="the holder is alive: ask it")
            if self.holder not in (None, req.recover_from, req.asker, self.me) and self.holder in alive:
                # Leadership has moved on since the asker's last claim (I
                # handed it to a live robot, perhaps in a recovery just now).
                return AskReply(kind="redirect", epoch=self.epoch, holder=self.holder,
                                reason=f"robot {self.holder} leads now")
            chain_alive = [r for r in self.chain if r in alive and r != self.me]
            if self.handed is None and not self.leading and (chain_alive or self.me != min(alive)):
                return AskReply(kind="redirect", epoch=self.epoch, holder=self.holder,
                                reason="I never led: nothing to resume from")
            return None
        if not self.leading:
            return AskReply(kind="redirect", epoch=self.epoch, holder=self.holder, reason="not the leader")
        return None

    def serve(self, req: AskRequest, alive: set[int], recovering: bool = False
              ) -> tuple[LeaderContext | None, AskReply | None, GlobalState | None]:
        """(context for the planner, None, merged state) or (None, refusal, None)."""
        refusal = self.check(req, alive, recovering)
        if refusal is not None:
            return None, refusal, None
        base = self.state if self.leading else self.handed
        state = merge_status(base or GlobalState(), req.status, self.goals)
        state = _mark_alive(state, alive)
        ctx = leader_context(state, req, self.goals)
        if not ctx.asker_options:
            return None, AskReply(kind="error", reason="none of the options is a known room"), None
        return ctx, None, state

    def grant(self, req: AskRequest, ctx: LeaderContext, state: GlobalState, c: Coordination,
              recovering: bool = False) -> tuple[AskReply, list[Interrupt]]:
        """Hand leadership to the asker at a higher epoch, with S_g, and the
        interrupts for the others. This robot stops leading."""
        new_state = apply_coordination(state, ctx, c)
        epoch = max(self.epoch, req.epoch_seen) + 1
        chain = ([*self.chain, self.me] if self.me not in self.chain[-1:] else list(self.chain))[-CHAIN_MAX:]
        local = _to_local_room(new_state, req.asker, c.response.action)
        response = msgspec.structs.replace(c.response, action=local if local is not None else c.response.action)
        interrupts = self._interrupts(new_state, c.others, epoch)
        self.handed, self.handed_epoch = new_state, epoch
        self.leading = False
        self.state = None
        self.epoch = epoch
        self.holder = req.asker
        self.chain = chain
        return AskReply(kind="grant", epoch=epoch, holder=req.asker, chain=chain, response=response,
                        state=new_state), interrupts

    def decide_as_leader(self, ctx: LeaderContext, state: GlobalState, c: Coordination
                         ) -> tuple[Response, list[Interrupt]]:
        """A decision that keeps the lead: the leader asking itself, or the
        fixed leader answering a member. The response is in the asker's own
        room ids; the interrupts are for the others."""
        new_state = apply_coordination(state, ctx, c)
        self.state = new_state
        local = _to_local_room(new_state, ctx.asker, c.response.action)
        response = msgspec.structs.replace(c.response, action=local if local is not None else c.response.action)
        return response, self._interrupts(new_state, c.others, self.epoch)

    def own_context(self, req: AskRequest, alive: set[int]) -> tuple[LeaderContext | None, GlobalState | None]:
        state = merge_status(self.state or GlobalState(), req.status, self.goals)
        state = _mark_alive(state, alive)
        ctx = leader_context(state, req, self.goals)
        return (ctx, state) if ctx.asker_options else (None, None)

    def _interrupts(self, state: GlobalState, directives: list[Directive], epoch: int) -> list[Interrupt]:
        out = []
        rooms = {r.id: r for r in state.rooms}
        for d in directives:
            if not d.interrupt:
                continue
            room = rooms.get(d.action) if d.action is not None else None
            out.append(Interrupt(epoch=epoch, by=self.me, robot=d.robot, room=d.action,
                                 local_room=_to_local_room(state, d.robot, d.action),
                                 point=room.centroid if room else None, locks=list(d.locks), thoughts=d.thoughts))
        return out

    def on_interrupt(self, msg: Interrupt) -> bool:
        """Accept an interrupt for me that is not older than what I have seen."""
        if msg.robot != self.me or msg.epoch < self.epoch:
            return False
        return True


def _mark_alive(state: GlobalState, alive: set[int]) -> GlobalState:
    robots = [msgspec.structs.replace(r, alive=r.id in alive) for r in state.robots]
    locks = [(g, rid) for g, rid in state.locks if rid in alive]
    return msgspec.structs.replace(state, robots=robots, locks=locks)


def lock_violations(state: GlobalState) -> tuple[int, int]:
    """(double locks, locks on found goals) in a state: both must be 0."""
    goals = [g for g, _ in state.locks]
    double = len(goals) - len(set(goals))
    found = sum(1 for g in goals if g in state.found)
    return double, found
