"""Peers for `camon bench comm`, each its own OS process:

- `--raw`: a bare Zenoh queryable that answers every get with 2 KB: the
  limit a leader ask is compared against.
- `--robot N`: a robot's team runtime (organization camon) without the
  simulator or the robot's loop, asking whenever it does not lead, so that
  two of them pass the leadership back and forth; prints its ask RTTs as JSON.
  With `--announce`, each decision the team served is also put on
  `bench/served/<id>` with its wall-clock time (`camon bench failover`), and
  with `--rejoin` it never bootstraps (a robot started again after a kill).
  With `--pace-s S` it waits a drawn time (exponential, mean S) before each
  ask instead of the fixed gap, and serves on until every robot of the
  team has made its asks (`camon bench comm`'s team at size).
"""

from __future__ import annotations

import argparse
import asyncio
import json
import sys
import time

from camon.bus.zconf import make_config, open_session

# A robot asks seconds after a handoff, not microseconds. The bench robots
# wait this long before each ask, and the raw get it is compared against is
# sent at the same pace: after an idle gap every hop (client, router,
# queryable) wakes from sleep, which costs a raw get twice its back-to-back
# time on this machine (measured: 0.56 ms back to back, 1.13 ms after 20 ms).
ASK_GAP_S = 0.02


def _router(endpoint: str, seconds: float) -> int:
    with open_session(make_config("router", listen=[endpoint])):
        time.sleep(seconds)
    return 0


def _raw(endpoint: str, team: str, seconds: float) -> int:
    import zenoh

    payload = bytes(2048)
    with open_session(make_config("client", connect=[endpoint]), wait_s=30) as s:
        def reply(q):
            with q:
                q.reply(q.key_expr, payload)

        qa = s.declare_queryable(f"camon/{team}/bench/raw", zenoh.handlers.Callback(reply, None, indirect=False))
        tok = s.liveliness().declare_token(f"camon/{team}/alive/bench/raw")
        time.sleep(seconds)
        tok.undeclare()
        qa.undeclare()
    return 0


class _Scratch:
    """What TeamRuntime needs of a robot: a status, a history."""

    def __init__(self):
        self.history: list = []


def _robot(endpoint: str, team: str, rid: int, agents: int, asks: int, seconds: float, announce: bool = False,
           rejoin: bool = False, pace_s: float = 0.0) -> int:
    with open_session(make_config("client", connect=[endpoint]), wait_s=30) as s:
        return asyncio.run(_robot_on_bus(s, team, rid, agents, asks, seconds, announce, rejoin, pace_s))


