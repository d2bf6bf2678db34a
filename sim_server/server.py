"""The simulator as a Zenoh service (DESIGN section 2).

One thread owns the World: Zenoh callbacks only put events on a queue (they
run on Zenoh's own threads, which must never block), and the main loop
decodes, validates, steps, renders and publishes.

Clocks:
- lockstep: a round is stepped when every live robot that still has steps has
  sent its action for its current observation; robots whose liveliness token
  vanished stop holding up the round.
- realtime: each action is applied as it arrives.
"""

from __future__ import annotations

import hmac
import logging
import queue
import threading
import time
from collections import Counter

import cv2
import zenoh

from camon.protocol import (
    Action,
    EpisodeInfo,
    EpisodeRequest,
    ErrorReply,
    Frame,
    Keys,
    MalformedMessage,
    Observation,
    RobotScore,
    RoomInfo,
    Score,
    decode,
    encode,
)
from sim_server.plan import PlanView
from sim_server.world import Observation as WorldObservation
from sim_server.world import World, WorldConfig

log = logging.getLogger("camon.sim")


def to_wire(episode: int, o: WorldObservation) -> Observation:
    return Observation(
        episode=episode, robot=o.robot, step=o.step, x=o.pose.x, y=o.pose.y, yaw=o.pose.yaw,
        width=o.rgb.shape[1], height=o.rgb.shape[0], rgb=o.rgb.tobytes(), depth=o.depth.tobytes(),
        semantic=o.semantic.tobytes(), instance=o.instance.tobytes(), collided=o.collided,
        found=None if o.found is None else o.found.success,
        found_category=None if o.found is None else o.found.category, done=o.done,
    )


