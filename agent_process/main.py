"""`camon-agent --id N`: one robot as one OS process.

It declares its liveliness token, receives its observations on
agent/<id>/obs, and answers each with an action on agent/<id>/act. With
`--policy camon` (the default) it is the full robot: map, rooms, planner,
and its team through the leadership runtime; `random-walk` and `scripted`
are map-less policies for smoke tests and benchmarks.
"""

from __future__ import annotations

import argparse
import logging
import queue
import sys

import zenoh

from camon.policies import RandomWalk, Scripted
from camon.proc import LOG_LEVELS, setup_logging, stop_on_signals
from camon.protocol import Action, Keys, MalformedMessage, Observation, Score, decode, encode
from camon.simclient import SimClient, SimError
from camon.zconf import ConfigError, make_config, open_session

log = logging.getLogger("camon.agent")
POLICIES = {"random-walk": RandomWalk, "scripted": Scripted}
ORGANIZATIONS = ("camon", "fixed-leader", "broadcast", "independent")


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="camon-agent", description="One CAMON robot as one process.")
    p.add_argument("--id", type=int, required=True, help="robot id, 0..N-1")
    p.add_argument("--team", default="default", help="team name (default: default)")
    p.add_argument("--connect", action="append", default=[], metavar="ENDPOINT",
                   help="Zenoh endpoint of the simulator or a router, e.g. tcp/127.0.0.1:7447 (repeatable)")
    p.add_argument("--listen", action="append", default=[], metavar="ENDPOINT", help="Zenoh endpoint to listen on")
    p.add_argument("--mode", default="client", choices=("client", "peer"), help="Zenoh mode (default client)")
    p.add_argument("--config", metavar="FILE", help="Zenoh JSON5 configuration file")
    p.add_argument("--policy", default="camon", choices=["camon", *sorted(POLICIES)],
                   help="camon: the full robot (default); random-walk, scripted: map-less test policies")
    p.add_argument("--organization", default="camon", choices=ORGANIZATIONS,
                   help="how the team decides (default camon: the migrating leader)")
    p.add_argument("--planner", default="commonsense", choices=("commonsense", "openai"),
                   help="commonsense (embedded, no network) or openai (any OpenAI-compatible endpoint)")
    p.add_argument("--describer", default="semantic", choices=("semantic", "openai"),
                   help="room descriptions: semantic (from the map, default) or openai (a vision model on the last "
                        "frame of each room's panorama, falling back to semantic; uses --llm-base-url/--llm-model)")
    p.add_argument("--llm-base-url", help="for --planner openai, e.g. http://127.0.0.1:8000/v1")
    p.add_argument("--llm-model", help="for --planner openai: the model name")
    p.add_argument("--conversation", metavar="FILE", help="append this robot's prompts and answers (JSON lines)")
    p.add_argument("--lease-ms", type=int, help="Zenoh link lease: how soon a hung peer is noticed")
    p.add_argument("--seed", type=int, default=0, help="seed of the policy's random choices")
    p.add_argument("--wait", type=float, default=120.0, help="seconds to wait for the simulator's episode")
    p.add_argument("--obs-timeout", type=float, default=120.0, metavar="S",
                   help="mid-episode, give up (exit 1) after this many seconds without an observation: the "
                        "simulator or the router is gone for good (default 120)")
    p.add_argument("--stay", action="store_true", help="keep serving after the episode ends (default: exit)")
    p.add_argument("--log-level", default="info", choices=LOG_LEVELS)
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    setup_logging(args.log_level, f"agent {args.id}")
    if args.id < 0:
        print(f"camon-agent: --id must be >= 0, got {args.id}", file=sys.stderr)
        return 2
    try:
        keys = Keys(args.team)
        conf = make_config(args.mode, args.listen, args.connect, args.config, lease_ms=args.lease_ms)
        if "openai" in (args.planner, args.describer) and not (args.llm_base_url and args.llm_model):
            raise ValueError("--planner openai and --describer openai need --llm-base-url and --llm-model")
        if args.obs_timeout <= 0:
            raise ValueError(f"--obs-timeout must be positive, got {args.obs_timeout}")
    except (ConfigError, ValueError) as e:
        print(f"camon-agent: {e}", file=sys.stderr)
        return 2
    stop = stop_on_signals()
    try:
        session = open_session(conf, wait_s=args.wait, stop=stop)
    except ConfigError as e:
        print(f"camon-agent: {e}", file=sys.stderr)
        return 1
    try:
        if args.policy == "camon":
            from agent_process.robot import CamonRobot

            return CamonRobot(session, keys, args).run(stop)
        return Robot(session, keys, args.id, POLICIES[args.policy](args.seed + 1000 * args.id),
                     stay=args.stay, wait_s=args.wait).run(stop)
    finally:
        session.close()
        log.info("stopped")


