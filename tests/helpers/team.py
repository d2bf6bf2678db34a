"""A team deployed the way deploy/README.md says: `camon router`, `camon-sim`
and `camon-agent --id N` as separate processes, each a client of the router
(optionally each inside a network namespace), and a score watcher."""

from __future__ import annotations

import queue
import time
from collections.abc import Sequence

import zenoh

from camon.bus.zconf import make_config, open_session
from camon.protocol import Keys, MalformedMessage, Score, decode
from camon.tools.procgroup import ProcessGroup, python_cmd


def prefix(ns: str | None) -> list[str]:
    return ["ip", "netns", "exec", ns] if ns else []


def start_router(group: ProcessGroup, listen: str, *, ns: str | None = None, config: str | None = None,
                 cwd: str | None = None, lease_ms: int = 1000, name: str = "router"):
    extra = ["--config", config] if config else []
    return group.spawn(name, prefix(ns) + python_cmd("camon.tools.cli", "router", "--listen", listen,
                                                     "--lease-ms", str(lease_ms), *extra), cwd=cwd)


def start_sim(group: ProcessGroup, connect: str, team: str, *, seed: int = 4, agents: int = 3, goals: int = 5,
              max_steps: int = 200, ns: str | None = None, config: str | None = None, cwd: str | None = None,
              lease_ms: int = 1000):
    extra = ["--config", config] if config else []
    return group.spawn("sim", prefix(ns) + python_cmd(
        "sim_server.cli", "--mode", "client", "--connect", connect, "--team", team, "--seed", str(seed),
        "--agents", str(agents), "--goals", str(goals), "--max-steps", str(max_steps), "--lease-ms", str(lease_ms),
        "--frame-hz", "0", *extra), cwd=cwd)


def start_agent(group: ProcessGroup, rid: int, connect: str, team: str, *, ns: str | None = None,
                config: str | None = None, cwd: str | None = None, lease_ms: int = 1000, args: Sequence[str] = (),
                env: dict[str, str] | None = None, minimal: bool = False):
    """`camon-agent` as a host would start it; with `minimal`, only `--id` and
    `--connect` (team `default`, the episode's parameters from the simulator)."""
    if minimal:
        return group.spawn(f"agent{rid}", prefix(ns) + python_cmd(
            "agent_process.main", "--id", str(rid), "--connect", connect, *args), cwd=cwd, env=env)
    extra = (["--config", config] if config else []) + list(args)
    return group.spawn(f"agent{rid}", prefix(ns) + python_cmd(
        "agent_process.main", "--id", str(rid), "--connect", connect, "--team", team,
        "--lease-ms", str(lease_ms), *extra), cwd=cwd, env=env)


class ScoreWatch:
    """The simulator's score as a client of the router sees it."""

    def __init__(self, connect: Sequence[str], team: str, conf: zenoh.Config | None = None):
        self.q: queue.SimpleQueue = queue.SimpleQueue()
        conf = conf or make_config("client", connect=list(connect), lease_ms=1000)
        self.session = open_session(conf, wait_s=30)
        self.sub = self.session.declare_subscriber(Keys(team).score, zenoh.handlers.Callback(
            lambda s: self.q.put(s.payload.to_bytes()), None, indirect=False))
        self.last: Score | None = None

    def until(self, pred, timeout: float, group: ProcessGroup | None = None) -> Score:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if group is not None and not group.alive("sim"):
                raise AssertionError("the simulator exited")
            try:
                s = decode(self.q.get(timeout=0.5), Score)
            except (queue.Empty, MalformedMessage):
                continue
            self.last = s
            if pred(s):
                return s
        raise AssertionError(f"no such score within {timeout:.0f} s; the last: {self.last}")

    def close(self) -> None:
        self.sub.undeclare()
        self.session.close()
