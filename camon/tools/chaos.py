"""`camon run --chaos`: faults injected into a real episode, from the
launcher. Kills and hangs (SIGKILL, SIGSTOP) of the leader or a member, and
hostile but well-formed messages that another Zenoh client (the launcher's
own session) puts on the team's keys. Each returns the entry the result JSON
records, with what it did."""

from __future__ import annotations

import os
import random
import signal
import sys
import time
from dataclasses import dataclass

from camon.bus import Bus
from camon.protocol import TeamKeys
from camon.tools.procgroup import ProcessGroup

CHAOS_ACTIONS = ("kill-leader", "stop-leader", "kill-agent", "stop-agent", "forge-claim", "forge-ask",
                 "forge-obs", "forge-reset", "forge-alive", "forge-garbage", "forge-points", "forge-big",
                 "forge-finds", "forge-epoch", "forge-flood")


@dataclass(frozen=True)
class Chaos:
    """`kill-leader@120`, `stop-leader@100` (SIGSTOP: a hang), `kill-agent:2@80`;
    `forge-claim@60` and `forge-ask@60`: another Zenoh client (the launcher's
    own session) forges leadership claims (an overflowing epoch, a ghost
    holder, a live robot that never claimed), an ask in a live robot's name,
    (`forge-obs`) a final observation for robot 0 far in the future,
    (`forge-reset`) a reset of the episode without the operator's token,
    (`forge-alive`) liveliness tokens for robots no team has, or
    (`forge-garbage`) random bytes on every leader and team key, and
    findings from the wrong party, (`forge-points`) NaN and out-of-house
    points in interrupts, findings, claims and asks on the keys of the robots
    they name, (`forge-big`) a well-formed ask of 21 MB (one room's
    description) in a member's name, or (`forge-finds`, `forge-finds:ID`)
    team knowledge nobody earned: `found` and `sighted` for every goal in
    every robot's name (or robot ID's) on its own key, and an ask in a
    member's name whose status says every goal is found, or (`forge-epoch`)
    a claim in each robot's name at an epoch just under the codec's ceiling
    (before the first claim, or after a silence), or (`forge-flood`) 2,000
    well-formed asks in the members' names, fifty at a time."""

    action: str
    at: int  # the simulator round
    robot: int | None = None

    @classmethod
    def parse(cls, text: str) -> Chaos:
        what, sep, at = text.partition("@")
        name, _, rid = what.partition(":")
        if not sep or name not in CHAOS_ACTIONS or not at.isdigit() or (rid and not rid.isdigit()) or \
                (name.endswith("agent") != bool(rid) and name != "forge-finds"):
            raise ValueError(f"bad --chaos {text!r}: use kill-leader@ROUND, stop-leader@ROUND, "
                             f"kill-agent:ID@ROUND, stop-agent:ID@ROUND, forge-finds[:ID]@ROUND, or forge-claim, "
                             f"forge-ask, forge-obs, forge-reset, forge-alive, forge-garbage, forge-points, "
                             f"forge-big, forge-epoch, forge-flood @ROUND")
        return cls(name, int(at), int(rid) if rid else None)


async def _ask(bus: Bus, robot: int, payload: bytes, kind: str, timeout: float = 5.0) -> list[str]:
    """The kinds of the replies to an ask put in `robot`'s name on the leader
    key ("not_an_answer" for a reply that is no AskReply)."""
    from camon.protocol import AskReply, decode

    kinds: list[str] = []
    for reply in await bus.request(TeamKeys.leader_ask(robot), payload, kind, timeout=timeout):
        try:
            kinds.append(decode(reply.payload, AskReply).kind)
        except Exception:  # another client's answer, or garbage
            kinds.append("not_an_answer")
    return kinds


def _member_ask(watch, cfg, robot: int, found: list[str] | None = None) -> bytes:
    """An ask robot `robot` could have sent: its own record and step, from
    its telemetry, for room 0 of its map."""
    from camon.protocol import AskRequest, Option, Proposal, RobotRecord, Status, encode

    t = watch.telemetry.get(robot)
    record = RobotRecord(id=robot, position=(t.x, t.y) if t else (0.0, 0.0), locks=list(t.locks) if t else [])
    return encode(AskRequest(asker=robot, epoch_seen=max((c.epoch for _, c in watch.claims), default=0),
                             proposal=Proposal(locks=[], action=0),
                             options=[Option(room=0, type="kitchen", distance=1.0)],
                             status=Status(robot=robot, record=record, found=list(found or []),
                                           steps=t.step if t else 0, max_steps=cfg.max_steps)))


