"""Several hosts on one machine: network namespaces joined by veth pairs to
a bridge in a switch namespace of their own. The router, the simulator and
each robot run in their own namespace with their own address; an episode
runs to its end while one robot's link is cut and brought back.

Needs root and iproute2 (CI runs as root); skipped with the reason otherwise.
"""

from __future__ import annotations

import json
import os
import queue
import shutil
import subprocess
import threading
import time

import pytest

from camon.tools.procgroup import python_cmd
from tests.helpers.team import prefix, start_agent, start_router, start_sim

SUBNET = "10.88.0"


def _ip(*args: str, ns: str | None = None) -> None:
    r = subprocess.run([*prefix(ns), "ip", *args], capture_output=True, text=True, timeout=30)
    if r.returncode != 0:
        raise RuntimeError(f"ip {' '.join(args)} (netns {ns}): {r.stderr.strip()}")


class Hosts:
    """A switch namespace with a bridge, and a namespace per host plugged into it."""

    def __init__(self, tag: str):
        self.tag = tag
        self.switch = f"{tag}sw"
        self.ns: dict[str, str] = {}
        self.addr: dict[str, str] = {}
        _ip("netns", "add", self.switch)
        _ip("link", "add", "br0", "type", "bridge", ns=self.switch)
        _ip("link", "set", "br0", "up", ns=self.switch)

    def add(self, name: str, last_octet: int) -> str:
        ns = f"{self.tag}{name}"
        inner, port = f"{self.tag}{name}", f"{self.tag}{name}p"
        _ip("netns", "add", ns)
        _ip("link", "add", inner, "type", "veth", "peer", "name", port)
        _ip("link", "set", inner, "netns", ns)
        _ip("link", "set", port, "netns", self.switch)
        _ip("link", "set", port, "master", "br0", ns=self.switch)
        _ip("link", "set", port, "up", ns=self.switch)
        _ip("link", "set", "lo", "up", ns=ns)
        _ip("addr", "add", f"{SUBNET}.{last_octet}/24", "dev", inner, ns=ns)
        _ip("link", "set", inner, "up", ns=ns)
        self.ns[name], self.addr[name] = ns, f"{SUBNET}.{last_octet}"
        return ns

    def link(self, name: str, up: bool) -> None:
        """The host's own end of its cable, as `ip link set ... down/up` does it."""
        _ip("link", "set", f"{self.tag}{name}", "up" if up else "down", ns=self.ns[name])

    def close(self) -> None:
        for ns in [*self.ns.values(), self.switch]:
            subprocess.run(["ip", "netns", "del", ns], capture_output=True, timeout=30)


@pytest.fixture
def hosts():
    if os.geteuid() != 0:
        pytest.skip("network namespaces need root (CI runs as root)")
    if shutil.which("ip") is None:
        pytest.skip("iproute2's `ip` is not installed")
    tag = f"c{os.getpid() % 100000}"
    try:
        h = Hosts(tag)
    except RuntimeError as e:
        subprocess.run(["ip", "netns", "del", f"{tag}sw"], capture_output=True)
        pytest.skip(f"cannot create network namespaces here: {e}")
    try:
        yield h
    finally:
        h.close()


def _lines(proc) -> queue.SimpleQueue:
    q: queue.SimpleQueue = queue.SimpleQueue()

    def pump() -> None:
        for line in proc.stdout:
            try:
                q.put(json.loads(line))
            except json.JSONDecodeError:
                continue

    threading.Thread(target=pump, daemon=True).start()
    return q


def _until(q: queue.SimpleQueue, pred, timeout: float, what: str) -> dict:
    deadline = time.monotonic() + timeout
    last = None
    while time.monotonic() < deadline:
        try:
            s = q.get(timeout=0.5)
        except queue.Empty:
            continue
        if "round" not in s:
            continue
        last = s
        if pred(s):
            return s
    raise AssertionError(f"{what}: not within {timeout:.0f} s; the last score: {last}")


@pytest.mark.slow
def test_episode_across_namespaces_with_a_robot_cut_off_and_back(hosts, procs):
    team = "default"  # the robots are started with only --id and --connect
    hosts.add("r", 1)
    hosts.add("s", 2)
    hosts.add("w", 3)  # the score watcher: a host of its own too
    for i in range(3):
        hosts.add(f"a{i}", 10 + i)
    router = f"tcp/{hosts.addr['r']}:7447"
    start_router(procs, f"tcp/{hosts.addr['r']}:7447", ns=hosts.ns["r"])
    watcher = procs.spawn("watch", prefix(hosts.ns["w"]) + python_cmd(
        "tests.helpers.watch_score", "--connect", router, "--team", team, "--seconds", "400"), capture=True)
    scores = _lines(watcher)
    start_sim(procs, router, team, seed=4, goals=8, max_steps=400, ns=hosts.ns["s"])
    # Robots 0 and 1 as a host needs them: `camon-agent --id N --connect EP`, the
    # rest from the simulator's episode. Robot 2, the one cut off, also gets a
    # short link lease, so that its session loses the router and reconnects.
    for i in range(2):
        start_agent(procs, i, router, team, ns=hosts.ns[f"a{i}"], minimal=True)
    start_agent(procs, 2, router, team, ns=hosts.ns["a2"], minimal=True, args=["--lease-ms", "1000"])

    first = _until(scores, lambda s: s["round"] >= 25 and all(s["alive"]), 180, "three robots stepping")
    assert not first["done"]
    cut = 2
    hosts.link(f"a{cut}", up=False)
    t_cut = time.monotonic()
    gone = _until(scores, lambda s: not s["alive"][cut], 60, f"robot {cut} noticed as gone")
    # The team carries on without it.
    on = _until(scores, lambda s: s["round"] >= gone["round"] + 30, 60, "the others stepping on")
    # Down for longer than the robot's own lease too, so that its session
    # loses the router and must reconnect by itself.
    time.sleep(max(0.0, 3.0 - (time.monotonic() - t_cut)))
    assert not on["alive"][cut] and on["alive"][0] and on["alive"][1]
    steps_cut = on["steps"][cut]
    hosts.link(f"a{cut}", up=True)
    back = _until(scores, lambda s: s["alive"][cut] and s["steps"][cut] > steps_cut + 3, 90,
                  f"robot {cut} rejoined and stepping")
    final = _until(scores, lambda s: s["done"], 300, "the end of the episode")
    assert final["episode"] == first["episode"] == back["episode"]
    assert final["progress"] > 0
    assert final["steps"][cut] > steps_cut
    for i in range(3):
        assert procs.wait(f"agent{i}", 60) == 0, f"agent{i} did not end cleanly"
    print(f"cut at round {gone['round']}, rejoined by round {back['round']}, done at round {final['round']} "
          f"with progress {final['progress']:.2f}")
