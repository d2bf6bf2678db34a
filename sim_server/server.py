"""The simulator as a Zenoh service.

One asyncio loop owns the World and decodes, validates, steps, renders and
publishes; all goes over the bus: actions and liveliness as subscriptions;
resets, infos and observe queries as requests; observations, scores, frames as puts.

Clocks:
- lockstep: a round is stepped when every live robot that still has steps has
  sent its action for its current observation; robots whose liveliness token
  vanished stop holding up the round. In turns (the default): the robots of
  a round see their observations one at a time, in id order, each once the
  one before has acted, so whatever they say to each other while deciding
  happens in one order and the episode is a function of its configuration.
- realtime: each action is applied as it arrives.
"""

from __future__ import annotations

import asyncio
import hmac
import logging
import time
from collections import Counter

from camon.bus import Bus
from camon.protocol import (
    Action,
    EpisodeInfo,
    EpisodeRequest,
    ErrorReply,
    Keys,
    MalformedMessage,
    Message,
    RoomInfo,
    TeamKeys,
    decode,
    encode,
)
from sim_server.config import SimConfig
from sim_server.plan import PlanView
from sim_server.wire import frame_message, observation_message, score_message
from sim_server.world import Observation as WorldObservation
from sim_server.world import World, WorldConfig

log = logging.getLogger("camon.sim")
TURN_RESEND_S = 30.0  # a turn's observation with no action by then is sent again (a lost message;
# a robot thinking that long, a language model say, drops the copy, counted)


