"""Deployment through `camon router`: every process a client of the router,
as deploy/README.md describes; the router killed mid-episode and started
again; `camon router`'s arguments."""

from __future__ import annotations

import signal
import subprocess
import sys
import time

import pytest

from tests.helpers.team import ScoreWatch, start_agent, start_router, start_sim


def test_router_arguments():
    for args, why in ((["router"], "give --listen"), (["router", "--listen", "nonsense"], "invalid Zenoh endpoint"),
                      (["router", "--listen", "tcp/127.0.0.1:1", "--lease-ms", "5"], "at least 200"),
                      (["router", "--config", "/nonexistent.json5"], "cannot load Zenoh config")):
        r = subprocess.run([sys.executable, "-m", "camon.cli", *args], capture_output=True, text=True, timeout=60)
        assert r.returncode == 2, (args, r.stderr)
        assert why in r.stderr, (args, r.stderr)


def test_deploy_configs_load():
    from camon.zconf import make_config

    for name in ("deploy/router.json5", "deploy/agent.json5"):
        make_config("client", config_file=name)


@pytest.mark.slow
def test_router_killed_and_started_again_mid_episode(procs, endpoint):
    team = "redeploy"
    start_router(procs, endpoint)
    watch = ScoreWatch([endpoint], team)
    try:
        start_sim(procs, endpoint, team, max_steps=200)
        for rid in range(3):
            start_agent(procs, rid, endpoint, team)
        before = watch.until(lambda s: s.round >= 30, timeout=120, group=procs)
        assert not before.done
        procs.signal("router", signal.SIGKILL)
        procs.wait("router", 10)
        time.sleep(1.0)
        start_router(procs, endpoint)
        t0 = time.monotonic()
        again = watch.until(lambda s: s.round > before.round + 5, timeout=60, group=procs)
        resumed_s = time.monotonic() - t0
        final = watch.until(lambda s: s.done, timeout=180, group=procs)
    finally:
        watch.close()
    # The same episode went on: every robot back and stepping after the restart.
    assert again.episode == before.episode == final.episode
    assert all(r.alive for r in again.robots), again.robots
    assert final.metrics["progress"] > 0
    assert all(r.steps > before.round for r in final.robots), [r.steps for r in final.robots]
    for rid in range(3):
        assert procs.wait(f"agent{rid}", 30) == 0, f"agent{rid} did not end cleanly"
    print(f"resumed {resumed_s:.1f} s after the router came back; progress {final.metrics['progress']:.2f}")
