"""A client process that drives N robots of a running camon-sim over Zenoh
and checks every observation it gets. Run as a separate OS process by the
tests; prints one JSON report on stdout and exits non-zero on any failure."""

from __future__ import annotations

import argparse
import json
import math
import queue
import sys
import time

import numpy as np
import zenoh
from rawsim import RawSim  # this folder: the helpers run as scripts

from camon.bus.zconf import make_config, open_session
from camon.protocol import Action, Keys, Observation, decode, encode

PATTERN = ("forward", "forward", "left", "forward", "right", "forward", "left", "left")


def check(obs: Observation, width: int, height: int, bounds) -> list[str]:
    errors = []
    rgb, depth, sem, inst = obs.arrays()
    if rgb.shape != (height, width, 3) or rgb.dtype != np.uint8:
        errors.append(f"rgb {rgb.shape} {rgb.dtype}")
    if depth.shape != (height, width) or depth.dtype != np.float32:
        errors.append(f"depth {depth.shape} {depth.dtype}")
    if sem.shape != (height, width) or sem.dtype != np.uint8:
        errors.append(f"semantic {sem.shape} {sem.dtype}")
    if inst.shape != (height, width) or inst.dtype != np.uint16:
        errors.append(f"instance {inst.shape} {inst.dtype}")
    valid = depth[depth > 0]
    if valid.size and (valid.min() < 0.5 or valid.max() > 5.0):
        errors.append(f"depth outside [0.5, 5]: {valid.min()}..{valid.max()}")
    x0, y0, x1, y1 = bounds
    if not (x0 < obs.x < x1 and y0 < obs.y < y1 and -math.pi - 1e-6 <= obs.yaw <= math.pi + 1e-6):
        errors.append(f"pose out of the house: {obs.x}, {obs.y}, {obs.yaw}")
    return errors


def main() -> int:
    p = argparse.ArgumentParser()
    p.add_argument("--connect", required=True)
    p.add_argument("--team", required=True)
    p.add_argument("--robots", type=int, default=3)
    p.add_argument("--steps", type=int, default=200)
    p.add_argument("--clock", default="lockstep")
    p.add_argument("--seed", type=int, default=3)
    p.add_argument("--width", type=int, default=320)
    p.add_argument("--height", type=int, default=240)
    p.add_argument("--turns", action="store_true",
                   help="lockstep in turns: act for each robot as its observation comes, and check their order")
    args = p.parse_args()
    keys = Keys(args.team)
    report: dict = {"errors": [], "steps": {}, "poses": {}}
    inbox: queue.SimpleQueue = queue.SimpleQueue()
    with open_session(make_config("client", connect=[args.connect]), wait_s=60) as session:
        sim = RawSim(session, keys)
        sim.wait_for_sim(60)
        cb = zenoh.handlers.Callback
        subs = [session.declare_subscriber(keys.obs(r), cb(lambda s: inbox.put(s.payload.to_bytes()), None,
                                                           indirect=False)) for r in range(args.robots)]
        tokens = [session.liveliness().declare_token(keys.alive_agent(r)) for r in range(args.robots)]
        pubs = {r: session.declare_publisher(keys.act(r), congestion_control=zenoh.CongestionControl.BLOCK)
                for r in range(args.robots)}
        time.sleep(0.5)  # the simulator sees the liveliness tokens before the reset
        # All at once (every action of a round, then every observation) unless
        # --turns: one robot at a time, as the simulator releases them.
        info = sim.reset(args.seed, args.robots, 3, args.steps, clock=args.clock, turns=args.turns)
        report["episode"] = info.episode
        last: dict[int, Observation] = {r: sim.observe(r) for r in range(args.robots)}
        for r, o in last.items():
            if o.step != 0:
                report["errors"].append(f"robot {r} starts at step {o.step}")
        def act(r: int, step: int) -> None:
            sent[r] = PATTERN[(step + r) % len(PATTERN)]
            pubs[r].put(encode(Action(episode=info.episode, robot=r, step=step, action=sent[r])))

        def take(step: int, got: dict[int, Observation], want: int) -> None:
            deadline = time.monotonic() + 30
            while len(got) < want and time.monotonic() < deadline:
                try:
                    o = decode(inbox.get(timeout=1.0), Observation)
                except queue.Empty:
                    continue
                if o.episode == info.episode and o.step == step:
                    if args.turns and not o.done and o.robot != len(got):
                        report["errors"].append(f"step {step}: robot {o.robot}'s turn after {sorted(got)}")
                    got[o.robot] = o

        sent: dict[int, str] = {}
        if args.turns:
            # The first round: robot r's observation only once robot r-1 has
            # acted (the reset's own observations were queried above).
            turn: dict[int, Observation] = {}
            for r in range(args.robots):
                take(0, turn, r + 1)
                if len(turn) != r + 1:
                    report["errors"].append(f"step 0: no turn for robot {r}")
                    break
                act(r, 0)
        for step in range(args.steps):
            if not args.turns:
                for r in range(args.robots):
                    act(r, step)
            got: dict[int, Observation] = {}
            nxt: dict[int, str] = {}
            if args.turns and step + 1 < args.steps:
                for r in range(args.robots):
                    take(step + 1, got, r + 1)
                    if len(got) != r + 1:
                        break
                    time.sleep(0.01)  # nothing more may come until robot r acts
                    if not inbox.empty():
                        report["errors"].append(f"step {step + 1}: an observation before robot {r} acted")
                    nxt[r] = PATTERN[(step + 1 + r) % len(PATTERN)]
                    pubs[r].put(encode(Action(episode=info.episode, robot=r, step=step + 1, action=nxt[r])))
            else:
                take(step + 1, got, args.robots)  # with turns, the last: every robot's at once (done)
            if len(got) < args.robots:
                report["errors"].append(f"step {step}: observations of {sorted(got)} only")
                break
            for r, o in got.items():
                errs = check(o, args.width, args.height, info.bounds)
                report["errors"] += [f"robot {r} step {o.step}: {e}" for e in errs]
                prev = last[r]
                moved = math.hypot(o.x - prev.x, o.y - prev.y)
                dyaw = math.atan2(math.sin(o.yaw - prev.yaw), math.cos(o.yaw - prev.yaw))
                a = sent[r]
                if a == "forward" and not o.collided and abs(moved - 0.25) > 1e-6:
                    report["errors"].append(f"robot {r} step {o.step}: forward moved {moved}")
                if a == "forward" and o.collided and moved > 1e-9:
                    report["errors"].append(f"robot {r} step {o.step}: moved through an obstacle")
                if a in ("left", "right") and (moved > 1e-9 or abs(abs(dyaw) - math.radians(30)) > 1e-6):
                    report["errors"].append(f"robot {r} step {o.step}: turn gave {moved} m, {dyaw} rad")
                last[r] = o
            sent.update(nxt)
            if report["errors"]:
                break
        report["steps"] = {r: o.step for r, o in last.items()}
        report["poses"] = {r: [o.x, o.y, o.yaw] for r, o in last.items()}
        report["done"] = [o.done for o in last.values()]
        for s in subs:
            s.undeclare()
        for t in tokens:
            t.undeclare()
    print(json.dumps(report))
    return 0 if not report["errors"] else 1


if __name__ == "__main__":
    sys.exit(main())
