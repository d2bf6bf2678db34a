"""Deployment through `camon router`: every process a client of the router,
as deploy/README.md describes; the router killed mid-episode and started
again; `camon router`'s arguments."""

from __future__ import annotations

import json
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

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


# ---------------------------------------------------------------- TLS, users, access control

REPO = Path(__file__).resolve().parent.parent


@pytest.fixture
def secure(tmp_path) -> Path:
    """deploy/secure copied, with a fresh test CA and router certificate."""
    if shutil.which("openssl") is None:
        pytest.skip("openssl is needed to make the test certificates")
    d = tmp_path / "secure"
    shutil.copytree(REPO / "deploy" / "secure", d, ignore=shutil.ignore_patterns("certs"))
    subprocess.run(["bash", str(d / "make-certs.sh"), str(d / "certs")], check=True, capture_output=True, timeout=60)
    return d


def _client(secure: Path, team: str | None, endpoint: str, password: str | None = None):
    """A session config as a host of `team` would have it (None: TLS with no user)."""
    from camon.zconf import make_config

    if team is None:
        conf = make_config("client", connect=[endpoint])
    else:
        conf = make_config("client", connect=[endpoint], config_file=str(secure / f"{team}.json5"))
        if password is not None:
            conf.insert_json5("transport/auth/usrpwd/password", json.dumps(password))
    conf.insert_json5("transport/link/tls/root_ca_certificate", json.dumps(str(secure / "certs" / "ca.pem")))
    return conf


@pytest.mark.slow
def test_secure_episode_over_tls_with_users_and_team_access_control(procs, secure):
    import zenoh

    from camon.zconf import ConfigError, free_port, open_session

    port = free_port()
    tls = f"tls/127.0.0.1:{port}"
    cwd = str(secure)
    start_router(procs, tls, config="router.json5", cwd=cwd)
    start_sim(procs, tls, "alpha", agents=2, goals=5, max_steps=150, config="alpha.json5", cwd=cwd)
    for rid in range(2):
        start_agent(procs, rid, tls, "alpha", config="alpha.json5", cwd=cwd)
    watch = ScoreWatch([tls], "alpha", conf=_client(secure, "alpha", tls))
    beta = open_session(_client(secure, "beta", tls), wait_s=20)
    beta2 = open_session(_client(secure, "beta", tls), wait_s=20)
    cb = zenoh.handlers.Callback
    try:
        watch.until(lambda s: s.round >= 5, timeout=120, group=procs)
        # Another team's session is connected and works on its own keys ...
        own: list[str] = []
        beta.declare_subscriber("camon/beta/**", cb(lambda s: own.append(str(s.key_expr)), None, indirect=False))
        # ... but sees nothing of this team's, and cannot write into it.
        stolen: list[str] = []
        beta.declare_subscriber("camon/alpha/**", cb(lambda s: stolen.append(str(s.key_expr)), None,
                                                     indirect=False))
        seen_by_alpha = watch.q.qsize()
        time.sleep(1.5)
        beta2.put("camon/beta/hello", b"hi")
        for i in range(20):
            beta2.put(f"camon/alpha/agent/{i % 2}/act", b"\x00forged")
            beta2.put("camon/alpha/leader/claim", b"\x00forged")
        replies = list(beta2.get("camon/alpha/sim/episode", payload=b"{}", timeout=2.0))
        tokens = list(beta2.liveliness().get("camon/alpha/**", timeout=1.0))
        time.sleep(1.0)
        assert own == ["camon/beta/hello"]
        assert stolen == []
        assert watch.q.qsize() > seen_by_alpha  # the team's own traffic flowed meanwhile
        assert [r for r in replies if r.ok is not None] == []
        assert [t for t in tokens if t.ok is not None] == []
        final = watch.until(lambda s: s.done, timeout=240, group=procs)
    finally:
        beta.close()
        beta2.close()
        watch.close()
    assert final.metrics["progress"] > 0
    # The forged actions never reached the simulator.
    assert final.dropped.get("malformed", 0) == 0 and final.dropped.get("unknown_robot", 0) == 0, final.dropped
    for rid in range(2):
        assert procs.wait(f"agent{rid}", 30) == 0
    # Without credentials, with a wrong password, or over plain TCP: no session.
    for conf in (_client(secure, None, tls), _client(secure, "alpha", tls, password="wrong"),
                 _client(secure, "alpha", f"tcp/127.0.0.1:{port}")):
        with pytest.raises(ConfigError, match="cannot open a Zenoh session"):
            open_session(conf).close()


def _kill_the_simulator_at_round_10(procs, endpoint, team: str, agents: int, agent_args=()) -> float:
    """A team stepping through a router, then the simulator SIGKILLed; returns when."""
    start_router(procs, endpoint)
    watch = ScoreWatch([endpoint], team)
    try:
        start_sim(procs, endpoint, team, agents=agents, max_steps=300)
        for rid in range(agents):
            start_agent(procs, rid, endpoint, team, args=list(agent_args))
        watch.until(lambda s: s.round >= 10, timeout=120, group=procs)
    finally:
        watch.close()
    procs.signal("sim", signal.SIGKILL)
    return time.monotonic()


@pytest.mark.slow
def test_a_robot_gives_up_with_a_clear_error_when_the_simulator_is_gone_for_good(procs, endpoint, tmp_path):
    t0 = _kill_the_simulator_at_round_10(procs, endpoint, "orphan", 1, ["--obs-timeout", "3"])
    rc = procs.wait("agent0", 60)
    waited = time.monotonic() - t0
    assert rc == 1 and 2.5 < waited < 30, (rc, waited)
    log = (tmp_path / "logs" / "agent0.log").read_text()
    assert "no observation for 3 s" in log and "giving up" in log


@pytest.mark.slow
def test_robots_see_the_simulator_go_and_exit_within_seconds(procs, endpoint, tmp_path):
    # The default observation timeout (120 s): the simulator's token going is what they notice.
    t0 = _kill_the_simulator_at_round_10(procs, endpoint, "simgone", 2)
    rcs = [procs.wait(f"agent{rid}", 60) for rid in range(2)]
    waited = time.monotonic() - t0
    assert rcs == [1, 1] and waited < 15, (rcs, waited)
    for rid in range(2):
        log = (tmp_path / "logs" / f"agent{rid}.log").read_text()
        assert "the simulator's liveliness token is gone" in log, log[-2000:]