class Robot:
    def __init__(self, session: zenoh.Session, keys: Keys, rid: int, policy, stay: bool = False,
                 wait_s: float = 120.0):
        self.session = session
        self.keys = keys
        self.id = rid
        self.policy = policy
        self.stay = stay
        self.wait_s = wait_s
        self.sim = SimClient(session, keys)
        self.events: queue.SimpleQueue = queue.SimpleQueue()
        self.episode = 0
        self.malformed = 0

    def run(self, stop) -> int:
        s = self.session
        cb = zenoh.handlers.Callback
        put = self.events.put
        sub_obs = s.declare_subscriber(self.keys.obs(self.id), cb(lambda smp: put(("obs", smp.payload.to_bytes())),
                                                                  None, indirect=False))
        sub_score = s.declare_subscriber(self.keys.score, cb(lambda smp: put(("score", smp.payload.to_bytes())),
                                                             None, indirect=False))
        pub = s.declare_publisher(self.keys.act(self.id), congestion_control=zenoh.CongestionControl.BLOCK)
        token = s.liveliness().declare_token(self.keys.alive_agent(self.id))
        try:
            try:
                info = self.sim.wait_for_episode(self.wait_s, stop)
            except SimError as e:
                if stop.is_set():
                    return 0
                log.error("%s", e)
                return 1
            self._new_episode(info.episode, info.goals)
            # The observation may have been published before we subscribed.
            try:
                put(("obs", None, self.sim.observe(self.id)))
            except SimError as e:
                log.warning("no first observation yet: %s", e)
            last_step = -1
            while not stop.is_set():
                try:
                    event = self.events.get(timeout=0.2)
                except queue.Empty:
                    continue
                if event[0] == "score":
                    self._on_score(event[1])
                    continue
                try:
                    obs = event[2] if len(event) > 2 else decode(event[1], Observation)
                    rgb, depth, semantic, _ = obs.arrays()
                except MalformedMessage as e:
                    self.malformed += 1
                    log.warning("dropped a malformed observation (%d so far): %s", self.malformed, e)
                    continue
                if obs.robot != self.id or obs.episode < self.episode:
                    continue
                if obs.episode > self.episode:
                    try:
                        info = self.sim.info()
                        self._new_episode(info.episode, info.goals)
                        last_step = -1
                    except SimError as e:
                        log.warning("%s", e)
                        continue
                if obs.found and obs.found_category:
                    self.policy_found(obs.found_category)
                if obs.done:
                    log.info("episode %d over for me at step %d", obs.episode, obs.step)
                    if not self.stay:
                        return 0
                    continue
                if obs.step <= last_step:
                    continue  # a republished observation already answered
                last_step = obs.step
                action = self.policy.act(depth, semantic, obs.collided)
                pub.put(encode(Action(episode=obs.episode, robot=self.id, step=obs.step, action=action)))
            return 0
        finally:
            token.undeclare()
            sub_obs.undeclare()
            sub_score.undeclare()
            pub.undeclare()

    def _new_episode(self, episode: int, goals: list[str]) -> None:
        self.episode = episode
        if hasattr(self.policy, "set_goals"):
            self.policy.set_goals(goals)
        log.info("episode %d, goals %s", episode, goals)

    def policy_found(self, category: str) -> None:
        if hasattr(self.policy, "found"):
            self.policy.found.add(category)

    def _on_score(self, payload: bytes) -> None:
        try:
            score = decode(payload, Score)
        except MalformedMessage as e:
            self.malformed += 1
            log.warning("dropped a malformed score (%d so far): %s", self.malformed, e)
            return
        if score.episode == self.episode and hasattr(self.policy, "found"):
            self.policy.found.update(score.found)


if __name__ == "__main__":
    sys.exit(main())