class SimServer:
    def __init__(self, session: zenoh.Session, keys: Keys, config: WorldConfig | None = None,
                 clock: str = "lockstep", frame_hz: float = 2.0, join_timeout_s: float = 60.0,
                 rejoin_grace_s: float = 20.0, operator_token: str | None = None):
        if clock not in ("lockstep", "realtime"):
            raise ValueError(f"clock must be lockstep or realtime, got {clock!r}")
        self.session = session
        self.keys = keys
        # With a token, only the operator who knows it resets an episode:
        # another client's reset is refused, and the episode goes on.
        self.operator_token = operator_token or None
        self.world = World(config or WorldConfig())
        self.clock = clock
        self.frame_hz = frame_hz
        self.join_timeout_s = join_timeout_s
        # Every robot gone at once is more likely this server's own link (a
        # router restart, a cut cable) than the whole team dying: the episode
        # only ends that way if none is back within this grace.
        self.rejoin_grace_s = rejoin_grace_s
        self._all_gone_at: float | None = None
        self.episode = 0
        self.round = 0
        self.dropped: Counter[str] = Counter()
        self.present: set[int] = set()  # robots whose liveliness token is there
        self.seen: set[int] = set()
        self.pending: dict[int, str] = {}
        self._events: queue.SimpleQueue = queue.SimpleQueue()
        self._entities: list = []
        self._obs_pub: dict[int, zenoh.Publisher] = {}
        self._plan: PlanView | None = None
        self._last_frame = 0.0
        self._reset_at = 0.0
        self._last_warn: dict[str, float] = {}
        self._final_sent = False

    # ------------------------------------------------------------- wiring

    def start(self) -> None:
        s = self.session
        put = self._events.put
        cb = zenoh.handlers.Callback
        self._entities.append(
            s.declare_queryable(self.keys.episode, cb(lambda q: put(("query", q)), None, indirect=False)))
        # Resets and observations on keys of their own: under access control
        # only the operator may query sim/reset, robot N only agent/N/observe.
        self._entities.append(
            s.declare_queryable(self.keys.reset, cb(lambda q: put(("query", q)), None, indirect=False)))
        self._entities.append(
            s.declare_queryable(self.keys.observe(), cb(lambda q: put(("query", q)), None, indirect=False)))
        self._entities.append(s.declare_subscriber(self.keys.act(), cb(
            lambda smp: put(("act", smp.payload.to_bytes(), str(smp.key_expr))), None, indirect=False)))
        self._entities.append(s.liveliness().declare_subscriber(self.keys.alive_agent(), cb(
            lambda smp: put(("alive", str(smp.key_expr), smp.kind == zenoh.SampleKind.PUT)), None, indirect=False),
            history=True))
        self._score_pub = s.declare_publisher(self.keys.score, congestion_control=zenoh.CongestionControl.BLOCK)
        self._frame_pub = s.declare_publisher(self.keys.frame)
        self._token = s.liveliness().declare_token(self.keys.alive_sim)
        log.info("simulator serving team %r (clock %s)", self.keys.team, self.clock)

    def close(self) -> None:
        for e in self._entities:
            try:
                e.undeclare()
            except Exception:  # already gone with the session
                pass
        self._entities.clear()
        self.world.close()

    # ------------------------------------------------------------- loop

    def run(self, stop: threading.Event) -> None:
        while not stop.is_set():
            try:
                event = self._events.get(timeout=0.1)
            except queue.Empty:
                self._tick()
                continue
            kind = event[0]
            try:
                if kind == "query":
                    self._on_query(event[1])
                elif kind == "act":
                    self._on_act(event[1], event[2])
                elif kind == "alive":
                    self._on_alive(event[1], event[2])
            except Exception:  # one bad event must never stop the simulator
                log.exception("error handling %s event", kind)
                self.dropped["error"] += 1
            self._tick()

    def _warn(self, what: str, msg: str, *args) -> None:
        self.dropped[what] += 1
        now = time.monotonic()
        if now - self._last_warn.get(what, 0.0) > 2.0:
            self._last_warn[what] = now
            log.warning("dropped (%s, %d so far): " + msg, what, self.dropped[what], *args)

    def _tick(self) -> None:
        if self.world.house is None:
            return
        # Robots that never joined stop holding up the end of the episode.
        if self.join_timeout_s and time.monotonic() - self._reset_at > self.join_timeout_s:
            for rid, r in self.world.robots.items():
                if rid not in self.seen and r.alive:
                    log.warning("robot %d never joined: retired", rid)
                    self.world.retire(rid)
                    self._publish_score(force=True)
        now = time.monotonic()
        if self._all_gone_at is not None and not self._final_sent and self._episode_done():
            log.warning("no robot came back within %.0f s: the episode ends", self.rejoin_grace_s)
            self._publish_score(force=True)
        if self.frame_hz > 0 and now - self._last_frame >= 1.0 / self.frame_hz:
            self._last_frame = now
            self._publish_frame()

    # ------------------------------------------------------------- queries

    def _on_query(self, query: zenoh.Query) -> None:
        with query:
            payload = query.payload
            try:
                if payload is None:
                    raise MalformedMessage("empty sim/episode query: send an EpisodeRequest")
                req = decode(payload.to_bytes(), EpisodeRequest)
            except MalformedMessage as e:
                self._warn("malformed_query", "%s", e)
                query.reply_err(encode(ErrorReply(error=str(e))))
                return
            key = str(query.key_expr)
            try:
                if key == self.keys.reset:
                    if req.op != "reset":
                        raise ValueError(f"{key} takes resets only")
                elif key.endswith("/observe"):
                    if req.op != "observe" or Keys.robot_of(key) != req.robot:
                        self._warn("foreign_observe", "an observe query for robot %s on %s", req.robot, key)
                        raise ValueError(f"{key} takes the observe of its own robot only")
                elif req.op != "info":
                    raise ValueError(f"{key} answers info only: resets go to {self.keys.reset}, observations "
                                     f"to {self.keys.observe()}")
                if req.op == "reset":
                    if self.operator_token is not None and not hmac.compare_digest(req.token, self.operator_token):
                        self._warn("foreign_reset", "a reset without the operator's token")
                        raise ValueError("a reset needs the operator's token (CAMON_OPERATOR_TOKEN of camon-sim)")
                    reply = self.reset(req)
                elif req.op == "info":
                    if self.world.house is None:
                        raise ValueError("no episode yet: send a reset first")
                    reply = self.info()
                else:
                    if self.world.house is None:
                        raise ValueError("no episode yet: send a reset first")
                    reply = to_wire(self.episode, self.world.observation(req.robot))
            except ValueError as e:
                query.reply_err(encode(ErrorReply(error=str(e))))
                return
            query.reply(query.key_expr, encode(reply))

    def info(self) -> EpisodeInfo:
        w = self.world
        return EpisodeInfo(
            episode=self.episode, seed=w.seed, agents=w.config.num_robots, goals=list(w.goals),
            max_steps=w.config.max_steps, clock=self.clock, done=w.done, round=self.round,
            bounds=w.house.bounds.as_tuple(),
            rooms=[RoomInfo(id=r.id, type=r.type, rect=r.rect.as_tuple()) for r in w.house.rooms],
            house=w.config.house,
        )

    def reset(self, req: EpisodeRequest) -> EpisodeInfo:
        if req.clock is not None:
            self.clock = req.clock
        t0 = time.monotonic()
        self.world.reset(req.seed, num_robots=req.agents, num_goals=req.goals, max_steps=req.max_steps,
                         house=req.house)
        self.world.oracle.shortest(frozenset(self.world.goals))  # geodesics now, not mid-episode
        self.episode += 1
        self.round = 0
        self.pending.clear()
        self.seen = {r for r in self.present if r in self.world.robots}
        self._reset_at = time.monotonic()
        self._final_sent = False
        self._all_gone_at = None
        self._plan = PlanView(self.world.house, px_per_m=30.0)
        log.info("episode %d: seed %d, %d robots, goals %s (%.2f s)", self.episode, req.seed, req.agents,
                 self.world.goals, time.monotonic() - t0)
        for rid in self.world.robots:
            if rid in self.present:
                self._publish_obs(self.world.observation(rid))
        self._publish_score(force=True)
        return self.info()

    # ------------------------------------------------------------- robots

    def _on_alive(self, key: str, present: bool) -> None:
        rid = Keys.robot_of(key)
        if rid is None:
            return
        if self.world.house is not None and rid not in self.world.robots:
            # A token for no robot of this episode changes nothing in it (another
            # client's, or a robot of the next episode: remembered for its reset).
            if present:
                self.present.add(rid)
                self._warn("alive_foreign", "liveliness token %s", key)
            else:
                self.present.discard(rid)
            return
        if present:
            self.present.add(rid)
            self.seen.add(rid)
            self._all_gone_at = None
            if self.world.house is not None and rid in self.world.robots:
                log.info("robot %d is alive", rid)
                self.world.revive(rid)
                self._publish_obs(self.world.observation(rid))
        else:
            self.present.discard(rid)
            self.pending.pop(rid, None)
            if self.world.house is not None and rid in self.world.robots:
                log.warning("robot %d is gone", rid)
                self.world.retire(rid)
                if not any(r.alive for r in self.world.robots.values()):
                    self._all_gone_at = time.monotonic()
                self._advance()
                self._publish_score(force=True)

    def _on_act(self, payload: bytes, key: str) -> None:
        try:
            act = decode(payload, Action)
        except MalformedMessage as e:
            self._warn("malformed", "on %s: %s", key, e)
            return
        w = self.world
        if w.house is None or act.episode != self.episode:
            self._warn("stale_episode", "action of episode %s (now %s)", act.episode, self.episode)
            return
        if act.robot not in w.robots or Keys.robot_of(key) != act.robot:
            self._warn("unknown_robot", "action for robot %s on %s", act.robot, key)
            return
        robot = w.robots[act.robot]
        if w.robot_done(act.robot):
            self._warn("finished", "robot %d has no steps left", act.robot)
            return
        if act.step != robot.steps:
            self._warn("out_of_order", "robot %d sent step %d, expected %d", act.robot, act.step, robot.steps)
            return
        if not robot.alive:
            w.revive(act.robot)
        if self.clock == "realtime":
            self._step({act.robot: act.action})
            return
        if act.robot in self.pending:
            self._warn("duplicate", "robot %d sent step %d twice", act.robot, act.step)
            return
        self.pending[act.robot] = act.action
        self._advance()

    def _advance(self) -> None:
        if self.clock != "lockstep" or self.world.house is None:
            return
        waiting = {rid for rid in self.present if rid in self.world.robots and not self.world.robot_done(rid)}
        if self.pending and waiting <= set(self.pending):
            actions, self.pending = self.pending, {}
            self._step(actions)

    def _step(self, actions: dict[int, str]) -> None:
        result = self.world.step(actions)
        self.round += 1
        for o in result.observations.values():
            self._publish_obs(o)
        if result.done:
            # Whoever ended the episode, every robot gets a last observation
            # (the world skips robots after the last find: they would wait).
            for rid in self.world.robots:
                if rid not in result.observations:
                    last = self.world.observation(rid)
                    last.done = True
                    self._publish_obs(last)
        self._publish_score(force=self.clock == "lockstep" or result.done)

    # ------------------------------------------------------------- publishing

    def _publish_obs(self, o: WorldObservation) -> None:
        pub = self._obs_pub.get(o.robot)
        if pub is None:
            pub = self._obs_pub[o.robot] = self.session.declare_publisher(
                self.keys.obs(o.robot), congestion_control=zenoh.CongestionControl.BLOCK)
        pub.put(encode(to_wire(self.episode, o)))

    def _episode_done(self) -> bool:
        w = self.world
        if not w.done:
            return False
        if self._all_gone_at is None or all(g in w.found for g in w.goals):
            return True
        if all(r.steps >= w.config.max_steps for r in w.robots.values()):
            return True
        return time.monotonic() - self._all_gone_at >= self.rejoin_grace_s

    def _publish_score(self, force: bool = False) -> None:
        w = self.world
        done = self._episode_done()
        if done and self._final_sent and not force:
            return
        m = w.score()
        score = Score(
            episode=self.episode, round=self.round, done=done, goals=list(w.goals), found=list(m.pop("found", [])),
            metrics={k: float(v) for k, v in m.items()},
            robots=[RobotScore(id=r.id, steps=r.steps, path_length=r.path_length, collisions=r.collisions,
                               alive=r.alive, x=r.pose.x, y=r.pose.y, yaw=r.pose.yaw) for r in w.robots.values()],
            dropped=dict(self.dropped),
        )
        self._score_pub.put(encode(score))
        if done and not self._final_sent:
            self._final_sent = True
            log.info("episode %d done after %d rounds: %s", self.episode, self.round, score.metrics)

    def _publish_frame(self) -> None:
        if self._plan is None:
            return
        w = self.world
        img = self._plan.with_robots([(r.id, r.pose.x, r.pose.y, r.pose.yaw) for r in w.robots.values()],
                                     goals_found=[inst for (_, _, inst) in w.found.values()])
        ok, jpeg = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, 80])
        if ok:
            p, b = self._plan, w.house.bounds
            self._frame_pub.put(encode(Frame(episode=self.episode, round=self.round, jpeg=jpeg.tobytes(),
                                             x0=b.x0, y0=b.y0, px_per_m=p.s, margin=p.m, width=p.w, height=p.h)))
