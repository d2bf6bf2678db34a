"""`camon run`: one episode on this machine, every part its own OS process.

It starts `camon-sim` on a free 127.0.0.1 port and one `camon-agent` per
robot (subprocesses, started before this process opens its own Zenoh session,
so nothing forks a live session), resets the episode over `sim/episode`,
follows `sim/score` to show progress, and stops everything it started on the
way out, Ctrl-C included.
"""

from __future__ import annotations

import json
import os
import queue
import secrets
import sys
import tempfile
import threading
import time
from dataclasses import asdict, dataclass, field

import zenoh

from camon.chaos import Chaos, do_chaos
from camon.procgroup import ProcessGroup, python_cmd
from camon.protocol import (
    HOUSE_SIZES,
    Claim,
    Keys,
    MalformedMessage,
    Score,
    TeamKeys,
    Telemetry,
    decode,
    lock_violations,
    wire_kind,
)
from camon.simclient import SimClient, SimError
from camon.zconf import free_port, make_config, open_session


class RunError(RuntimeError):
    """The episode could not be run (a process died, nothing answered)."""


SERVED_OUTCOMES = ("leader", "recovered", "self", "superseded", "broadcast")
# What the result JSON carries from the simulator's score (docs/metrics.md).
RESULT_METRICS = ("success", "progress", "spl", "ppl", "ppl_multion", "makespan", "time_spl", "l_star", "t_star",
                  "steps", "path_length", "collisions", "failed_found")


@dataclass
class RunConfig:
    agents: int = 3
    seed: int = 1
    goals: int = 4
    max_steps: int = 500
    house: str = "medium"
    clock: str = "lockstep"
    team: str = "default"
    policy: str = "camon"
    organization: str = "camon"
    planner: str = "commonsense"
    describer: str = "semantic"
    chaos: list[str] = field(default_factory=list)
    lease_ms: int | None = None
    llm_base_url: str | None = None
    llm_model: str | None = None
    log_dir: str | None = None
    timeout_s: float | None = None
    frame_hz: float = 2.0
    dashboard_port: int | None = None
    dashboard_linger_s: float = 0.0

    def validate(self) -> None:
        if not 1 <= self.agents <= 64:
            raise ValueError(f"--agents must be 1..64, got {self.agents}")
        if self.seed < 0:
            raise ValueError(f"--seed must be >= 0, got {self.seed}")
        if not 1 <= self.goals <= 8:
            raise ValueError(f"--goals must be 1..8, got {self.goals}")
        if self.max_steps < 1:
            raise ValueError(f"--max-steps must be positive, got {self.max_steps}")
        if self.house not in HOUSE_SIZES:
            raise ValueError(f"--house must be one of {', '.join(HOUSE_SIZES)}, got {self.house!r}")
        if self.clock not in ("lockstep", "realtime"):
            raise ValueError(f"--clock must be lockstep or realtime, got {self.clock!r}")
        if self.organization not in ("camon", "fixed-leader", "broadcast", "independent"):
            raise ValueError(f"--organization must be camon, fixed-leader, broadcast or independent, "
                             f"got {self.organization!r}")
        if self.planner not in ("commonsense", "openai"):
            raise ValueError(f"--planner must be commonsense or openai, got {self.planner!r}")
        if self.describer not in ("semantic", "openai"):
            raise ValueError(f"--describer must be semantic or openai, got {self.describer!r}")
        if "openai" in (self.planner, self.describer) and not (self.llm_base_url and self.llm_model):
            raise ValueError("--planner openai and --describer openai need --llm-base-url and --llm-model")
        if self.lease_ms is not None and self.lease_ms < 200:
            raise ValueError(f"--lease-ms must be at least 200, got {self.lease_ms}")
        for c in self.chaos:
            ch = Chaos.parse(c)
            if ch.robot is not None and ch.robot >= self.agents:
                raise ValueError(f"--chaos {c!r}: there is no robot {ch.robot}")
        if self.dashboard_port is not None and not 1 <= self.dashboard_port <= 65535:
            raise ValueError(f"--dashboard port must be 1..65535, got {self.dashboard_port}")
        if self.dashboard_linger_s < 0:
            raise ValueError(f"--dashboard-linger must be >= 0, got {self.dashboard_linger_s}")
        Keys(self.team)


