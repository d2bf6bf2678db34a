"""`camon replay FILE.mcap`: a recording played back into the dashboard
(play, pause, seek by round), or summed up (`--summary`) in the result
JSON's own terms, so that the two can be compared (`--against`).

The dashboard is the live one (`camon.tools.dashboard`): a `TeamView` fed
the recorded payloads byte for byte, on the recording's clock.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, cast

if TYPE_CHECKING:
    from camon.tools.dashboard.state import TeamView

import argparse
import asyncio
import json
import sys
from collections import Counter

from camon.protocol import Claim, MalformedMessage, Score, TeamKeys, Telemetry, decode
from camon.tools.recording import KIND_TYPES, Event, Recording, read, sender_of

# Puts that come on the wall clock rather than the episode's rounds: a
# recorder and the launcher, subscribed for different spans, see different numbers.
WALL_CLOCK_KINDS = ("frame",)
RESULT_AGENT_FIELDS = ("id", "steps", "path_length", "collisions", "found", "found_rounds")


def summarize(rec: Recording) -> dict:
    """Messages by kind and robot, the leader timeline, the finds, each
    robot's last figures and tokens: the result JSON's fields, from the
    recording alone (the last episode in it)."""
    from camon.planning.tokens import sum_by_kind
    from camon.tools.report import _decisions, llm_summary

    messages: Counter = Counter()
    sizes: Counter = Counter()
    by_robot: dict[str, Counter] = {}
    claims: list[tuple[int, Claim]] = []
    last_score: Score | None = None
    done = False
    telemetry: dict[int, Telemetry] = {}
    malformed: Counter = Counter()
    finds: list[dict] = []
    for i, e in enumerate(rec.events):
        if e.payload is None:
            continue
        messages[e.kind] += 1
        sizes[e.kind] += len(e.payload)
        by_robot.setdefault(sender_of(e.key), Counter())[e.kind] += 1
        try:
            if e.kind == "claim":
                c = decode(e.payload, Claim)
                if TeamKeys.sender(e.key) != c.holder:
                    raise MalformedMessage(f"claim for robot {c.holder} on {e.key}")
                claims.append((i, c))
            elif e.kind == "score":
                last_score = decode(e.payload, Score)
                done = done or last_score.done
            elif e.kind == "telemetry":
                t = decode(e.payload, Telemetry)
                if TeamKeys.sender(e.key) != t.robot:
                    raise MalformedMessage(f"telemetry for robot {t.robot} on {e.key}")
                telemetry[t.robot] = t
            elif e.kind in KIND_TYPES:
                decode(e.payload, KIND_TYPES[e.kind])
        except MalformedMessage:
            malformed[e.kind] += 1
    leaders, seen = [], set()
    for _i, c in sorted(claims, key=lambda ic: (ic[1].epoch, ic[0])):
        if (c.epoch, c.holder) not in seen:
            seen.add((c.epoch, c.holder))
            leaders.append({"epoch": c.epoch, "holder": c.holder, "chain": list(c.chain), "round": c.round,
                            "why": c.why})
    for rid, t in sorted(telemetry.items()):
        finds += [{"robot": rid, "goal": g, "round": r} for g, r in sorted(t.found_rounds.items())]
    robots = last_score.robots if last_score else []
    team_llm = sum_by_kind(t.llm for t in telemetry.values())
    return {
        "team": rec.team, "complete": rec.complete, "error": rec.error, "meta": rec.meta,
        "episode": last_score.episode if last_score else None,
        "rounds": last_score.round if last_score else None,
        "done": done,
        "goals": list(last_score.goals) if last_score else [],
        "found": list(last_score.found) if last_score else [],
        "metrics": dict(last_score.metrics) if last_score else {},
        "messages": dict(sorted(messages.items())), "bytes": dict(sorted(sizes.items())),
        "by_robot": {k: dict(sorted(v.items())) for k, v in sorted(by_robot.items())},
        "malformed": dict(malformed),
        "leaders": leaders,
        "finds": finds,
        "llm": llm_summary(team_llm, _decisions(team_llm)),
        "agents": [{"id": r.id, "steps": r.steps, "path_length": r.path_length, "collisions": r.collisions,
                    "found": list(telemetry[r.id].found) if r.id in telemetry else [],
                    "found_rounds": dict(telemetry[r.id].found_rounds) if r.id in telemetry else {}}
                   for r in robots],
        "alive_events": sum(1 for e in rec.events if e.present is not None),
    }


def differences(summary: dict, result: dict) -> list[str]:
    """Where a recording's summary and the result JSON of its episode
    disagree (empty: they agree). Frames are left out: they come on the wall
    clock, and the two listened for different spans."""
    out = []
    wire = {k: n for k, n in result["comm"]["wire"]["messages"].items() if k not in WALL_CLOCK_KINDS}
    mine = {k: n for k, n in summary["messages"].items() if k not in WALL_CLOCK_KINDS}
    if wire != mine:
        out.append(f"messages by kind: recording {mine}, result {wire}")
    theirs = [{k: v for k, v in c.items() if k != "t"} for c in result["leaders"]]
    if summary["leaders"] != theirs:
        out.append(f"leader timeline: recording {summary['leaders']}, result {theirs}")
    for k in ("episode", "goals", "found"):
        if summary[k] != result[k]:
            out.append(f"{k}: recording {summary[k]}, result {result[k]}")
    for k, v in result["metrics"].items():
        if summary["metrics"].get(k) != v:
            out.append(f"metric {k}: recording {summary['metrics'].get(k)}, result {v}")
    agents = [{k: a[k] for k in RESULT_AGENT_FIELDS} for a in result["agents"]]
    if summary["agents"] != agents:
        out.append(f"robots: recording {summary['agents']}, result {agents}")
    if result.get("llm") is not None and summary["llm"] != result["llm"]:
        out.append(f"language-model calls: recording {summary['llm']}, result {result['llm']}")
    return out


def format_summary(s: dict) -> str:
    lines = [f"recording of team {s['team']!r}: episode {s['episode']}, {s['rounds']} rounds"
             f"{' (done)' if s['done'] else ''}{'' if s['complete'] else ' - cut short: ' + s['error']}",
             f"goals: {', '.join(s['goals']) or '-'}   found: {', '.join(s['found']) or '-'}", "",
             f"{'kind':<12}{'messages':>10}{'bytes':>12}"]
    lines += [f"{k:<12}{n:>10d}{s['bytes'][k]:>12d}" for k, n in s["messages"].items()]
    lines += ["", "by sender: " + "; ".join(f"{who or '?'}: " + ", ".join(f"{k} {n}" for k, n in c.items())
                                             for who, c in s["by_robot"].items()), "", "leader timeline:"]
    lines += [f"  epoch {c['epoch']:>4}  robot {c['holder']}  round {c['round']:>4}  {c['why']}" for c in s["leaders"]]
    lines += ["", "finds:"] + [f"  robot {f['robot']}  {f['goal']:<14} round {f['round']}" for f in s["finds"]]
    if s["malformed"]:
        lines += ["", f"malformed (dropped, as the team does): {s['malformed']}"]
    return "\n".join(lines)


class Player:
    """A recording played into a `TeamView` on the recording's own clock:
    play at a speed, pause, seek to a round (the view is rebuilt from the
    start up to that round's first score, so a seek back is exact)."""

    def __init__(self, rec: Recording, speed: float = 1.0):
        self.rec = rec
        self.speed = speed
        self.playing = False
        self.pos = 0  # events fed so far
        # The round each event belongs to: that of the last score before it.
        self.rounds: list[int] = []
        r = 0
        for e in rec.events:
            if e.kind == "score" and e.payload is not None:
                try:
                    r = decode(e.payload, Score).round
                except MalformedMessage:
                    pass
            self.rounds.append(r)
        self.last_round = self.rounds[-1] if self.rounds else 0
        self.now = rec.events[0].t_ns / 1e9 if rec.events else 0.0
        self.view = self._new_view()

    def _new_view(self):
        from camon.tools.dashboard.state import TeamView

        return TeamView(self.rec.team, clock=lambda: self.now)

    def _feed(self, e: Event) -> None:
        self.now = e.t_ns / 1e9
        if e.present is not None:
            self.view.on_alive(e.key, e.present)
        else:
            self.view.on_sample(e.key, e.payload)

    def step(self, n: int = 1) -> int:
        """Feed the next n events; how many were fed."""
        fed = 0
        while fed < n and self.pos < len(self.rec.events):
            self._feed(self.rec.events[self.pos])
            self.pos += 1
            fed += 1
        return fed

    def seek(self, round_: int) -> None:
        self.view = self._new_view()
        self.pos = 0
        self.now = self.rec.events[0].t_ns / 1e9 if self.rec.events else 0.0
        while self.pos < len(self.rec.events) and self.rounds[self.pos] < round_:
            self._feed(self.rec.events[self.pos])
            self.pos += 1

    @property
    def done(self) -> bool:
        return self.pos >= len(self.rec.events)

    def status(self) -> dict:
        return {"playing": self.playing and not self.done, "speed": self.speed, "done": self.done,
                "round": self.rounds[self.pos - 1] if self.pos else 0, "rounds": self.last_round,
                "event": self.pos, "events": len(self.rec.events), "complete": self.rec.complete}

    async def run(self) -> None:
        """Advance while playing: each event after the recorded gap to the
        previous one, divided by the speed (a gap over a second counts as one)."""
        while True:
            if not self.playing or self.done:
                await asyncio.sleep(0.05)
                continue
            prev = self.rec.events[self.pos - 1].t_ns if self.pos else self.rec.events[0].t_ns
            gap = min(1.0, max(0.0, (self.rec.events[self.pos].t_ns - prev) / 1e9)) / self.speed
            if gap > 0.002:
                await asyncio.sleep(gap)
            self.step()


class _ReplayView:
    """What the dashboard's app reads, from the player's current view, with
    the player's status in the snapshot."""

    def __init__(self, player: Player):
        self.player = player

    @property
    def frame(self):
        return self.player.view.frame

    def snapshot(self) -> dict:
        return {**self.player.view.snapshot(), "replay": self.player.status()}

    def metric_families(self) -> list:
        return self.player.view.metric_families()

    def sim_state(self) -> str:
        return self.player.view.sim_state()


def make_replay_app(player: Player):
    import contextlib

    from starlette.requests import Request
    from starlette.responses import JSONResponse
    from starlette.routing import Route

    from camon.tools.dashboard.app import make_app

    async def control(request: Request) -> JSONResponse:
        q = request.query_params
        if request.method == "GET":
            return JSONResponse(player.status()) if not q else \
                JSONResponse({"error": "play, pause, seek and speed are a POST"}, status_code=405)
        try:
            if "speed" in q:
                speed = float(q["speed"])
                if not 0.01 <= speed <= 1000:
                    raise ValueError("speed must be 0.01..1000")
                player.speed = speed
            if "round" in q:
                player.seek(int(q["round"]))
            if q.get("action") == "play":
                player.playing = True
            elif q.get("action") == "pause":
                player.playing = False
            elif q.get("action") not in (None, ""):
                raise ValueError(f"action must be play or pause, got {q['action']!r}")
        except ValueError as e:
            return JSONResponse({"error": str(e)}, status_code=400)
        return JSONResponse(player.status())

    @contextlib.asynccontextmanager
    async def lifespan(app):
        task = asyncio.get_running_loop().create_task(player.run())
        try:
            yield
        finally:
            task.cancel()

    # Duck-typed: it answers what the app reads of a TeamView.
    return make_app(cast("TeamView", _ReplayView(player)), lifespan,
                    extra=[Route("/api/replay", control, methods=["GET", "POST"])])


def add_replay_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("file", metavar="FILE.mcap", help="a recording of `camon record` or `camon run --record`")
    p.add_argument("--summary", action="store_true", help="print messages by kind and robot, the leader timeline "
                                                          "and the finds, and exit")
    p.add_argument("--json", action="store_true", help="with --summary: print it as JSON")
    p.add_argument("--against", metavar="RESULT.json",
                   help="with --summary: compare with the result JSON of the same episode; exit 1 if they differ")
    p.add_argument("--host", default="127.0.0.1", help="address the dashboard listens on (default 127.0.0.1)")
    p.add_argument("--port", type=int, default=8765, help="dashboard port (default 8765)")
    p.add_argument("--speed", type=float, default=1.0, help="playback speed, 1 = as recorded (default 1)")
    p.add_argument("--paused", action="store_true", help="start paused at the first round")


def run_replay(args: argparse.Namespace) -> int:
    try:
        if not 0.01 <= args.speed <= 1000:
            raise ValueError(f"--speed must be 0.01..1000, got {args.speed}")
        if not 1 <= args.port <= 65535:
            raise ValueError(f"--port must be 1..65535, got {args.port}")
        if (args.json or args.against) and not args.summary:
            raise ValueError("--json and --against go with --summary")
        rec = read(args.file)
    except (OSError, ValueError) as e:
        print(f"camon replay: {e}", file=sys.stderr)
        return 2
    if not rec.complete:
        print(f"camon replay: {args.file} was cut short ({rec.error or 'no footer'}): replaying what is there",
              file=sys.stderr)
    if args.summary:
        s = summarize(rec)
        print(json.dumps(s, indent=1) if args.json else format_summary(s))
        if args.against:
            try:
                with open(args.against) as f:
                    result = json.load(f)
                diffs = differences(s, result)
            except (OSError, ValueError, KeyError, TypeError) as e:
                print(f"camon replay: cannot compare with {args.against}: {e}", file=sys.stderr)
                return 2
            for d in diffs:
                print(f"differs: {d}", file=sys.stderr)
            print(f"{'differs from' if diffs else 'agrees with'} {args.against}", file=sys.stderr)
            return 1 if diffs else 0
        return 0
    import uvicorn

    player = Player(rec, args.speed)
    player.playing = not args.paused
    print(f"camon replay: {args.file} ({len(rec.events)} events, {player.last_round} rounds) on "
          f"http://{args.host}:{args.port}/", flush=True)
    uvicorn.Server(uvicorn.Config(make_replay_app(player), host=args.host, port=args.port, log_level="warning",
                                  access_log=False)).run()
    return 0