async def _forge(ch: Chaos, watch, bus: Bus, cfg, entry: dict) -> dict:
    """Hostile but well-formed team messages from a client that is no robot."""
    episode = entry.pop("episode")
    from camon.protocol import (
        AskRequest,
        Claim,
        GlobalState,
        Option,
        Proposal,
        RobotRecord,
        Status,
        encode,
        epoch_for,
    )

    holder = watch.holder()
    top = max((c.epoch for _, c in watch.claims), default=0)
    if ch.action in ("forge-reset", "forge-alive", "forge-garbage"):
        return await _forge_other(ch, watch, bus, cfg, entry)
    if ch.action in ("forge-points", "forge-big"):
        return await _forge_values(ch, watch, bus, cfg, entry)
    if ch.action == "forge-finds":
        return await _forge_finds(ch, watch, bus, cfg, entry)
    if ch.action == "forge-flood":
        return await _forge_flood(watch, bus, cfg, entry)
    if ch.action == "forge-epoch":
        from camon.protocol import EPOCH_MAX

        entry["forged"] = []
        for rid in range(cfg.agents):
            c = Claim(holder=rid, epoch=epoch_for(rid, EPOCH_MAX - 4 * cfg.agents, cfg.agents))
            data = encode(c)
            watch.forged.add(data)
            bus.put(TeamKeys.claim(rid), data, "forged_claim")
            entry["forged"].append({"holder": rid, "epoch": c.epoch})
        sys.stderr.write(f"\nchaos: forge-epoch in every robot's name at round {entry['round']}\n")
        return entry
    if ch.action == "forge-obs":
        # The last observation of an episode, for robot 0, far in the future.
        from camon.protocol import Observation, encode

        obs = Observation(episode=episode, robot=0, step=10**9, x=0.0, y=0.0, yaw=0.0, width=1, height=1,
                          rgb=bytes(3), depth=bytes(2), semantic=bytes(1), instance=bytes(2), codec="raw", done=True)
        bus.put(TeamKeys.obs(0), encode(obs), "forged_obs")
        entry["target"] = 0
        sys.stderr.write(f"\nchaos: forge-obs for robot 0 at round {entry['round']}\n")
        return entry
    victims = [r for r in range(cfg.agents) if r != holder]
    if holder is None or not victims:
        entry["skipped"] = "no leader yet" if holder is None else "no robot but the leader"
        return entry
    victim = victims[0]
    entry["target"] = victim
    if ch.action == "forge-claim":
        claims = [Claim(holder=victim, epoch=2**64 - 1),  # an epoch that overflows anything signed
                  Claim(holder=cfg.agents + 90, epoch=top + 1),  # a ghost
                  Claim(holder=victim, epoch=epoch_for(victim, top + 2, cfg.agents), state=GlobalState())]
        entry["forged"] = []
        for c in claims:
            data = encode(c)
            watch.forged.add(data)
            # On the key of the robot it names: without access control nothing
            # on the transport stops it; the claim's own checks must.
            bus.put(TeamKeys.claim(c.holder), data, "forged_claim")
            entry["forged"].append({"holder": c.holder, "epoch": c.epoch})
    else:
        req = AskRequest(asker=victim, epoch_seen=top, proposal=Proposal(locks=[], action=0),
                         status=Status(robot=victim, record=RobotRecord(id=victim)),
                         options=[Option(room=0, type="unknown")])
        entry["replies"] = await _ask(bus, victim, encode(req), "forged_ask", timeout=2.0)
    sys.stderr.write(f"\nchaos: {ch.action} in the name of robot {victim} at round {entry['round']}\n")
    return entry