class _Progress:
    def __init__(self, max_steps: int, stream=sys.stderr):
        self.max_steps = max_steps
        self.stream = stream
        self.tty = stream.isatty()
        self._last = -1

    def show(self, score: Score) -> None:
        steps = max((r.steps for r in score.robots), default=0)
        tenth = steps * 10 // self.max_steps
        text = (f"step {steps:4d}/{self.max_steps}  found {len(score.found)}/{len(score.goals)} "
                f"({', '.join(score.found) or '-'})  robots alive {sum(r.alive for r in score.robots)}"
                f"/{len(score.robots)}")
        if self.tty:
            self.stream.write("\r" + text.ljust(100))
            self.stream.flush()
        elif tenth != self._last or score.done:
            self._last = tenth
            self.stream.write(text + "\n")
            self.stream.flush()

    def end(self) -> None:
        if self.tty:
            self.stream.write("\n")


def run_episode(cfg: RunConfig, progress: bool = True, stop: threading.Event | None = None) -> dict:
    """Run one episode and return the result (see `format_table`)."""
    cfg.validate()
    stop = stop or threading.Event()
    log_dir = cfg.log_dir or tempfile.mkdtemp(prefix="camon-run-")
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    t0 = time.monotonic()
    lease = ["--lease-ms", str(cfg.lease_ms)] if cfg.lease_ms else []
    with ProcessGroup(log_dir) as group:
        # Only this launcher may reset the episode: the simulator wants its token.
        token = secrets.token_hex(16)
        group.spawn("sim", python_cmd("sim_server.cli", "--listen", endpoint, "--team", cfg.team,
                                      "--clock", cfg.clock, "--frame-hz", str(cfg.frame_hz), *lease),
                    env={"CAMON_OPERATOR_TOKEN": token})
        for i in range(cfg.agents):
            extra = ["--organization", cfg.organization, "--planner", cfg.planner, "--describer", cfg.describer,
                     "--conversation", os.path.join(log_dir, f"conversation-{i}.jsonl")]
            if "openai" in (cfg.planner, cfg.describer):
                extra += ["--llm-base-url", cfg.llm_base_url, "--llm-model", cfg.llm_model]
            group.spawn(f"agent{i}", python_cmd("agent_process.main", "--id", str(i), "--connect", endpoint,
                                                "--team", cfg.team, "--policy", cfg.policy, "--seed", str(cfg.seed),
                                                *lease, *(extra if cfg.policy == "camon" else [])))
        if cfg.dashboard_port is not None:
            group.spawn("dashboard", python_cmd("camon.dashboard", "--connect", endpoint, "--team", cfg.team,
                                                "--port", str(cfg.dashboard_port)))
            print(f"dashboard: http://127.0.0.1:{cfg.dashboard_port}/ (log {log_dir}/dashboard.log)",
                  file=sys.stderr, flush=True)
        keys = Keys(cfg.team)
        session = open_session(make_config("client", connect=[endpoint]), wait_s=60.0, stop=stop)
        try:
            result = _drive(cfg, group, session, keys, log_dir, t0, progress, stop, token)
        finally:
            session.close()
        if cfg.dashboard_port is not None and cfg.dashboard_linger_s > 0 and not stop.is_set():
            print(f"dashboard stays up for {cfg.dashboard_linger_s:g} s (Ctrl-C ends it)", file=sys.stderr,
                  flush=True)
            stop.wait(cfg.dashboard_linger_s)
        return result


class _Watch:
    """Everything the launcher sees on the wire: counts by kind, claims,
    telemetry."""

    def __init__(self):
        self.lock = threading.Lock()
        self.messages: dict[str, int] = {}
        self.bytes: dict[str, int] = {}
        self.claims: list[tuple[float, object]] = []
        self.telemetry: dict[int, object] = {}
        self.asks: dict[int, list] = {}
        self.malformed = 0
        self.forged: set[bytes] = set()  # claims the launcher forged itself: not the team's
        self.held: list = []  # liveliness tokens forged by --chaos forge-alive
        self.agents = 10_000  # the team size, once known: telemetry from other ids is dropped

    def on_sample(self, key: str, data: bytes) -> None:  # Zenoh's thread: count, decode, store
        kind = wire_kind(key)
        with self.lock:
            self.messages[kind] = self.messages.get(kind, 0) + 1
            self.bytes[kind] = self.bytes.get(kind, 0) + len(data)
        try:
            if kind == "claim":
                with self.lock:
                    if bytes(data) in self.forged:
                        return
                c = decode(data, Claim)
                if TeamKeys.sender(key) != c.holder:
                    raise ValueError(f"claim for robot {c.holder} on {key}")
                with self.lock:
                    self.claims.append((time.time(), c))
            elif kind == "telemetry":
                t = decode(data, Telemetry)
                if TeamKeys.sender(key) != t.robot or \
                        not 0 <= t.robot < self.agents:
                    raise ValueError(f"telemetry for robot {t.robot} on {key}: not a robot of this team")
                with self.lock:
                    self.telemetry[t.robot] = t
                    self.asks.setdefault(t.robot, []).extend(t.asks_new)
        except Exception:
            with self.lock:
                self.malformed += 1

    def holder(self) -> int | None:
        with self.lock:
            if not self.claims:
                return None
            return max(self.claims, key=lambda tc: (tc[1].epoch, tc[1].holder))[1].holder


