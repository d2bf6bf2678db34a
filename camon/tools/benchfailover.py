"""`camon bench failover`: SIGKILL the leader at random moments and time the
team's next served decision, next to the time Zenoh takes to tell that the
killed robot's liveliness token is gone, both measured in the same run.

The team is `camon.tools.benchpeer --robot` processes (a robot's team runtime over
a real Zenoh router on 127.0.0.1, asking every 20 ms while it does not lead);
each served decision is announced on `bench/served/<id>`. After each kill the
robot is started again (it rejoins without bootstrapping), so every kill hits
a full team.
"""

from __future__ import annotations

import json
import os
import random
import signal
import sys
import threading
import time

from camon.bus.zconf import free_port, make_config, open_session
from camon.tools.procgroup import ProcessGroup, python_cmd


class _Watch:
    """The bench's own session: claims (who leads), liveliness (who is
    gone, and when), and served decisions."""

    def __init__(self, session, team: str):
        import zenoh

        from camon.protocol import Claim, decode

        self.lock = threading.Lock()
        self.holder: tuple[int, int] | None = None  # (epoch, holder)
        self.gone: dict[int, float] = {}
        self.present: set[int] = set()
        self.served: list[float] = []
        root = f"camon/{team}"

        def on_claim(s):
            try:
                c = decode(s.payload.to_bytes(), Claim)
            except Exception:
                return
            with self.lock:
                if self.holder is None or (c.epoch, c.holder) > self.holder:
                    self.holder = (c.epoch, c.holder)

        def on_alive(s):
            rid = int(str(s.key_expr).rsplit("/", 1)[1])
            with self.lock:
                if s.kind == zenoh.SampleKind.DELETE:
                    self.gone[rid] = time.time()
                    self.present.discard(rid)
                else:
                    self.present.add(rid)

        def on_served(s):
            t = json.loads(s.payload.to_bytes())["t"]
            with self.lock:
                self.served.append(t)

        cb = zenoh.handlers.Callback
        self._subs = [
            session.declare_subscriber(f"{root}/leader/claim/*", cb(on_claim, None, indirect=False)),
            session.declare_subscriber(f"{root}/bench/served/*", cb(on_served, None, indirect=False)),
            session.liveliness().declare_subscriber(f"{root}/alive/agent/*", cb(on_alive, None, indirect=False),
                                                    history=True),
        ]

    def close(self) -> None:
        for s in self._subs:
            s.undeclare()


def bench_failover(kills: int = 20, robots: int = 4, seed: int = 0, out=sys.stderr,
                   log_dir: str | None = None) -> list[dict]:
    import numpy as np

    from camon.tools.bench import row

    rng = random.Random(seed)
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    team = f"benchfail{os.getpid()}"

    def peer(rid: int, rejoin: bool) -> list[str]:
        return python_cmd("camon.tools.benchpeer", "--robot", str(rid), "--connect", endpoint, "--team", team,
                          "--agents", str(robots), "--asks", "1000000", "--seconds", "900", "--announce",
                          *(["--rejoin"] if rejoin else []))

    failover_ms: list[float] = []
    delete_ms: list[float] = []
    skipped: list[str] = []
    with ProcessGroup(log_dir) as group:
        group.spawn("router", python_cmd("camon.tools.benchpeer", "--router", "--connect", endpoint, "--team", team,
                                         "--seconds", "900"))
        with open_session(make_config("client", connect=[endpoint]), wait_s=30) as s:
            watch = _Watch(s, team)
            try:
                for rid in range(robots):
                    group.spawn(f"robot{rid}", peer(rid, False))
                _wait(lambda: len(watch.present) == robots and watch.holder is not None, 60, "the team to form")
                for k in range(kills):
                    time.sleep(rng.uniform(0.2, 0.8))  # a random moment of the leader's term
                    with watch.lock:
                        holder = watch.holder[1]
                    proc = group.procs.get(f"robot{holder}")
                    t_kill = time.time()
                    os.kill(proc.pid, signal.SIGKILL)
                    try:
                        _wait(lambda h=holder, t0=t_kill: watch.gone.get(h, 0) >= t0, 10, "the liveliness delete")
                        _wait(lambda t0=t_kill: any(t > t0 for t in watch.served), 10, "a served decision")
                    except TimeoutError as e:
                        skipped.append(f"kill {k + 1} (robot {holder}): {e}")
                        print(f"bench failover: kill {k + 1}/{kills}: {e}", file=out, flush=True)
                        proc.wait(5)
                        group.spawn(f"robot{holder}", peer(holder, True))
                        _wait(lambda: len(watch.present) == robots, 60, "the killed robot to rejoin")
                        continue
                    with watch.lock:
                        delete_ms.append((watch.gone[holder] - t_kill) * 1000)
                        failover_ms.append((min(t for t in watch.served if t > t_kill) - t_kill) * 1000)
                    print(f"bench failover: kill {k + 1}/{kills} (robot {holder}): next decision served after "
                          f"{failover_ms[-1]:.1f} ms, token gone after {delete_ms[-1]:.1f} ms", file=out, flush=True)
                    proc.wait(5)
                    group.spawn(f"robot{holder}", peer(holder, True))
                    _wait(lambda: len(watch.present) == robots, 60, "the killed robot to rejoin")
            finally:
                watch.close()
    if not failover_ms:
        raise RuntimeError("no kill was followed by a served decision")
    params = {"kills": len(failover_ms), "skipped": skipped, "robots": robots,
              "limit_is": "time from the SIGKILL until the killed robot's liveliness token is reported gone",
              "target_p50_ms": 50.0}
    return [row("failover_ms", float(np.percentile(failover_ms, q)), "ms", float(np.percentile(delete_ms, q)),
                {**params, "stat": stat}) for stat, q in (("p50", 50), ("p99", 99))]


def _wait(cond, timeout: float, what: str) -> None:
    deadline = time.monotonic() + timeout
    while not cond():
        if time.monotonic() > deadline:
            raise TimeoutError(f"timed out waiting for {what}")
        time.sleep(0.002)