class SimServer:
    def __init__(self, bus: Bus, team: str = "default", config: WorldConfig | None = None,
                 clock: str = "lockstep", frame_hz: float = 2.0, join_timeout_s: float = 60.0,
                 rejoin_grace_s: float = 20.0, operator_token: str | None = None, turns: bool = True):
        if clock not in ("lockstep", "realtime"):
            raise ValueError(f"clock must be lockstep or realtime, got {clock!r}")
        self.bus = bus
        self.team = team
        # With a token, only the operator who knows it resets an episode:
        # another client's reset is refused, and the episode goes on.
        self.operator_token = operator_token or None
        self.router_id = ""  # this process's Zenoh id, when it routes the team's traffic (EpisodeInfo.router)
        self.world = World(config or WorldConfig())
        self.clock = clock
        self.turns = turns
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
        self.left: set[int] = set()  # robots whose token went (and has not come back)
        self.seen: set[int] = set()
        self.pending: dict[int, str] = {}
        self.causes: dict[int, str] = {}  # why each pending action was taken (Action.cause)
        # Turns: the round's observations as rendered, and whose turn it is
        # (its observation is out, its action not in yet), since when.
        self._held: dict[int, WorldObservation] = {}
        self._turn: tuple[int, float] | None = None
        self._stepping = False
        self._handles: list = []
        self._subs: list = []
        self._plan: PlanView | None = None
        self._last_frame = 0.0
        self._reset_at = 0.0
        self._last_warn: dict[str, float] = {}
        self._final_sent = False

    @classmethod
    def from_config(cls, bus: Bus, cfg: SimConfig, operator_token: str | None = None) -> SimServer:
        return cls(bus, cfg.team, cfg.world(), clock=cfg.clock, frame_hz=cfg.frame_hz,
                   join_timeout_s=cfg.join_timeout_s, rejoin_grace_s=cfg.rejoin_grace_s,
                   operator_token=operator_token)

    # ------------------------------------------------------------- wiring

    def start(self) -> None:
        """Declare the simulator's keys (inside the loop)."""
        bus = self.bus
        # Resets and observations on keys of their own: under access control
        # only the operator may query sim/reset, robot N only agent/N/observe.
        self._handles = [bus.serve(TeamKeys.EPISODE, self._serve_query, "episode"),
                         bus.serve(TeamKeys.RESET, self._serve_query, "reset"),
                         bus.serve(TeamKeys.observe("*"), self._serve_query, "observe"),
                         bus.token(TeamKeys.ALIVE_SIM)]
        self._subs = [bus.subscribe(TeamKeys.act("*"), "act"), bus.watch(TeamKeys.ALIVE_AGENTS)]
        log.info("simulator serving team %r (clock %s)", self.team, self.clock)

    def close(self) -> None:
        for h in self._handles + self._subs:
            h.close()
        self._handles, self._subs = [], []
        self.world.close()

    # ------------------------------------------------------------- loop

    async def run(self, stop: asyncio.Event) -> None:
        acts, alive = self._subs
        error: Exception | None = None
        async with asyncio.TaskGroup() as tg:
            # The consumers run as long as the simulator does: cancelled when it ends.
            consumers = [tg.create_task(self._consume(acts, lambda s: self._on_act(s.payload, s.key), "act")),
                         tg.create_task(self._consume(alive, lambda p: self._on_alive(p.key, p.present), "alive"))]
            try:
                while not stop.is_set():
                    self._tick()
                    try:
                        await asyncio.wait_for(stop.wait(), 0.1)
                    except TimeoutError:
                        pass
            except Exception as e:  # raised as itself once the consumers are down, not in a group
                error = e
            finally:
                for t in consumers:
                    t.cancel()
        if error is not None:
            raise error

    async def _consume(self, sub, handle, kind: str) -> None:
        async for item in sub:
            try:
                handle(item)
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
                    self._advance()  # the others' actions of this round may be all there is now
        now = time.monotonic()
        if self._turn is not None and now - self._turn[1] > TURN_RESEND_S:
            # An observation or its action lost on the way (a link cut and
            # back): the robot acts on it, or sends its action again.
            rid = self._turn[0]
            self._turn = (rid, now)
            if rid in self._held and rid in self.present:
                self._publish_obs(self._held[rid])
        if self._all_gone_at is not None and not self._final_sent and self._episode_done():
            log.warning("no robot came back within %.0f s: the episode ends", self.rejoin_grace_s)
            self._publish_score(force=True)
        if self.frame_hz > 0 and now - self._last_frame >= 1.0 / self.frame_hz:
            self._last_frame = now
            self._publish_frame()

    # ------------------------------------------------------------- queries

    async def _serve_query(self, key: str, payload: bytes) -> tuple[bool, bytes]:
        try:
            req = decode(payload, EpisodeRequest)
        except MalformedMessage as e:
            self._warn("malformed_query", "%s", e)
            return False, encode(ErrorReply(error=f"send an EpisodeRequest on {key}: {e}"))
        try:
            if key == TeamKeys.RESET:
                if req.op != "reset":
                    raise ValueError(f"{key} takes resets only")
            elif key.endswith("/observe"):
                if req.op != "observe" or Keys.robot_of(key) != req.robot:
                    self._warn("foreign_observe", "an observe query for robot %s on %s", req.robot, key)
                    raise ValueError(f"{key} takes the observe of its own robot only")
            elif req.op != "info":
                raise ValueError(f"{key} answers info only: resets go to {TeamKeys.RESET}, observations to "
                                 f"{TeamKeys.observe('<id>')}")
            if req.op == "reset":
                if self.operator_token is not None and not hmac.compare_digest(req.token, self.operator_token):
                    self._warn("foreign_reset", "a reset without the operator's token")
                    raise ValueError("a reset needs the operator's token (CAMON_OPERATOR_TOKEN of camon-sim)")
                reply: Message = self.reset(req)
            elif self.world.house is None:
                raise ValueError("no episode yet: send a reset first")
            elif req.op == "info":
                reply = self.info()
            elif req.robot not in self.world.robots:
                raise ValueError(f"robot {req.robot} is not in episode {self.episode}")
            else:
                reply = observation_message(self.episode, self.world.observation(req.robot))
        except ValueError as e:
            return False, encode(ErrorReply(error=str(e)))
        return True, encode(reply)

    def info(self) -> EpisodeInfo:
        w = self.world
        return EpisodeInfo(
            episode=self.episode, seed=w.seed, agents=w.config.num_robots, goals=list(w.goals),
            max_steps=w.config.max_steps, clock=self.clock,  # type: ignore[arg-type]  # checked in __init__
            done=w.done, round=self.round, turns=self._in_turns(),
            rgb=w.rgb, bounds=w.house.bounds.as_tuple(),
            rooms=[RoomInfo(id=r.id, type=r.type, rect=r.rect.as_tuple()) for r in w.house.rooms],
            house=w.config.house, camera=w.config.camera,  # type: ignore[arg-type]  # checked by WorldConfig
            router=self.router_id,
        )

    def reset(self, req: EpisodeRequest) -> EpisodeInfo:
        if req.clock is not None:
            self.clock = req.clock
        if req.turns is not None:
            self.turns = req.turns
        t0 = time.monotonic()
        self.world.reset(req.seed, num_robots=req.agents, num_goals=req.goals, max_steps=req.max_steps,
                         house=req.house, rgb=req.rgb, starts=req.starts)
        self.world.oracle.shortest(frozenset(self.world.goals))  # geodesics now, not mid-episode
        self.episode += 1
        self.round = 0
        self.pending.clear()
        self.causes.clear()
        self.seen = {r for r in self.present if r in self.world.robots}
        self._reset_at = time.monotonic()
        self._final_sent = False
        self._all_gone_at = None
        self._plan = PlanView(self.world.house, px_per_m=30.0)
        log.info("episode %d: seed %d, %d robots, goals %s (%.2f s)", self.episode, req.seed, req.agents,
                 self.world.goals, time.monotonic() - t0)
        self._held = {rid: self.world.observation(rid) for rid in self.world.robots}
        self._turn = None
        if self._in_turns():
            self._release()
        else:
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
            self.left.discard(rid)
            self.seen.add(rid)
            self._all_gone_at = None
            if self.world.house is not None and rid in self.world.robots:
                log.info("robot %d is alive", rid)
                self.world.revive(rid)
                if not self._in_turns():
                    self._publish_obs(self.world.observation(rid))
                elif self._turn is not None and self._turn[0] == rid:
                    self._publish_obs(self._held.get(rid) or self.world.observation(rid))  # its link came back
                else:
                    self._release()
        else:
            self.present.discard(rid)
            self.left.add(rid)
            self.pending.pop(rid, None)
            self.causes.pop(rid, None)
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
        if act.robot in self.left:
            # Its token is gone: an action still on its way from a robot that
            # left (or that lost its link) must not bring it back into the
            # episode; its token coming back does.
            self._warn("gone", "action of robot %d, whose token is gone", act.robot)
            return
        if not robot.alive:
            w.revive(act.robot)
        if self.clock == "realtime":
            self._step({act.robot: act.action}, {act.robot: act.cause})
            return
        if act.robot in self.pending:
            self._warn("duplicate", "robot %d sent step %d twice", act.robot, act.step)
            return
        self.pending[act.robot] = act.action
        self.causes[act.robot] = act.cause
        self._advance()

    def _advance(self) -> None:
        if self.clock != "lockstep" or self.world.house is None:
            return
        # Every robot of the episode until it is retired (its token went, or
        # it never joined within the join timeout), not only those whose
        # token has reached us: a robot a little late to start must not see
        # its teammates step without it, or the episode would depend on timing.
        waiting = self._waiting()
        if self.pending and waiting <= set(self.pending):
            actions, self.pending = self.pending, {}
            causes, self.causes = self.causes, {}
            self._step(actions, causes)
        elif self._in_turns():
            self._release()

    def _waiting(self) -> set[int]:
        return {rid for rid, r in self.world.robots.items() if r.alive and not self.world.robot_done(rid)}

    def _in_turns(self) -> bool:
        return self.clock == "lockstep" and self.turns

    def _release(self) -> None:
        """Turns: the next robot of the round (lowest id without an action)
        sees its observation once the one before has acted or left. A robot
        that has not joined yet holds the round until it joins or is retired."""
        if self._turn is not None:
            rid = self._turn[0]
            if rid in self._waiting() and rid not in self.pending:
                return  # still its turn
            self._turn = None
        for rid in sorted(self._waiting() - set(self.pending)):
            o = self._held.get(rid)
            if o is None and not self._stepping:
                o = self._held[rid] = self.world.observation(rid)  # a robot back from retirement
            if o is None or rid not in self.present:
                return  # not rendered yet (the round is being stepped), or not joined
            self._turn = (rid, time.monotonic())
            self._publish_obs(o)
            return

    def _step(self, actions: dict[int, str], causes: dict[int, str]) -> None:
        # Each observation goes out as soon as it is rendered (in turns: the
        # first robot's): that robot thinks while the next one renders.
        self._held, self._turn = {}, None
        self._stepping = True

        def stepped() -> None:
            # The round's score goes out before any of its observations: a
            # robot can only tell of a find after its observation showed it,
            # so its teammates always hold the score that proves it
            # (camon.team.knowledge).
            self.round += 1
            self._publish_score(force=self.clock == "lockstep" or self.world.done)

        try:
            result = self.world.step(actions, on_observation=self._rendered, on_stepped=stepped, causes=causes)
        finally:
            self._stepping = False
        if result.done:
            # Whoever ended the episode, every robot gets a last observation
            # (the world skips robots after the last find: they would wait).
            for rid in self.world.robots:
                if rid not in result.observations:
                    last = self.world.observation(rid)
                    last.done = True
                    self._publish_obs(last)

    # ------------------------------------------------------------- publishing

    def _rendered(self, o: WorldObservation) -> None:
        if not self._in_turns() or o.done:
            self._publish_obs(o)  # the episode is over for it: no turn to wait for
            return
        self._held[o.robot] = o
        self._release()

    def _publish_obs(self, o: WorldObservation) -> None:
        self.bus.put(TeamKeys.obs(o.robot), encode(observation_message(self.episode, o)), "obs")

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
        score = score_message(w, self.episode, self.round, done, self.dropped)
        # Held in lockstep: the robots learn finds from it, in order with observations.
        self.bus.put(TeamKeys.SCORE, encode(score), "score", lossy=self.clock == "realtime")
        if done and not self._final_sent:
            self._final_sent = True
            log.info("episode %d done after %d rounds: %s", self.episode, self.round, score.metrics)

    def _publish_frame(self) -> None:
        if self._plan is None:
            return
        frame = frame_message(self._plan, self.world, self.episode, self.round)
        if frame is not None:
            self.bus.put(TeamKeys.FRAME, encode(frame), "frame", lossy=True)