def _drive(cfg: RunConfig, group: ProcessGroup, session: zenoh.Session, keys: Keys, log_dir: str, t0: float,
           progress: bool, stop: threading.Event, token: str = "") -> dict:
    sim = SimClient(session, keys)
    deadline = time.monotonic() + 60.0
    while not sim.sim_alive(timeout=0.5):
        if not group.alive("sim"):
            raise RunError(f"the simulator exited at start: see {log_dir}/sim.log")
        if time.monotonic() > deadline or stop.is_set():
            raise RunError(f"the simulator did not come up within 60 s: see {log_dir}/sim.log")
    scores: queue.SimpleQueue = queue.SimpleQueue()
    watch = _Watch()
    watch.agents = cfg.agents
    subs = [session.declare_subscriber(keys.score, zenoh.handlers.Callback(
        lambda s: scores.put(s.payload.to_bytes()), None, indirect=False)),
        session.declare_subscriber(f"{keys.root}/**", zenoh.handlers.Callback(
            lambda s: watch.on_sample(str(s.key_expr), s.payload.to_bytes()), None, indirect=False))]
    try:
        info = sim.reset(cfg.seed, cfg.agents, cfg.goals, cfg.max_steps, cfg.clock, house=cfg.house, token=token)
    except SimError as e:
        raise RunError(str(e)) from e
    bar = _Progress(cfg.max_steps) if progress else None
    limit = cfg.timeout_s or (180.0 + 1.0 * cfg.max_steps * max(1, cfg.agents) / 3)
    chaos = sorted((Chaos.parse(c) for c in cfg.chaos), key=lambda c: c.at)
    done_chaos: list[dict] = []
    last: Score | None = None
    try:
        while not stop.is_set():
            if time.monotonic() - t0 > limit:
                raise RunError(f"the episode did not finish within {limit:.0f} s: see {log_dir}")
            if not group.alive("sim"):
                raise RunError(f"the simulator died mid-episode: see {log_dir}/sim.log")
            try:
                score = decode(scores.get(timeout=0.5), Score)
            except queue.Empty:
                continue
            except MalformedMessage:
                continue
            if score.episode != info.episode:
                continue
            last = score
            while chaos and score.round >= chaos[0].at:
                done_chaos.append(do_chaos(chaos.pop(0), group, watch, score.round, session, keys, cfg,
                                            info.episode))
            if bar:
                bar.show(score)
            if score.done:
                break
    finally:
        if bar:
            bar.end()
    if last is None or not last.done:
        for s in subs:
            s.undeclare()
        raise RunError("interrupted before the episode ended")
    for i in range(cfg.agents):
        group.wait(f"agent{i}", 5.0)
    time.sleep(0.3)  # the robots' last telemetry
    for s in subs:
        s.undeclare()
    return _result(cfg, info, last, group, watch, done_chaos, log_dir, t0)


def _percentiles(values: list[float]) -> dict:
    import numpy as np

    if not values:
        return {"p50": None, "p95": None, "p99": None, "count": 0}
    a = np.asarray(values)
    return {"p50": round(float(np.percentile(a, 50)), 3), "p95": round(float(np.percentile(a, 95)), 3),
            "p99": round(float(np.percentile(a, 99)), 3), "count": int(a.size)}


TEAM_KINDS = ("ask", "ask_reply", "leader_ask", "leader_ask_reply", "recover_ask", "recover_ask_reply",
              "direct_ask", "direct_ask_reply", "broadcast_ask", "broadcast_ask_reply", "claim", "interrupt",
              "status_get", "status_get_reply", "status", "status_reply")


