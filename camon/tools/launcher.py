"""`camon run`: one episode on this machine, every part its own OS process.

It starts `camon-sim` on a free 127.0.0.1 port and one `camon-agent` per
robot (subprocesses, started before this process opens its own Zenoh session,
so nothing forks a live session), resets the episode over `sim/episode`,
follows `sim/score` to show progress, and stops everything it started on the
way out, Ctrl-C included.
"""

from __future__ import annotations

import asyncio
import secrets
import sys
import tempfile
import threading
import time
from dataclasses import replace
from typing import Any, Protocol

from camon.bus import Bus, ZenohBus
from camon.bus.simclient import SimClient, SimError, next_score
from camon.bus.zconf import free_port, make_config, open_session
from camon.protocol import (
    Claim,
    Keys,
    Score,
    TeamKeys,
    Telemetry,
    decode,
    wire_kind,
)
from camon.tools.chaos import Chaos, do_chaos
from camon.tools.config import RunConfig, RunError
from camon.tools.procgroup import ProcessGroup, python_cmd
from camon.tools.report import result_of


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


class Processes(Protocol):
    """What the driver asks of the episode's parts: processes (`ProcessGroup`)
    or the in-process team's tasks (`local_team.Parts`)."""

    def alive(self, name: str) -> bool: ...

    def returncode(self, name: str) -> int | None: ...


def _lease(cfg: RunConfig) -> list[str]:
    return ["--lease-ms", str(cfg.lease_ms)] if cfg.lease_ms else []


def _spawn_team(cfg: RunConfig, group: ProcessGroup, endpoint: str, token: str, log_dir: str,
                stay: bool = False) -> None:
    # Only this launcher may reset the episode: the simulator wants its token.
    group.spawn("sim", python_cmd("sim_server.cli", "--listen", endpoint, *cfg.sim().argv(), *_lease(cfg)),
                env={"CAMON_OPERATOR_TOKEN": token})
    if cfg.record:  # before the robots: it hears the episode from its first message
        group.spawn("recorder", python_cmd("camon.tools.recorder", "--connect", endpoint, "--team", cfg.team,
                                           "--out", cfg.record, "--log-level", "warning"))
    for i in range(cfg.agents):
        group.spawn(f"agent{i}", python_cmd("agent_process.main", "--connect", endpoint,
                                            *cfg.robot(i, log_dir, stay).argv(), *_lease(cfg)))


def run_episode(cfg: RunConfig, progress: bool = True, stop: threading.Event | None = None) -> dict:
    """Run one episode and return the result (see `format_table`)."""
    cfg.validate()
    stop = stop or threading.Event()
    log_dir = cfg.log_dir or tempfile.mkdtemp(prefix="camon-run-")
    endpoint = cfg.endpoint or f"tcp/127.0.0.1:{free_port()}"
    t0 = time.monotonic()
    with ProcessGroup(log_dir) as group:
        token = secrets.token_hex(16)
        _spawn_team(cfg, group, endpoint, token, log_dir)
        if cfg.dashboard_port is not None:
            group.spawn("dashboard", python_cmd("camon.tools.dashboard", "--connect", endpoint, "--team", cfg.team,
                                                "--port", str(cfg.dashboard_port)))
            print(f"dashboard: http://127.0.0.1:{cfg.dashboard_port}/ (log {log_dir}/dashboard.log)",
                  file=sys.stderr, flush=True)
        keys = Keys(cfg.team)
        session = open_session(make_config("client", connect=[endpoint]), wait_s=60.0, stop=stop)
        recorder_error = None
        try:
            result = asyncio.run(_drive_on_bus(cfg, group, session, keys, log_dir, t0, progress, stop, token))
        finally:
            session.close()
            if cfg.record:  # after a failed episode too: the file is closed, and the episode's error is the one told
                from camon.tools.recorder import stop_recorder

                recorder_error = stop_recorder(group, log_dir)
        if recorder_error:
            raise RunError(recorder_error)
        if cfg.dashboard_port is not None and cfg.dashboard_linger_s > 0 and not stop.is_set():
            print(f"dashboard stays up for {cfg.dashboard_linger_s:g} s (Ctrl-C ends it)", file=sys.stderr,
                  flush=True)
            stop.wait(cfg.dashboard_linger_s)
        return result


