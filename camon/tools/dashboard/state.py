"""What the dashboard knows of a team, built from what crosses the wire.

`TeamView` is plain logic: samples (key, payload) and liveliness changes go
in, a JSON-ready `snapshot()` and Prometheus metric families come out. It
never imports zenoh, so it is tested without a network; `camon.tools.dashboard.app`
feeds it from a Zenoh session.

Two sources of counts, kept apart on purpose:
- the wire: every put under camon/<team>/** as the dashboard sees it, by kind
  and by robot (observations, actions, claims, interrupts, telemetry, ...);
- what each robot reports in its telemetry: messages and bytes it sent by kind,
  queries included (asks, replies, status gets), which no subscriber sees.
"""

from __future__ import annotations

import bisect
import threading
import time
from collections import Counter, deque
from dataclasses import dataclass, field

import msgspec
import numpy as np

from camon.planning.tokens import sum_by_kind, total
from camon.protocol import (
    EPOCH_MAX,
    Claim,
    Frame,
    Interrupt,
    Keys,
    MalformedMessage,
    Score,
    Telemetry,
    decode,
    wire_kind,
)

# Bucket bounds in ms for the latency histograms (Prometheus `le`).
LATENCY_BUCKETS_MS = (0.5, 1.0, 2.0, 5.0, 10.0, 20.0, 50.0, 100.0, 200.0, 500.0, 1000.0, 2000.0, 5000.0)
SIM_SILENT_S = 5.0  # no score for this long while the token is gone: the simulator is lost
KEEP_SAMPLES = 20000
KEEP_TURNS = 300


# Claims that say how their holder came to lead, as the leader timeline names them.
WHY_KINDS = {"supersede": "supersession", "refute": "refutation", "take_back": "grant taken back",
             "alone": "recovery"}

class Histogram:
    """Latency samples in fixed buckets (for /metrics) and the recent samples
    themselves (for percentiles)."""

    def __init__(self, bounds: tuple[float, ...] = LATENCY_BUCKETS_MS):
        self.bounds = bounds
        self.counts = [0] * (len(bounds) + 1)  # the last one is +Inf
        self.total = 0.0
        self.n = 0
        self.recent: deque[float] = deque(maxlen=KEEP_SAMPLES)

    def add(self, ms: float) -> None:
        self.counts[bisect.bisect_left(self.bounds, ms)] += 1
        self.total += ms
        self.n += 1
        self.recent.append(ms)

    def percentiles(self) -> dict[str, float | None]:
        if not self.recent:
            return {"p50": None, "p95": None, "p99": None}
        a = np.fromiter(self.recent, float)
        return {k: round(float(np.percentile(a, q)), 3) for k, q in (("p50", 50), ("p95", 95), ("p99", 99))}

    def buckets(self, scale: float = 1.0) -> list[tuple[str, int]]:
        """Cumulative counts as Prometheus wants them, the bounds times `scale`
        (1e-3: in seconds, Prometheus' base unit)."""
        out, acc = [], 0
        for b, c in zip([*(repr(round(x * scale, 9)) for x in self.bounds), "+Inf"], self.counts, strict=True):
            acc += c
            out.append((b, acc))
        return out

    def as_dict(self) -> dict:
        return {"count": self.n, "sum": round(self.total, 3), **self.percentiles(),
                "buckets": [{"le": b, "count": c} for b, c in zip([*self.bounds, None], self.counts, strict=True)]}


@dataclass
class RobotView:
    id: int
    alive: bool = False
    seen_alive: bool = False
    lost_at: float | None = None
    step: int = 0
    x: float = 0.0
    y: float = 0.0
    leading: bool = False
    locks: list[str] = field(default_factory=list)
    found: list[str] = field(default_factory=list)
    target: int | None = None
    asks: int = 0
    handoffs: int = 0
    recoveries: int = 0
    done: bool = False
    last_report: float | None = None
    sent: dict[str, int] = field(default_factory=dict)
    sent_bytes: dict[str, int] = field(default_factory=dict)
    wire: Counter = field(default_factory=Counter)  # puts seen on its keys, by kind
    wire_bytes: Counter = field(default_factory=Counter)
    llm: dict = field(default_factory=dict)  # kind -> LlmCounts, this episode's so far