async def _robot_on_bus(session, team: str, rid: int, agents: int, asks: int, seconds: float, announce: bool,
                        rejoin: bool, pace_s: float = 0.0) -> int:
    import numpy as np

    from camon.bus import ZenohBus
    from camon.planning import MemberContext, Option, Planner, Progress, RobotRecord, RoomRecord, tokens
    from camon.protocol import Status, TeamKeys
    from camon.team import TeamRuntime

    goals = ["bed", "toilet", "sofa"]
    rooms = [RoomRecord(id=k, type=t, explored=0.2, centroid=(3.0 * k, 0.0))
             for k, t in enumerate(["bedroom", "bathroom", "living_room", "kitchen"])]
    options = [Option(room=r.id, type=r.type, distance=2.0 + r.id) for r in rooms]
    # As a robot does at start-up: the token counter's first count reads its
    # ranks (0.4 s), which the bootstrap leader's first served ask paid.
    tokens.warm()
    bus = ZenohBus(session, f"camon/{team}")
    planner = Planner(robot=rid)
    rt = TeamRuntime(bus, rid, goals, agents, "camon", planner)
    # A robot with fixed rooms.
    rt.status = lambda: Status(robot=rid, record=RobotRecord(id=rid, position=(1.0 * rid, 0.0)),  # type: ignore[method-assign]
                               rooms=rooms, steps=1, max_steps=100)
    rt.start()
    # Alive only once it listens: robot 0 bootstraps when it sees every
    # token, and a robot that missed the bootstrap claim would wait for a
    # holder forever (a team of 2 did, 1 run in 9).
    bus.token(TeamKeys.alive_agent(rid))
    deadline = time.monotonic() + 20 + agents  # 32 processes start in about 30 s on 2 cores
    while len(rt.alive()) < agents and time.monotonic() < deadline:
        await asyncio.sleep(0.05)
    if rid == 0 and not rejoin:
        await rt.maybe_bootstrap()
    scratch = _Scratch()
    rtts: list[float] = []
    sources: dict[str, int] = {}
    rng = np.random.default_rng(rid)
    began = time.monotonic()
    end = began + seconds
    polled = 0.0
    while len(rtts) < asks and time.monotonic() < end:
        if rt.lead.leading or rt.lead.holder is None:
            if pace_s and rt.lead.leading and time.monotonic() - polled > 0.2:
                # The leader of a team whose others have all made their asks
                # is asked no more, and cannot ask anyone: it is done too.
                polled = time.monotonic()
                if len(set(await bus.alive("bench/done/*")) - {f"bench/done/{rid}"}) >= agents - 1:
                    break
            # Wait to be asked (or for the bootstrap claim). Paced, a robot
            # leads for seconds: polling every 0.5 ms then kept a core busy
            # for nothing (the asks are served by their own callbacks), and a
            # team of 32 on 2 cores paid for it in every hop.
            await asyncio.sleep(0.01 if pace_s else 0.0005)
            continue
        # Also lets the new holder's queryable reach the router first, so
        # the figure is the ask itself and not the transit retry.
        await asyncio.sleep(max(ASK_GAP_S, float(rng.exponential(pace_s))) if pace_s else ASK_GAP_S)
        if rt.lead.leading:
            continue  # a teammate's ask made it the leader while it waited
        ctx = MemberContext(agent=rid, goals=goals, progress=Progress(steps=1, max_steps=100), rooms=rooms,
                            robots=[RobotRecord(id=rid)], options=options)
        proposal = await planner.propose(ctx)
        t0 = time.perf_counter()
        a = await rt.decide(scratch, ctx, proposal)  # type: ignore[arg-type]  # the parts of an Agent it reads
        sources[a.source] = sources.get(a.source, 0) + 1
        if a.source == "leader":
            rtts.append((time.perf_counter() - t0) * 1000)
        if announce and a.source != "fallback":
            bus.put(f"bench/served/{rid}", json.dumps({"t": time.time(), "source": a.source}).encode(), "bench")
    asked_s = time.monotonic() - began
    if pace_s:
        # Serve the others' asks until they are all done, as a team's
        # leader would: a robot that left would take the lead with it.
        # (Seen at any poll: a robot leaves only once it has seen them all.)
        bus.token(f"bench/done/{rid}")
        seen: set[str] = set()
        while len(seen) < agents and time.monotonic() < end + 30:
            seen |= set(await bus.alive("bench/done/*"))
            await asyncio.sleep(0.1)
        await asyncio.sleep(0.5)
    else:
        await asyncio.sleep(0.5)  # serve the other's last ask
    print(json.dumps({"robot": rid, "rtt_ms": rtts, "sent": dict(bus.stats.sent),
                      "sources": sources, "asked_s": round(asked_s, 2),
                      "fallbacks": dict(rt.stats.fallbacks),
                      "supersessions": rt.stats.supersessions, "grants_taken_back": rt.stats.grants_taken_back,
                      "get_ms": bus.stats.request_ms.get("ask", []),
                      "serve_ms": bus.stats.serve_ms.get("leader_ask", []),
                      "bridge": {"batches": bus.bridge.batches, "items": bus.bridge.items}}), flush=True)
    rt.close()
    bus.close()
    return 0


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m camon.tools.benchpeer")
    p.add_argument("--connect", required=True)
    p.add_argument("--team", required=True)
    p.add_argument("--raw", action="store_true")
    p.add_argument("--router", action="store_true", help="just a Zenoh router listening on --connect")
    p.add_argument("--robot", type=int)
    p.add_argument("--agents", type=int, default=2)
    p.add_argument("--asks", type=int, default=200)
    p.add_argument("--seconds", type=float, default=60.0)
    p.add_argument("--announce", action="store_true", help="put every served decision on bench/served/<id>")
    p.add_argument("--rejoin", action="store_true", help="never bootstrap: started again after a kill")
    p.add_argument("--pace-s", type=float, default=0.0,
                   help="mean of the drawn wait before each ask (0: the fixed 20 ms gap)")
    args = p.parse_args(argv)
    if args.router:
        return _router(args.connect, args.seconds)
    if args.raw:
        return _raw(args.connect, args.team, args.seconds)
    return _robot(args.connect, args.team, args.robot, args.agents, args.asks, args.seconds, args.announce,
                  args.rejoin, args.pace_s)


if __name__ == "__main__":
    sys.exit(main())
