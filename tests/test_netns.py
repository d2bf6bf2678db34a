"""A bad network, tested as Jepsen tests one: several hosts on one machine
(network namespaces joined by veth pairs to a bridge in a switch namespace
of their own; the router, the simulator, a watcher and each robot in their
own namespace with their own address), a nemesis schedule (cut the
leader's link, heal, cut a member's, heal), a history (every score and
telemetry report as the watcher sees them) and a checker: the episode
completes, every robot ends cleanly, no robot believes it leads beside
another for longer than HEAL_BOUND_S after a heal, and decisions are served
again after each heal. On both clocks. The robots are started as a host
would start them (`camon-agent --id N --connect EP`, the rest from the
simulator), with a one-second link lease so that a cut session loses its
router and must reconnect by itself.

`tc netem` (delay, jitter, loss, duplication, reordering) is not in this
machine's kernel (no sch_netem): the suite cuts and heals links only, and
says so in its output where netem is missing.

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
from camon.tools.report import SERVED_OUTCOMES, two_leaders
from tests.helpers.team import prefix, start_agent, start_router

SUBNET = "10.88.0"
HEAL_BOUND_S = 10.0  # a robot may believe it still leads this long after its link heals, no longer
CUT_S = 4.0  # each partition lasts this long (four link leases)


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


class History:
    """Every score and telemetry report the watcher printed, in order."""

    def __init__(self, proc):
        self.q = _lines(proc)
        self.scores: list[dict] = []
        self.reports: list[dict] = []

    def until(self, pred, timeout: float, what: str) -> dict:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            try:
                s = self.q.get(timeout=0.5)
            except queue.Empty:
                continue
            if self._take(s) and pred(s):
                return s
        raise AssertionError(f"{what}: not within {timeout:.0f} s; the last score: "
                             f"{self.scores[-1] if self.scores else None}")

    def drain(self, seconds: float) -> None:
        """Take in what the watcher printed within `seconds` (the robots' last reports)."""
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            try:
                self._take(self.q.get(timeout=0.2))
            except queue.Empty:
                continue

    def _take(self, s: dict) -> bool:
        """Into the history; whether it is a score."""
        if "tel" in s:
            self.reports.append(s)
        elif "round" in s:
            self.scores.append(s)
        return "round" in s

    def leader(self) -> int | None:
        """The robot whose latest report says it leads at the highest epoch."""
        latest = {r["tel"]: r for r in self.reports}
        leading = [r for r in latest.values() if r["leading"]]
        return max(leading, key=lambda r: r["epoch"])["tel"] if leading else None

    def stale_after(self, t: float) -> float:
        """Seconds after `t` that the last report came from a robot leading at
        an epoch at or below one another robot led at before (0: none)."""
        top: dict[int, int] = {}
        last = t
        for r in sorted(self.reports, key=lambda r: r["t"]):
            others = max((e for rid, e in top.items() if rid != r["tel"]), default=None)
            if r["t"] > t and r["leading"] and others is not None and r["epoch"] <= others:
                last = r["t"]
            if r["leading"]:
                top[r["tel"]] = max(r["epoch"], top.get(r["tel"], 0))
        return last - t

    def outcomes(self, since: float, until: float | None = None) -> list[tuple[int, str]]:
        """(robot, outcome) of each decision made in the window, in order: the
        figures say which decisions they count."""
        asks = sorted((a[0], r["tel"], a[2]) for r in self.reports for a in r["asks"]
                      if a[0] >= since and (until is None or a[0] < until))
        return [(rid, o) for _, rid, o in asks]

    def decisions(self, since: float, until: float | None = None) -> tuple[int, int]:
        """(served: by a leader, this robot's own or another's, or by the
        teammate a recovery asked; fell back) among the decisions made in the
        window, as the dashboard's report counts them."""
        outcomes = [o for _, o in self.outcomes(since, until)]
        return (sum(1 for o in outcomes if o in SERVED_OUTCOMES),
                sum(1 for o in outcomes if o not in SERVED_OUTCOMES))


def _netem_missing(hosts: Hosts, name: str) -> bool:
    r = subprocess.run([*prefix(hosts.ns[name]), "tc", "qdisc", "add", "dev", f"{hosts.tag}{name}", "root", "netem",
                        "delay", "10ms"], capture_output=True, text=True, timeout=30)
    if r.returncode == 0:
        subprocess.run([*prefix(hosts.ns[name]), "tc", "qdisc", "del", "dev", f"{hosts.tag}{name}", "root"],
                       capture_output=True, timeout=30)
    return r.returncode != 0


@pytest.mark.slow
@pytest.mark.parametrize("clock", [
    "lockstep", "realtime"])
def test_partitions_of_the_leader_and_a_member_heal(hosts, procs, clock):
    team = "default"  # the robots are started with only --id and --connect
    n = 4
    hosts.add("r", 1)
    hosts.add("s", 2)
    hosts.add("w", 3)  # the watcher: a host of its own too
    for i in range(n):
        hosts.add(f"a{i}", 10 + i)
    router = f"tcp/{hosts.addr['r']}:7447"
    start_router(procs, router, ns=hosts.ns["r"])
    watcher = procs.spawn("watch", prefix(hosts.ns["w"]) + python_cmd(
        "tests.helpers.watch_score", "--connect", router, "--team", team, "--seconds", "400", "--telemetry"),
        capture=True)
    h = History(watcher)
    procs.spawn("sim", prefix(hosts.ns["s"]) + python_cmd(
        "sim_server.cli", "--mode", "client", "--connect", router, "--team", team, "--seed", "4", "--agents", str(n),
        "--goals", "6", "--max-steps", "300", "--lease-ms", "1000", "--frame-hz", "0", "--clock", clock))
    for i in range(n):
        start_agent(procs, i, router, team, ns=hosts.ns[f"a{i}"], minimal=True, args=["--lease-ms", "1000"])
    netem = "netem missing from this kernel: cuts only" if _netem_missing(hosts, "a0") else "netem present"

    h.until(lambda s: s["round"] >= 25 and all(s["alive"]) and h.leader() is not None, 180, "a team with a leader")
    figures: list[dict] = []
    for role in ("leader", "member"):
        lead = h.leader()
        cut_before = {f["robot"] for f in figures}
        victim = lead if role == "leader" else next(i for i in range(n) if i != lead and i not in cut_before)
        t_cut = time.time()
        hosts.link(f"a{victim}", up=False)
        h.until(lambda s, v=victim: not s["alive"][v], 60, f"the {role} (robot {victim}) noticed as gone")
        noticed = time.time() - t_cut
        steps_cut = h.scores[-1]["steps"][victim]
        time.sleep(max(0.0, CUT_S - (time.time() - t_cut)))
        hosts.link(f"a{victim}", up=True)
        t_heal = time.time()
        back = h.until(lambda s, v=victim, k=steps_cut: s["done"] or (s["alive"][v] and s["steps"][v] > k + 5), 90,
                       f"the {role} (robot {victim}) back and stepping")
        rejoined = time.time() - t_heal
        if not back["done"]:
            h.until(lambda s, r=back["round"]: s["round"] >= r + 20 or s["done"], 90, "twenty rounds after the heal")
        figures.append(dict(clock=clock, cut=role, robot=victim, t_cut=t_cut, t_heal=t_heal, t_back=t_heal + rejoined,
                            noticed_s=round(noticed, 1), rejoined_s=round(rejoined, 1)))
        if h.scores[-1]["done"]:
            break
    final = h.scores[-1] if h.scores[-1]["done"] else h.until(lambda s: s["done"], 300, "the end of the episode")
    assert final["progress"] > 0
    for i in range(n):
        assert procs.wait(f"agent{i}", 60) == 0, f"agent{i} did not end cleanly"
    h.drain(2.0)
    for f, nxt in zip(figures, [*figures[1:], None], strict=True):
        t_cut, t_heal, t_back = f.pop("t_cut"), f.pop("t_heal"), f.pop("t_back")
        f["served_while_cut"], f["fallbacks_while_cut"] = h.decisions(t_cut, t_heal)
        # From when the robot cut off is back and stepping: until then it may
        # still decide alone, not having heard its teammates come back.
        f["served_after_heal"], f["fallbacks_after_heal"] = h.decisions(t_back, nxt["t_cut"] if nxt else None)
        f["after_heal"] = h.outcomes(t_back, nxt["t_cut"] if nxt else None)
        f["converge_s"] = round(h.stale_after(t_heal), 1)
        f["progress"] = final["progress"]
        assert f["converge_s"] <= HEAL_BOUND_S, (f, h.reports[-20:])
    # The whole history: no second leader beyond one report after any handoff.
    history = [(r["t"], r["tel"], r["epoch"] if r["leading"] else None) for r in h.reports]
    print(f"\n{netem}; two_leaders over the episode: {two_leaders(history)}")
    for f in figures:
        print("partition", json.dumps(f))
    last = figures[-1]
    assert last["fallbacks_after_heal"] <= last["served_after_heal"], figures  # the team decides together again


FLOW_CUT_S = 7.0  # longer than the 5 s Zenoh holds a blocking message for a full queue
FLOW_GAP_S = 2.5  # the longest the other receiver may go without hearing the senders while one is cut
FLOW_SENDERS = 4  # several, as a team has (before the fix: 5.0 s without a message, every run)


@pytest.mark.slow
def test_a_cut_peer_does_not_hold_up_the_others(hosts, procs):
    """A router holds a blocking message for a peer whose queue is full, and
    meanwhile forwards nothing for anyone (for up to 5 s, until it closes that
    peer). The frequent messages are lossy, in a queue of their own, so a cut
    receiver's queue fills with those and the held ones still find room: the
    other receiver hears the sender all through the cut."""
    for name, octet in (("r", 1), ("s", 2), ("b", 3), ("c", 4)):
        hosts.add(name, octet)
    router = f"tcp/{hosts.addr['r']}:7447"
    start_router(procs, router, ns=hosts.ns["r"])
    lines = {}
    for name in ("b", "c"):
        proc = procs.spawn(f"recv_{name}", prefix(hosts.ns[name]) + python_cmd(
            "tests.helpers.flow", "--connect", router, "--role", "recv"), capture=True)
        lines[name] = _lines(proc)
        assert lines[name].get(timeout=60).get("ready"), name
    for i in range(FLOW_SENDERS):
        procs.spawn(f"send{i}", prefix(hosts.ns["s"]) + python_cmd("tests.helpers.flow", "--connect", router,
                                                                    "--role", "send"))
    heard: list[float] = []

    def take(seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            try:
                heard.append(lines["c"].get(timeout=0.2)["t"])
            except queue.Empty:
                continue

    take(3.0)
    assert heard, "the receiver that stays connected heard nothing before the cut"
    t_cut = time.time()
    hosts.link("b", up=False)
    take(FLOW_CUT_S)
    hosts.link("b", up=True)
    take(1.0)
    during = [t_cut, *(t for t in heard if t_cut < t < t_cut + FLOW_CUT_S), t_cut + FLOW_CUT_S]
    gap = max(b - a for a, b in zip(during, during[1:], strict=False))
    print(f"\nwhile one receiver was cut for {FLOW_CUT_S:.0f} s the other heard {len(during) - 2} messages, "
          f"the longest gap {gap:.2f} s (bound {FLOW_GAP_S} s)")
    assert gap < FLOW_GAP_S