def _result(cfg, info, last, group, watch: _Watch, chaos: list[dict], log_dir: str, t0: float) -> dict:

    with watch.lock:
        tel = dict(watch.telemetry)
        asks = {k: list(v) for k, v in watch.asks.items()}
        claims = list(watch.claims)
        wire_msgs, wire_bytes = dict(watch.messages), dict(watch.bytes)
    all_asks = [a for v in asks.values() for a in v]
    # Team messages as each robot's bus counted them at its wire boundary
    # (queries and replies are not seen by a subscriber).
    sent = {}
    sent_bytes = {}
    for t in tel.values():
        for k, n in t.sent.items():
            sent[k] = sent.get(k, 0) + n
        for k, n in t.sent_bytes.items():
            sent_bytes[k] = sent_bytes.get(k, 0) + n
    team_msgs = sum(n for k, n in sent.items() if k in TEAM_KINDS)
    consultations = sum(t.asks for t in tel.values())
    # The bootstrap (everyone's status, the first claim) is paid once, not
    # per consultation. A consultation's own messages are the request, the
    # replies and the handoff's claim; interrupts are the leader's directives
    # to others and are counted on their own.
    bootstrap = sum(n for k, n in sent.items() if k.startswith("status")) + (1 if claims else 0)
    consult_msgs = sum(n for k, n in sent.items() if k in TEAM_KINDS and k != "interrupt"
                       and not k.startswith("status")) - (1 if claims else 0)
    interrupts = sent.get("interrupt", 0)
    # A leader deciding for itself sends nothing: that is the point of the
    # migrating lead, but it is also shown apart, per decision that did go
    # to another robot, so that nothing hides behind free decisions.
    remote = sum(1 for a in all_asks if a[2] != "self")
    leaders = []
    seen = set()
    holders: dict[int, set] = {}
    double = 0
    for ts, c in sorted(claims, key=lambda tc: (tc[1].epoch, tc[0])):
        holders.setdefault(c.epoch, set()).add(c.holder)
        if c.state is not None:
            d, f = lock_violations(c.state)
            double += d + f
        if (c.epoch, c.holder) not in seen:
            seen.add((c.epoch, c.holder))
            leaders.append({"epoch": c.epoch, "holder": c.holder, "chain": list(c.chain), "t": round(ts, 3),
                            "why": c.why})
    for entry in chaos:
        after = sorted(a for a in all_asks if a[0] >= entry["t"])
        entry["next_ask_ms"] = round(after[0][1], 2) if after else None
        entry["next_ask_outcome"] = after[0][2] if after else None
        # From the chaos to the end of the first decision the team served after it.
        served = sorted(a[0] + a[1] / 1000 for a in all_asks
                        if a[2] in SERVED_OUTCOMES and a[0] + a[1] / 1000 >= entry["t"])
        entry["first_served_after_ms"] = round((served[0] - entry["t"]) * 1000, 1) if served else None
    recoveries = sum(1 for a in all_asks if a[2] in ("recovered",))
    fallbacks: dict[str, int] = {}
    team_dropped: dict[str, int] = {}
    for t in tel.values():
        for k, n in t.fallbacks.items():
            fallbacks[k] = fallbacks.get(k, 0) + n
        for k, n in t.dropped.items():
            team_dropped[k] = team_dropped.get(k, 0) + n
    return {
        "config": {**asdict(cfg), "log_dir": log_dir},
        "episode": info.episode,
        "goals": list(info.goals),
        "found": list(last.found),
        "metrics": {k: last.metrics[k] for k in RESULT_METRICS if k in last.metrics},
        "comm": {
            "messages": team_msgs, "bytes": sum(n for k, n in sent_bytes.items() if k in TEAM_KINDS),
            "consultations": consultations,
            "messages_per_consultation": round(consult_msgs / consultations, 3) if consultations else None,
            "interrupts_per_consultation": round(interrupts / consultations, 3) if consultations else None,
            "remote_consultations": remote,
            "messages_per_remote_consultation": round(consult_msgs / remote, 3) if remote else None,
            "bootstrap_messages": bootstrap,
            "asks": consultations, "handoffs": max(0, len(leaders) - 1),
            "interrupts": wire_msgs.get("interrupt", 0), "recoveries": recoveries, "fallbacks": fallbacks,
            "supersessions": sum(t.supersessions for t in tel.values()),
            "refutations": sum(t.refutations for t in tel.values()),
            "grants_taken_back": sum(t.grants_taken_back for t in tel.values()),
            "dropped_by_robots": team_dropped,
            "ask_latency_ms": _percentiles([a[1] for a in all_asks]),
            "by_kind": sent, "wire": {"messages": wire_msgs, "bytes": wire_bytes},
            "ask_log": sorted([round(a[0], 3), round(a[1], 2), a[2], rid] for rid, v in asks.items() for a in v),
        },
        "leaders": leaders,
        "agents": [{"id": r.id, "steps": r.steps, "path_length": r.path_length, "collisions": r.collisions,
                    "found": list(tel[r.id].found) if r.id in tel else [],
                    # Exited cleanly, or still running and still in the simulator's sight: a
                    # SIGSTOPped robot is a running process but gone from the team.
                    "alive": bool(group.returncode(f"agent{r.id}") == 0
                                  or (group.alive(f"agent{r.id}") and r.alive))}
                   for r in last.robots],
        "chaos": chaos,
        "invariants": {"double_locks": double,
                       "split_brain_epochs": sum(1 for h in holders.values() if len(h) > 1)},
        "dropped": dict(last.dropped),
        "wall_s": round(time.monotonic() - t0, 3),
    }