async def _forge_other(ch: Chaos, watch, bus: Bus, cfg, entry: dict) -> dict:
    from camon.protocol import EpisodeRequest, encode

    if ch.action == "forge-reset":
        req = EpisodeRequest(op="reset", seed=999, agents=1, goals=1, max_steps=5)
        entry["replies"] = [("ok" if r.ok else "error")
                            for r in await bus.request(TeamKeys.RESET, encode(req), "forged_reset", timeout=5.0)]
    elif ch.action == "forge-alive":
        # Held by the launcher's session to the end of the episode.
        entry["tokens"] = [-1, cfg.agents + 5]
        watch.held = [bus.token(TeamKeys.alive_agent(r)) for r in entry["tokens"]]
    else:
        rnd = random.Random(ch.at)
        junk = [b"", b"\xc1", bytes(rnd.getrandbits(8) for _ in range(64)), b"\x93\x01\x02\x03"]
        keys_put = [TeamKeys.claim(0), TeamKeys.interrupt(0, 1), TeamKeys.telemetry(cfg.agents + 7),
                    TeamKeys.telemetry(0), TeamKeys.finding(1), TeamKeys.map(1)]
        for k in keys_put:
            for j in junk:
                bus.put(k, j, "forged_garbage")
        # Well-formed findings from the wrong party: in robot 2's name on
        # robot 1's key, and from a robot no team has.
        from camon.protocol import Finding

        ghost = cfg.agents + 3
        bus.put(TeamKeys.finding(1), encode(Finding(robot=2, category="bed", kind="found")), "forged_garbage")
        bus.put(TeamKeys.finding(ghost), encode(Finding(robot=ghost, category="bed", kind="found")), "forged_garbage")
        # Map patches: in robot 2's name on robot 1's key, from a ghost, and a
        # well-formed one in robot 1's name that says a 10 m square round
        # the house's origin is all obstacle (robot 1 refutes it).
        import zlib

        from camon.protocol import MapPatch

        wall = zlib.compress(b"\x00" * 2500 + b"\xff" * 2500 + b"\x00" * 2500)  # 200 by 100 cells, 3 layers
        for key_robot, robot in ((1, 2), (ghost, ghost), (1, 1)):
            bus.put(TeamKeys.map(key_robot), encode(MapPatch(robot=robot, round=ch.at, row=0, col=0, rows=100,
                                                            cols=200, cells=wall)), "forged_garbage")
        replies = []
        for k in (TeamKeys.leader_ask(0), TeamKeys.ask(0, 1), TeamKeys.ask(1, 0)):
            for j in junk:
                replies += [("ok" if r.ok else "error")
                            for r in await bus.request(k, j, "forged_garbage", timeout=2.0)]
        entry["puts"] = len(keys_put) * len(junk) + 5
        entry["replies"] = replies
    sys.stderr.write(f"\nchaos: {ch.action} at round {entry['round']}\n")
    return entry


async def _forge_values(ch: Chaos, watch, bus: Bus, cfg, entry: dict) -> dict:
    """Values no robot may act on, in well-formed messages on the keys of the
    robots they name (built as plain data: the codec would refuse them)."""
    import msgspec

    from camon.protocol import epoch_for
    from camon.protocol.categories import OBJECT_CATEGORIES

    holder = watch.holder()
    top = max((c.epoch for _, c in watch.claims), default=0)
    if holder is None or cfg.agents < 2:
        entry["skipped"] = "no leader yet" if holder is None else "no robot but the leader"
        return entry
    member = next(r for r in range(cfg.agents) if r != holder)
    entry["target"] = member
    nan, far = float("nan"), 500.0
    room = {"id": 0, "type": "kitchen", "description": "Tiles.", "explored": 0.1, "objects": [],
            "centroid": [nan, nan], "explored_by": [member]}
    record = {"id": member, "position": [far, far], "locks": []}
    status = {"v": 3, "robot": member, "record": record, "rooms": [room], "found": [], "steps": 1, "max_steps": 1}
    ask = {"v": 3, "asker": member, "epoch_seen": top, "proposal": {"locks": [], "action": 0, "thoughts": ""},
           "status": status, "options": [{"room": 0, "type": "kitchen", "distance": nan}]}
    replies: list[str] = []
    if ch.action == "forge-big":
        room["centroid"] = [1.0, 1.0]
        record["position"] = [1.0, 1.0]
        room["description"] = "a very long room " * 1_250_000
        asks = [ask]
    else:
        asks = [ask]
        puts = []
        for r in range(cfg.agents):
            for point in ([nan, nan], [far, -far]):
                puts.append((TeamKeys.interrupt(r, holder), {"v": 3, "epoch": top, "by": holder, "robot": r,
                                                               "point": point, "locks": [], "thoughts": ""}))
            # A sighting of every category: the episode's goals are among them.
            puts += [(TeamKeys.finding(r), {"v": 3, "robot": r, "category": c, "kind": "sighted", "round": 1,
                                            "position": [nan, far]}) for c in OBJECT_CATEGORIES]
        state = {"v": 3, "robots": [record], "rooms": [room], "aliases": {}, "found": [], "locks": []}
        puts.append((TeamKeys.claim(member), {"v": 3, "holder": member, "epoch": epoch_for(member, top + 1, cfg.agents),
                                              "state": state, "why": "grant"}))
        for key, data in puts:
            payload = msgspec.msgpack.encode(data)
            if key.startswith("leader/claim"):
                watch.forged.add(payload)
            bus.put(key, payload, "forged_values")
        entry["puts"] = len(puts)
    for a in asks:
        payload = msgspec.msgpack.encode(a)
        entry["ask_bytes"] = len(payload)
        replies += await _ask(bus, member, payload, "forged_values")
    entry["replies"] = replies
    sys.stderr.write(f"\nchaos: {ch.action} in the name of robot {member} at round {entry['round']}\n")
    return entry