class TeamView:
    """The dashboard's model of one team. Thread-safe: Zenoh's threads feed
    it while the web server reads it."""

    def __init__(self, team: str, clock=time.time):
        self.keys = Keys(team)
        self.team = team
        self._now = clock
        self.lock = threading.Lock()
        self.started = clock()
        self.messages: Counter = Counter()
        self.bytes: Counter = Counter()
        self.malformed: Counter = Counter()
        self.robots: dict[int, RobotView] = {}
        self.ask_ms = Histogram()
        self.llm_ms = Histogram()
        self.ask_outcomes: Counter = Counter()
        self.events: list[dict] = []  # the leader timeline: bootstrap, handoff, recovery, lost
        self.epoch = -1
        self.holder: int | None = None
        self.state_rooms: list[dict] = []
        # "robot:local id" -> team room id, from the last claim's S_g: a
        # robot's telemetry names its target in its own ids, the room list
        # is in the team's.
        self.aliases: dict[str, int] = {}
        self.conversation: deque[dict] = deque(maxlen=KEEP_TURNS)
        self.score: dict | None = None
        self.score_at: float | None = None
        self.sim_alive = False
        self.sim_seen = False
        self.sim_lost_at: float | None = None
        self.frame: bytes | None = None
        self.frame_geometry: dict | None = None
        self.episode: int | None = None
        self.team_ids: set[int] | None = None  # the episode's robot ids, from the simulator's score

    # ---------------------------------------------------------------- input

    def robot(self, rid: int) -> RobotView:
        r = self.robots.get(rid)
        if r is None:
            r = self.robots[rid] = RobotView(rid)
        return r

    def on_sample(self, key: str, payload: bytes) -> None:
        kind = wire_kind(key)
        now = self._now()
        with self.lock:
            self.messages[kind] += 1
            self.bytes[kind] += len(payload)
            rid = Keys.robot_of(key)
            if rid is None and kind in ("telemetry", "claim"):
                rid = _last_int(key)  # the robot that put it: telemetry/<id>, leader/claim/<id>
            if rid is not None and self.team_ids is not None and rid not in self.team_ids:
                # An id no robot of the episode has (another client's put): no phantom robot.
                self.malformed["foreign_robot"] += 1
                return
            if rid is not None:
                r = self.robot(rid)
                r.wire[kind] += 1
                r.wire_bytes[kind] += len(payload)
            try:
                if kind == "telemetry":
                    t = decode(payload, Telemetry)
                    if t.robot != rid:
                        raise ValueError(f"telemetry for robot {t.robot} on {key}")
                    self._on_telemetry(t, now)
                elif kind == "claim":
                    c = decode(payload, Claim)
                    if c.holder != rid:
                        raise ValueError(f"claim for robot {c.holder} on {key}")
                    self._on_claim(c, now)
                elif kind == "interrupt":
                    it = decode(payload, Interrupt)
                    self.conversation.append({"t": now, "speaker": f"leader (robot {it.by})",
                                              "to": it.robot, "kind": "interrupt",
                                              "text": f"Robot {it.robot}: go to room {it.room}. {it.thoughts}"})
                elif kind == "score":
                    self._on_score(decode(payload, Score), now)
                elif kind == "frame":
                    f = decode(payload, Frame)
                    self.frame = f.jpeg
                    self.frame_geometry = {"x0": f.x0, "y0": f.y0, "px_per_m": f.px_per_m, "margin": f.margin,
                                           "width": f.width, "height": f.height, "round": f.round}
            except (MalformedMessage, ValueError, TypeError):
                self.malformed[kind] += 1

    def _on_telemetry(self, t: Telemetry, now: float) -> None:
        r = self.robot(t.robot)
        r.step, r.x, r.y = t.step, t.x, t.y
        r.leading, r.locks, r.found, r.target = t.leading, list(t.locks), list(t.found), t.target
        r.asks, r.handoffs, r.recoveries, r.done = t.asks, t.handoffs, t.recoveries, t.done
        r.sent, r.sent_bytes = dict(t.sent), dict(t.sent_bytes)
        r.llm = dict(t.llm)
        r.last_report = now
        for _start, ms, outcome in t.asks_new:
            self.ask_ms.add(ms)
            self.ask_outcomes[outcome] += 1
        for ms in t.llm_ms_new:
            self.llm_ms.add(ms)
        for speaker, text in t.turns_new:
            self.conversation.append({"t": now, "speaker": speaker, "to": t.robot, "kind": "turn", "text": text})

    def _on_claim(self, c: Claim, now: float) -> None:
        if (c.epoch, c.holder) <= (self.epoch, self.holder if self.holder is not None else -1):
            return  # a stale or repeated claim
        ids = self.team_ids
        if ids is not None and (c.holder not in ids or c.epoch >= EPOCH_MAX
                                or c.epoch % len(ids) != c.holder % len(ids)):
            raise ValueError(f"claim for robot {c.holder} at epoch {c.epoch}: no robot of this team")
        before = self.holder
        if c.why in WHY_KINDS:
            kind = WHY_KINDS[c.why]
        elif before is None:
            kind = "bootstrap"
        elif before in self.robots and not self.robots[before].alive:
            kind = "recovery"
        else:
            kind = "handoff"
        self.epoch, self.holder = c.epoch, c.holder
        self.events.append({"t": now, "kind": kind, "epoch": c.epoch, "holder": c.holder, "from": before,
                            "round": c.round})
        if c.state is not None:
            self.state_rooms = [{"id": r.id, "type": r.type, "x": r.centroid[0], "y": r.centroid[1],
                                 "explored": round(r.explored, 2), "by": list(r.explored_by)}
                                for r in c.state.rooms]
            self.aliases = dict(c.state.aliases)

    def _on_score(self, s: Score, now: float) -> None:
        if self.episode is not None and s.episode != self.episode:
            self._new_episode()
        self.episode = s.episode
        self.score = {"episode": s.episode, "round": s.round, "done": s.done, "goals": list(s.goals),
                      "found": list(s.found), "metrics": dict(s.metrics), "dropped": dict(s.dropped)}
        self.score_at = now
        self.team_ids = {rs.id for rs in s.robots}
        for rs in s.robots:
            r = self.robot(rs.id)
            r.x, r.y = rs.x, rs.y
            r.step = max(r.step, rs.steps)

    def _new_episode(self) -> None:
        self.events.clear()
        self.epoch, self.holder = -1, None
        self.state_rooms = []
        self.aliases = {}

    def on_alive(self, key: str, present: bool) -> None:
        """A liveliness token of camon/<team>/alive/... appeared or went."""
        now = self._now()
        with self.lock:
            parts = key.split("/")
            if parts[-1] == "sim":
                self.sim_alive = present
                self.sim_seen = self.sim_seen or present
                self.sim_lost_at = None if present else now
                return
            if len(parts) >= 2 and parts[-2] == "agent":
                try:
                    rid = int(parts[-1])
                except ValueError:
                    return
                r = self.robot(rid)
                was = r.alive
                r.alive = present
                r.seen_alive = r.seen_alive or present
                if present:
                    r.lost_at = None
                elif was:
                    r.lost_at = now
                    # A robot that said its episode is over and then leaves has
                    # finished, not been lost: only the others count as lost.
                    self.events.append({"t": now, "kind": "finished" if r.done else "lost", "epoch": self.epoch,
                                        "holder": self.holder, "robot": rid, "leader": rid == self.holder})

    # ---------------------------------------------------------------- output

    def sim_state(self) -> str:
        """'up', 'lost' (it was there and went), or 'waiting' (never seen)."""
        if self.sim_alive:
            return "up"
        if not self.sim_seen:
            return "waiting"
        return "lost"

    def snapshot(self) -> dict:
        now = self._now()
        with self.lock:
            robots = []
            for r in sorted(self.robots.values(), key=lambda r: r.id):
                robots.append({"id": r.id, "alive": r.alive, "lost_at": r.lost_at, "step": r.step,
                               "x": round(r.x, 2), "y": round(r.y, 2), "leading": r.leading,
                               "holder": r.id == self.holder, "locks": r.locks, "found": r.found,
                               "target": None if r.target is None else self.aliases.get(f"{r.id}:{r.target}"),
                               "target_own": r.target, "asks": r.asks, "handoffs": r.handoffs,
                               "recoveries": r.recoveries, "done": r.done,
                               "report_age_s": None if r.last_report is None else round(now - r.last_report, 2),
                               "sent": r.sent, "sent_bytes": r.sent_bytes, "wire": dict(r.wire),
                               "wire_bytes": dict(r.wire_bytes), "llm": _llm_view(r.llm)})
            team_llm = _llm_view(sum_by_kind(r.llm for r in self.robots.values()))
            return {
                "team": self.team, "now": now, "uptime_s": round(now - self.started, 1),
                "sim": {"state": self.sim_state(), "lost_at": self.sim_lost_at,
                        "score_age_s": None if self.score_at is None else round(now - self.score_at, 2)},
                "score": self.score,
                "messages": dict(self.messages), "bytes": dict(self.bytes),
                "messages_total": sum(self.messages.values()), "bytes_total": sum(self.bytes.values()),
                "malformed": dict(self.malformed),
                "leader": {"holder": self.holder, "epoch": self.epoch,
                           "handoffs": sum(1 for e in self.events if e["kind"] == "handoff"),
                           "recoveries": sum(1 for e in self.events if e["kind"] == "recovery"),
                           "lost": sum(1 for e in self.events if e["kind"] == "lost")},
                "timeline": list(self.events[-200:]),
                "ask_latency_ms": self.ask_ms.as_dict(), "ask_outcomes": dict(self.ask_outcomes),
                "llm_latency_ms": self.llm_ms.as_dict(), "llm": team_llm,
                "robots": robots, "rooms": list(self.state_rooms),
                "frame": self.frame_geometry,
                "conversation": list(self.conversation)[-80:],
            }

    def metric_families(self) -> list:
        """The same figures as Prometheus metric families (for a custom
        collector: read at scrape time, nothing kept twice)."""
        from prometheus_client.core import CounterMetricFamily, GaugeMetricFamily, HistogramMetricFamily

        with self.lock:
            msgs = CounterMetricFamily("camon_wire_messages", "Puts seen on the team's keys, by kind",
                                       labels=["team", "kind"])
            byts = CounterMetricFamily("camon_wire_bytes", "Payload bytes seen on the team's keys, by kind",
                                       labels=["team", "kind"])
            for k, v in self.messages.items():
                msgs.add_metric([self.team, k], v)
                byts.add_metric([self.team, k], self.bytes[k])
            sent = CounterMetricFamily("camon_robot_sent_messages", "Messages a robot reports it sent, by kind "
                                       "(queries and replies included)", labels=["team", "robot", "kind"])
            sent_b = CounterMetricFamily("camon_robot_sent_bytes", "Bytes a robot reports it sent, by kind",
                                         labels=["team", "robot", "kind"])
            alive = GaugeMetricFamily("camon_robot_alive", "1 while the robot's liveliness token is there",
                                      labels=["team", "robot"])
            steps = GaugeMetricFamily("camon_robot_steps", "The robot's step", labels=["team", "robot"])
            for r in self.robots.values():
                for k, v in r.sent.items():
                    sent.add_metric([self.team, str(r.id), k], v)
                    sent_b.add_metric([self.team, str(r.id), k], r.sent_bytes.get(k, 0))
                alive.add_metric([self.team, str(r.id)], 1.0 if r.alive else 0.0)
                steps.add_metric([self.team, str(r.id)], r.step)
            fams = [msgs, byts, sent, sent_b, alive, steps]
            llm = [CounterMetricFamily(f"camon_llm_{name}", doc, labels=["team", "robot", "kind"])
                   for name, doc in (("calls", "Language-model calls a robot reports, by kind"),
                                     ("prompt_tokens", "Prompt tokens of a robot's calls (o200k_base), by kind"),
                                     ("completion_tokens", "Answer tokens of a robot's calls (o200k_base), by kind"),
                                     ("usage_prompt_tokens", "Prompt tokens as the model server reported them"),
                                     ("usage_completion_tokens", "Answer tokens as the model server reported them"))]
            for r in self.robots.values():
                for kind, c in r.llm.items():
                    for fam in llm:
                        fam.add_metric([self.team, str(r.id), kind], getattr(c, fam.name[len("camon_llm_"):]))
            fams += llm
            # Seconds, as Prometheus' naming rules (and promtool) want them.
            for name, doc, h in (("camon_ask_latency_seconds", "Leader ask round trip", self.ask_ms),
                                 ("camon_llm_latency_seconds", "Planner call latency", self.llm_ms)):
                hist = HistogramMetricFamily(name, doc, labels=["team"])
                hist.add_metric([self.team], h.buckets(1e-3), sum_value=h.total / 1000.0)
                fams.append(hist)
            events = CounterMetricFamily("camon_leader_events", "Leader timeline events by kind",
                                         labels=["team", "kind"])
            for k, v in Counter(e["kind"] for e in self.events).items():
                events.add_metric([self.team, k], v)
            fams.append(events)
            g = GaugeMetricFamily("camon_leader_epoch", "The epoch of the newest claim", labels=["team"])
            g.add_metric([self.team], self.epoch)
            fams.append(g)
            g = GaugeMetricFamily("camon_leader_holder", "The robot holding the leadership (-1: none)",
                                  labels=["team"])
            g.add_metric([self.team], -1 if self.holder is None else self.holder)
            fams.append(g)
            g = GaugeMetricFamily("camon_sim_up", "1 while the simulator's token is there", labels=["team"])
            g.add_metric([self.team], 1.0 if self.sim_alive else 0.0)
            fams.append(g)
            if self.score is not None:
                g = GaugeMetricFamily("camon_progress", "Share of the goals found", labels=["team"])
                g.add_metric([self.team], float(self.score["metrics"].get("progress", 0.0)))
                fams.append(g)
                g = GaugeMetricFamily("camon_goals_found", "Goals found so far", labels=["team"])
                g.add_metric([self.team], len(self.score["found"]))
                fams.append(g)
            mal = CounterMetricFamily("camon_malformed_messages", "Payloads the dashboard could not decode",
                                      labels=["team", "kind"])
            for k, v in self.malformed.items():
                mal.add_metric([self.team, k], v)
            fams.append(mal)
            return fams


def _llm_view(by_kind: dict) -> dict:
    t = total(by_kind)
    return {"calls": t.calls, "prompt_tokens": t.prompt_tokens, "completion_tokens": t.completion_tokens,
            "tokens": t.prompt_tokens + t.completion_tokens, "shortened": t.shortened,
            "by_kind": {k: msgspec.structs.asdict(c) for k, c in sorted(by_kind.items())}}


def _last_int(key: str) -> int | None:
    try:
        return int(key.rsplit("/", 1)[1])
    except (ValueError, IndexError):
        return None