def in_process_check(cfg: RunConfig) -> None:
    """What an in-process episode (`--in-process`) cannot be asked for, as a ValueError."""
    cfg.validate()
    if cfg.chaos:
        raise ValueError("--in-process runs no --chaos: there are no processes to kill or stop")
    if cfg.dashboard_port is not None or cfg.record:
        raise ValueError("--in-process runs no --dashboard and no --record: nothing outside the process can see "
                         "its bus")
    if cfg.clock != "lockstep":
        raise ValueError("--in-process needs --clock lockstep: in one process a realtime episode measures "
                         "nothing real")
    if cfg.policy != "camon":
        raise ValueError("--in-process runs the camon policy only")


def run_in_process(cfg: RunConfig, progress: bool = True, stop: threading.Event | None = None) -> dict:
    """`camon run --in-process`: the same episode with the simulator, the
    robots and this driver as tasks of this process over the in-process bus
    (`camon.tools.local_team`). In turns the result is the real run's, on one
    core rather than several processes; it runs no chaos and no dashboard."""
    from camon.tools.local_team import run_team

    return run_team(cfg, progress=progress, stop=stop)


class Team:
    """A simulator and its robots kept for episode after episode (`camon
    eval`): each episode is a reset over Zenoh, as `camon run` does, without
    starting a single process again. The robots `--stay`, take each seed from
    the simulator, report each episode's own traffic and close everything of
    an episode when it ends, so an episode gives the result JSON that fresh
    processes give (tests/test_determinism.py checks it). No chaos, no
    dashboard: those are `camon run`'s."""

    def __init__(self, cfg: RunConfig, stop: threading.Event | None = None):
        if cfg.chaos or cfg.dashboard_port is not None or cfg.record:
            raise ValueError("a kept team runs no --chaos, no --dashboard and no --record")
        cfg.validate()
        self.cfg = cfg
        self.stop = stop or threading.Event()
        self.log_dir = cfg.log_dir or tempfile.mkdtemp(prefix="camon-team-")
        self._group: ProcessGroup | None = None
        self._session: Any = None
        self._token = secrets.token_hex(16)

    def __enter__(self) -> Team:
        endpoint = f"tcp/127.0.0.1:{free_port()}"
        self._group = ProcessGroup(self.log_dir).__enter__()
        try:
            _spawn_team(self.cfg, self._group, endpoint, self._token, self.log_dir, stay=True)
            self._session = open_session(make_config("client", connect=[endpoint]), wait_s=60.0, stop=self.stop)
        except BaseException:
            self._group.close()
            raise
        return self

    def run(self, seed: int) -> dict:
        """One episode of this team on `seed`; RunError when it cannot be run
        (the team is then spent: start another)."""
        cfg = replace(self.cfg, seed=seed)
        cfg.validate()
        for i in range(cfg.agents):
            if not self._group.alive(f"agent{i}"):
                raise RunError(f"robot {i} of the kept team exited: see {self.log_dir}/agent{i}.log")
        return asyncio.run(_drive_on_bus(cfg, self._group, self._session, Keys(cfg.team), self.log_dir,
                                         time.monotonic(), False, self.stop, self._token, stay=True))

    def __exit__(self, *exc) -> None:
        if self._session is not None:
            self._session.close()
        if self._group is not None:
            self._group.close()


class _Watch:
    """Everything the launcher sees on the wire: counts by kind, claims,
    telemetry. Fed by the launcher's loop, as each sample arrives."""

    def __init__(self):
        self.messages: dict[str, int] = {}
        self.bytes: dict[str, int] = {}
        self.claims: list[tuple[float, Claim]] = []
        self.telemetry: dict[int, Telemetry] = {}
        self.asks: dict[int, list] = {}
        self.malformed = 0
        self.forged: set[bytes] = set()  # claims the launcher forged itself: not the team's
        self.held: list = []  # liveliness tokens forged by --chaos forge-alive
        self.agents = 10_000  # the team size, once known: telemetry from other ids is dropped
        self.goals: list[str] = []  # the episode's, once reset
        # Every telemetry report: (t, robot, the epoch it leads at, or None).
        self.reports: list[tuple[float, int, int | None]] = []

    def on_sample(self, key: str, data: bytes) -> None:
        """Count, decode, store."""
        kind = wire_kind(key)
        self.messages[kind] = self.messages.get(kind, 0) + 1
        self.bytes[kind] = self.bytes.get(kind, 0) + len(data)
        try:
            if kind == "claim":
                if bytes(data) in self.forged:
                    return
                c = decode(data, Claim)
                if TeamKeys.sender(key) != c.holder:
                    raise ValueError(f"claim for robot {c.holder} on {key}")
                self.claims.append((time.time(), c))
            elif kind == "telemetry":
                t = decode(data, Telemetry)
                if TeamKeys.sender(key) != t.robot or \
                        not 0 <= t.robot < self.agents:
                    raise ValueError(f"telemetry for robot {t.robot} on {key}: not a robot of this team")
                self.telemetry[t.robot] = t
                self.reports.append((t.t, t.robot, t.epoch if t.leading else None))
                self.asks.setdefault(t.robot, []).extend(t.asks_new)
        except Exception:
            self.malformed += 1

    def holder(self) -> int | None:
        if not self.claims:
            return None
        return max(self.claims, key=lambda tc: (tc[1].epoch, tc[1].holder))[1].holder