async def _forge_finds(ch: Chaos, watch, bus: Bus, cfg, entry: dict) -> dict:
    """Finds and sightings in the names of robots that made none, and an ask
    whose status says every goal is found (the rest of it the member's own,
    from its telemetry)."""
    from camon.protocol import Finding, encode

    holder = watch.holder()
    goals = list(watch.goals)
    names = [ch.robot] if ch.robot is not None else list(range(cfg.agents))
    puts = 0
    for r in names:
        for g in goals:
            for kind in ("found", "sighted"):
                bus.put(TeamKeys.finding(r), encode(Finding(robot=r, category=g, kind=kind, round=entry["round"])),
                        "forged_finds")
                puts += 1
    entry.update(target=names, puts=puts)
    members = [r for r in range(cfg.agents) if r != holder]
    if holder is not None and members:
        member = members[0]
        entry.update(asker=member, replies=await _ask(bus, member, _member_ask(watch, cfg, member, goals),
                                                      "forged_finds"))
    sys.stderr.write(f"\nchaos: forge-finds in the name of robots {names} at round {entry['round']}\n")
    return entry


FLOOD_ASKS = 2000


async def _forge_flood(watch, bus: Bus, cfg, entry: dict) -> dict:
    """Asks in the members' names, each one a robot could send (its own
    record, from its telemetry), as fast as the leader answers."""
    import asyncio


    holder = watch.holder()
    members = [r for r in range(cfg.agents) if r != holder]
    if holder is None or not members:
        entry["skipped"] = "no leader yet" if holder is None else "no robot but the leader"
        return entry
    asks = [(r, _member_ask(watch, cfg, r)) for r in members]
    kinds: dict[str, int] = {}

    async def one(r: int, payload: bytes) -> None:
        for kind in await _ask(bus, r, payload, "forged_flood"):
            kinds[kind] = kinds.get(kind, 0) + 1

    for start in range(0, FLOOD_ASKS, 50):
        await asyncio.gather(*(one(*asks[i % len(asks)]) for i in range(start, min(FLOOD_ASKS, start + 50))))
    # The rounds it took, as the robots' telemetry (every five steps) tells.
    last_step = max((t.step for t in watch.telemetry.values()), default=entry["round"])
    entry.update(target=members, asks=FLOOD_ASKS, replies=kinds, rounds=max(0, last_step - entry["round"]) + 5)
    sys.stderr.write(f"\nchaos: forge-flood of {FLOOD_ASKS} asks in the names of robots {members} "
                     f"at round {entry['round']}\n")
    return entry


async def do_chaos(ch: Chaos, group: ProcessGroup, watch, rnd: int, bus: Bus, cfg, episode: int = 0) -> dict:
    if ch.action.startswith("forge"):
        return await _forge(ch, watch, bus, cfg, {"action": ch.action, "at": ch.at, "round": rnd,
                                                  "target": None, "t": time.time(), "episode": episode})
    target = watch.holder() if ch.action.endswith("leader") else ch.robot
    entry = {"action": ch.action, "at": ch.at, "round": rnd, "target": target, "t": time.time()}
    proc = group.procs.get(f"agent{target}") if target is not None else None
    if proc is None or proc.poll() is not None:
        entry["skipped"] = "no such live robot" if target is not None else "no leader yet"
        return entry
    os.kill(proc.pid, signal.SIGKILL if ch.action.startswith("kill") else signal.SIGSTOP)
    sys.stderr.write(f"\nchaos: {ch.action} robot {target} at round {rnd}\n")
    return entry