def format_table(result: dict) -> str:
    m = result["metrics"]
    c = result["config"]
    lines = [
        f"CAMON episode: seed {c['seed']}, {c.get('house', 'small')} house, {c['agents']} robots, "
        f"organization {c['organization']}, "
        f"planner {c['planner']}, clock {c['clock']}",
        f"goals: {', '.join(result['goals'])}   found: {', '.join(result['found']) or '-'}",
        "",
        f"{'metric':<14}{'value':>10}",
        f"{'-' * 24}",
    ]
    for k in ("success", "progress", "spl", "ppl", "ppl_multion", "time_spl"):
        if k in m:
            lines.append(f"{k:<14}{m[k]:>10.3f}")
    for k in ("steps", "makespan", "t_star", "collisions", "failed_found"):
        if k in m:
            lines.append(f"{k:<14}{int(m[k]):>10d}")
    lines.append(f"{'path_length':<14}{m['path_length']:>9.2f}m")
    if "l_star" in m:
        lines.append(f"{'l_star':<14}{m['l_star']:>9.2f}m")
    lines.append(f"{'wall time':<14}{result['wall_s']:>9.1f}s")
    comm = result.get("comm")
    if comm:
        lat = comm["ask_latency_ms"]
        lines += ["", f"{'communication':<24}", f"{'-' * 24}",
                  f"{'messages':<14}{comm['messages']:>10d}", f"{'consultations':<14}{comm['consultations']:>10d}",
                  f"{'  of them remote':<14}{comm.get('remote_consultations', 0):>8d}",
                  f"{'handoffs':<14}{comm['handoffs']:>10d}", f"{'interrupts':<14}{comm['interrupts']:>10d}",
                  f"{'recoveries':<14}{comm['recoveries']:>10d}"]
        if lat["count"]:
            lines.append(f"ask latency ms p50 {lat['p50']}  p95 {lat['p95']}  p99 {lat['p99']}")
        inv = result["invariants"]
        lines.append(f"invariants: double locks {inv['double_locks']}, split-brain epochs "
                     f"{inv['split_brain_epochs']}")
        for ch in result.get("chaos", []):
            lines.append(f"chaos: {ch['action']} robot {ch['target']} at round {ch['round']}; next ask "
                         f"{ch.get('next_ask_ms')} ms ({ch.get('next_ask_outcome')})")
    lines += ["", f"{'robot':<7}{'steps':>7}{'path m':>9}{'collisions':>12}  goals it knows are found"]
    for a in result["agents"]:
        lines.append(f"{a['id']:<7}{a['steps']:>7}{a['path_length']:>9.2f}{a['collisions']:>12}  "
                     f"{', '.join(a.get('found', [])) or '-'}{'' if a['alive'] else '  (dead)'}")
    return "\n".join(lines)


def write_json(result: dict, path: str) -> None:
    with open(path, "w") as f:
        json.dump(result, f, indent=2)
        f.write("\n")