async def _drive_on_bus(cfg: RunConfig, group: ProcessGroup, session, keys: Keys, log_dir: str, t0: float,
                        progress: bool, stop: threading.Event, token: str = "", stay: bool = False) -> dict:
    bus = ZenohBus(session, keys.root)
    try:
        return await drive(cfg, group, bus, log_dir, t0, progress, stop, token, stay)
    finally:
        bus.close()


async def drive(cfg: RunConfig, group: Processes, bus: Bus, log_dir: str, t0: float, progress: bool,
                stop: threading.Event, token: str = "", stay: bool = False) -> dict:
    """Reset the episode, follow its score to the end, and return its result:
    the operator's part of `camon run`, over any bus (camon.tools.local_team
    drives a team of tasks with it)."""
    sim = SimClient(bus)
    deadline = time.monotonic() + 60.0
    while not await sim.sim_alive(timeout=0.5):
        if not group.alive("sim"):
            raise RunError(f"the simulator exited at start: see {log_dir}/sim.log")
        if time.monotonic() > deadline or stop.is_set():
            raise RunError(f"the simulator did not come up within 60 s: see {log_dir}/sim.log")
    if cfg.record:
        from camon.tools.recorder import wait_for_recorder

        if (why := await wait_for_recorder(bus, lambda: group.alive("recorder"), deadline, stop)) is not None:
            raise RunError(f"{why}: see {log_dir}/recorder.log")
    watch = _Watch()
    watch.agents = cfg.agents
    scores = bus.subscribe(TeamKeys.SCORE, "score")
    everything = bus.subscribe("**", "watch")

    async def follow() -> None:
        async for s in everything:
            watch.on_sample(f"{bus.root}/{s.key}", s.payload)

    follower = asyncio.get_running_loop().create_task(follow())
    subs = [scores, everything]
    try:
        # Colour only for a vision model: labels and depth are all the rest of
        # the robot uses, and the lit pass is half of the simulator's time.
        info = await sim.reset(cfg.seed, cfg.agents, cfg.goals, cfg.max_steps, cfg.clock, house=cfg.house,
                               token=token, rgb=cfg.describer == "openai", starts=cfg.start_poses())
    except SimError as e:
        raise RunError(str(e)) from e
    watch.goals = list(info.goals)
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
            score = await next_score(scores, info.episode, 0.5)
            if score is None:
                continue
            last = score
            while chaos and score.round >= chaos[0].at:
                assert isinstance(group, ProcessGroup)  # chaos needs processes: in_process_check refuses it
                done_chaos.append(await do_chaos(chaos.pop(0), group, watch, score.round, bus, cfg, info.episode))
            if bar:
                bar.show(score)
            if score.done:
                break
    finally:
        if bar:
            bar.end()
    if last is None or not last.done:
        follower.cancel()
        for s in subs:
            s.close()
        raise RunError("interrupted before the episode ended")
    if stay:
        # Robots that stay report their episode's end, and must have before
        # the next reset: their last telemetry, which says done.
        t_end = time.monotonic() + 10.0
        while time.monotonic() < t_end and not all(
                getattr(watch.telemetry.get(i), "done", False) for i in range(cfg.agents) if group.alive(f"agent{i}")):
            await asyncio.sleep(0.02)
    for i in range(cfg.agents if not stay else 0):
        t_end = time.monotonic() + 5.0
        while group.alive(f"agent{i}") and time.monotonic() < t_end:
            await asyncio.sleep(0.05)  # the loop keeps reading the robots' last telemetry meanwhile
    if not stay:
        await asyncio.sleep(0.3)  # the robots' last telemetry
    follower.cancel()
    for s in subs:
        s.close()
    for h in watch.held:
        h.close()
    return result_of(cfg, info, last, group, watch, done_chaos, log_dir, t0).to_dict()
