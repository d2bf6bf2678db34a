"""`camon run`: one episode on this machine, every part its own OS process.

It starts `camon-sim` on a free 127.0.0.1 port and one `camon-agent` per
robot (subprocesses, started before this process opens its own Zenoh session,
so nothing forks a live session), resets the episode over `sim/episode`,
follows `sim/score` to show progress, and stops everything it started on the
way out, Ctrl-C included.
"""

from __future__ import annotations

import json
import queue
import sys
import tempfile
import threading
import time
from dataclasses import asdict, dataclass

import zenoh

from camon.procgroup import ProcessGroup, python_cmd
from camon.protocol import Keys, MalformedMessage, Score, decode
from camon.simclient import SimClient, SimError
from camon.zconf import free_port, make_config, open_session


class RunError(RuntimeError):
    """The episode could not be run (a process died, nothing answered)."""


@dataclass
class RunConfig:
    agents: int = 3
    seed: int = 1
    goals: int = 3
    max_steps: int = 500
    clock: str = "lockstep"
    team: str = "default"
    policy: str = "random-walk"
    log_dir: str | None = None
    timeout_s: float | None = None
    frame_hz: float = 2.0

    def validate(self) -> None:
        if not 1 <= self.agents <= 64:
            raise ValueError(f"--agents must be 1..64, got {self.agents}")
        if self.seed < 0:
            raise ValueError(f"--seed must be >= 0, got {self.seed}")
        if not 1 <= self.goals <= 8:
            raise ValueError(f"--goals must be 1..8, got {self.goals}")
        if self.max_steps < 1:
            raise ValueError(f"--max-steps must be positive, got {self.max_steps}")
        if self.clock not in ("lockstep", "realtime"):
            raise ValueError(f"--clock must be lockstep or realtime, got {self.clock!r}")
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
    with ProcessGroup(log_dir) as group:
        group.spawn("sim", python_cmd("sim_server.cli", "--listen", endpoint, "--team", cfg.team,
                                      "--clock", cfg.clock, "--frame-hz", str(cfg.frame_hz)))
        for i in range(cfg.agents):
            group.spawn(f"agent{i}", python_cmd("agent_process.main", "--id", str(i), "--connect", endpoint,
                                                "--team", cfg.team, "--policy", cfg.policy, "--seed", str(cfg.seed)))
        keys = Keys(cfg.team)
        session = open_session(make_config("client", connect=[endpoint]), wait_s=60.0, stop=stop)
        try:
            return _drive(cfg, group, session, keys, log_dir, t0, progress, stop)
        finally:
            session.close()


def _drive(cfg: RunConfig, group: ProcessGroup, session: zenoh.Session, keys: Keys, log_dir: str, t0: float,
           progress: bool, stop: threading.Event) -> dict:
    sim = SimClient(session, keys)
    deadline = time.monotonic() + 60.0
    while not sim.sim_alive(timeout=0.5):
        if not group.alive("sim"):
            raise RunError(f"the simulator exited at start: see {log_dir}/sim.log")
        if time.monotonic() > deadline or stop.is_set():
            raise RunError(f"the simulator did not come up within 60 s: see {log_dir}/sim.log")
    scores: queue.SimpleQueue = queue.SimpleQueue()
    sub = session.declare_subscriber(keys.score, zenoh.handlers.Callback(
        lambda s: scores.put(s.payload.to_bytes()), None, indirect=False))
    try:
        info = sim.reset(cfg.seed, cfg.agents, cfg.goals, cfg.max_steps, cfg.clock)
    except SimError as e:
        raise RunError(str(e)) from e
    bar = _Progress(cfg.max_steps) if progress else None
    limit = cfg.timeout_s or (120.0 + 1.0 * cfg.max_steps * max(1, cfg.agents) / 4)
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
            if bar:
                bar.show(score)
            if score.done:
                break
    finally:
        sub.undeclare()
        if bar:
            bar.end()
    if last is None or not last.done:
        raise RunError("interrupted before the episode ended")
    for i in range(cfg.agents):
        group.wait(f"agent{i}", 5.0)
    return {
        "config": {**asdict(cfg), "log_dir": log_dir},
        "episode": info.episode,
        "goals": list(info.goals),
        "found": list(last.found),
        "metrics": {
            **{k: last.metrics[k] for k in ("success", "progress", "spl", "ppl", "steps", "path_length",
                                            "collisions", "failed_found")},
        },
        "agents": [{"id": r.id, "steps": r.steps, "path_length": r.path_length, "collisions": r.collisions,
                    "alive": group.alive(f"agent{r.id}") or r.alive} for r in last.robots],
        "dropped": dict(last.dropped),
        "wall_s": round(time.monotonic() - t0, 3),
    }


def format_table(result: dict) -> str:
    m = result["metrics"]
    c = result["config"]
    lines = [
        f"CAMON episode: seed {c['seed']}, {c['agents']} robots, clock {c['clock']}, policy {c['policy']}",
        f"goals: {', '.join(result['goals'])}   found: {', '.join(result['found']) or '-'}",
        "",
        f"{'metric':<14}{'value':>10}",
        f"{'-' * 24}",
    ]
    for k in ("success", "progress", "spl", "ppl"):
        lines.append(f"{k:<14}{m[k]:>10.3f}")
    for k in ("steps", "collisions", "failed_found"):
        lines.append(f"{k:<14}{int(m[k]):>10d}")
    lines.append(f"{'path_length':<14}{m['path_length']:>9.2f}m")
    lines.append(f"{'wall time':<14}{result['wall_s']:>9.1f}s")
    lines += ["", f"{'robot':<7}{'steps':>7}{'path m':>9}{'collisions':>12}"]
    for a in result["agents"]:
        lines.append(f"{a['id']:<7}{a['steps']:>7}{a['path_length']:>9.2f}{a['collisions']:>12}")
    return "\n".join(lines)


def write_json(result: dict, path: str) -> None:
    with open(path, "w") as f:
        json.dump(result, f, indent=2)
        f.write("\n")
