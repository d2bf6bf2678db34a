"""A hostile client: garbage on every simulator key, then one robot stepped
with valid actions interleaved with bad ones. Prints a JSON report."""

from __future__ import annotations

import argparse
import json
import os
import queue
import sys
import time

import msgspec
import zenoh
from rawsim import RawSim  # this folder: the helpers run as scripts

from camon.bus.zconf import make_config, open_session
from camon.protocol import Action, ErrorReply, Keys, Observation, Score, decode, encode


def main() -> int:
    p = argparse.ArgumentParser()
    p.add_argument("--connect", required=True)
    p.add_argument("--team", required=True)
    p.add_argument("--steps", type=int, default=10)
    args = p.parse_args()
    keys = Keys(args.team)
    report: dict = {"query_errors": [], "errors": []}
    obs_q: queue.SimpleQueue = queue.SimpleQueue()
    scores: list[Score] = []
    with open_session(make_config("client", connect=[args.connect]), wait_s=60) as s:
        sim = RawSim(s, keys)
        sim.wait_for_sim(60)
        # Queries with garbage: each must get an error reply, not silence.
        for payload in (os.urandom(64), b"", b"\xc1", msgspec.msgpack.encode({"op": "explode"}),
                        msgspec.msgpack.encode({"op": "observe", "robot": 99})):
            replies = list(s.get(keys.episode, payload=payload, timeout=5.0))
            if len(replies) != 1 or replies[0].err is None:
                report["errors"].append(f"query {payload[:10]!r}: {len(replies)} replies, not one error")
                continue
            report["query_errors"].append(decode(replies[0].err.payload.to_bytes(), ErrorReply).error)
        replies = list(s.get(keys.episode, timeout=5.0))  # no payload at all
        report["empty_query_is_error"] = len(replies) == 1 and replies[0].err is not None
        cb = zenoh.handlers.Callback
        sub = s.declare_subscriber(keys.obs(0), cb(lambda smp: obs_q.put(smp.payload.to_bytes()), None,
                                                   indirect=False))
        ssub = s.declare_subscriber(keys.score, cb(lambda smp: scores.append(decode(smp.payload.to_bytes(), Score)),
                                                   None, indirect=False))
        token = s.liveliness().declare_token(keys.alive_agent(0))
        time.sleep(0.5)
        info = sim.reset(5, 1, 2, 100, clock="lockstep")
        ep = info.episode
        # Raw garbage on the action keys before any valid action.
        for key in (keys.act(0), keys.act(1), keys.act("x"), keys.act(0) + "/deeper"):
            for junk in (os.urandom(40), b"", b"\x00" * 1000):
                s.put(key, junk)
        step = 0
        for _ in range(args.steps):
            s.put(keys.act(0), encode(Action(episode=ep + 7, robot=0, step=step, action="left")))  # stale episode
            s.put(keys.act(0), encode(Action(episode=ep, robot=0, step=step + 5, action="left")))  # out of order
            s.put(keys.act(1), encode(Action(episode=ep, robot=0, step=step, action="left")))  # wrong key
            s.put(keys.act(0), msgspec.msgpack.encode({"episode": ep, "robot": 0, "step": step, "action": "fly"}))
            s.put(keys.act(0), encode(Action(episode=ep, robot=0, step=step, action="left")))
            deadline = time.monotonic() + 20
            got = None
            while time.monotonic() < deadline:
                try:
                    o = decode(obs_q.get(timeout=1.0), Observation)
                except queue.Empty:
                    continue
                if o.episode == ep and o.step == step + 1:
                    got = o
                    break
            if got is None:
                report["errors"].append(f"no observation for step {step + 1}")
                break
            step += 1
        time.sleep(0.5)
        report["steps"] = step
        last = [sc for sc in scores if sc.episode == ep]
        report["dropped"] = last[-1].dropped if last else {}
        report["robot_steps"] = last[-1].robots[0].steps if last else None
        token.undeclare()
        sub.undeclare()
        ssub.undeclare()
    print(json.dumps(report))
    return 0 if not report["errors"] else 1


if __name__ == "__main__":
    sys.exit(main())
