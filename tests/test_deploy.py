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

from camon.tools.procgroup import python_cmd
from tests.helpers.team import ScoreWatch, start_agent, start_router, start_sim


def test_router_arguments():
    for args, why in ((["router"], "give --listen"), (["router", "--listen", "nonsense"], "invalid Zenoh endpoint"),
                      (["router", "--listen", "tcp/127.0.0.1:1", "--lease-ms", "5"], "at least 200"),
                      (["router", "--config", "/nonexistent.json5"], "cannot load Zenoh config")):
        r = subprocess.run([sys.executable, "-m", "camon.tools.cli", *args], capture_output=True, text=True, timeout=60)
        assert r.returncode == 2, (args, r.stderr)
        assert why in r.stderr, (args, r.stderr)


def test_deploy_configs_load():
    from camon.bus.zconf import make_config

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


def _client(secure: Path, identity: str | None, endpoint: str, password: str | None = None):
    """A session config as `identity` (alpha-robot-1, beta-operator, ...) would have it (None: TLS, no user)."""
    from camon.bus.zconf import make_config

    if identity is None:
        conf = make_config("client", connect=[endpoint])
    else:
        conf = make_config("client", connect=[endpoint], config_file=str(secure / f"{identity}.json5"))
        if password is not None:
            conf.insert_json5("transport/auth/usrpwd/password", json.dumps(password))
    conf.insert_json5("transport/link/tls/root_ca_certificate", json.dumps(str(secure / "certs" / "ca.pem")))
    return conf


def test_make_acl_writes_what_is_committed(tmp_path):
    """deploy/secure's files are make-acl.py's output, so the two never drift apart."""
    script = REPO / "deploy" / "secure" / "make-acl.py"
    r = subprocess.run([sys.executable, str(script), "alpha:3", "beta:1", "--passwords", "example", "--out",
                        str(tmp_path)], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    for f in sorted(tmp_path.iterdir()):
        assert f.read_text() == (REPO / "deploy" / "secure" / f.name).read_text(), f.name
    bad = subprocess.run([sys.executable, str(script), "alpha", "--out", str(tmp_path)], capture_output=True,
                         text=True, timeout=60)
    assert bad.returncode == 2 and "use TEAM:AGENTS" in bad.stderr


def _robot0_forgeries(episode: int):
    """A claim, an ask, an observation and an action in robot 0's name, well formed."""
    from camon.protocol import (
        Action,
        AskRequest,
        Claim,
        Observation,
        Option,
        Proposal,
        RobotRecord,
        Status,
        encode,
        epoch_for,
    )

    claim = encode(Claim(holder=0, epoch=epoch_for(0, 10**6, 2)))
    ask = encode(AskRequest(asker=0, epoch_seen=0, proposal=Proposal(locks=[], action=0),
                         status=Status(robot=0, record=RobotRecord(id=0)), options=[Option(room=0, type="unknown")]))
    obs = encode(Observation(episode=episode, robot=0, step=10**9, x=0.0, y=0.0, yaw=0.0, width=1, height=1,
                             rgb=bytes(3), depth=bytes(2), semantic=bytes(1), instance=bytes(2), codec="raw",
                             done=True))
    act = encode(Action(episode=episode, robot=0, step=1, action="found"))
    return claim, ask, obs, act


@pytest.mark.slow
def test_secure_episode_over_tls_with_a_user_per_robot_and_access_control(procs, secure):
    import zenoh

    from camon.bus.zconf import ConfigError, free_port, open_session
    from camon.protocol import EpisodeInfo, EpisodeRequest, decode, encode

    port = free_port()
    tls = f"tls/127.0.0.1:{port}"
    cwd = str(secure)
    root = "camon/alpha"
    start_router(procs, tls, config="router.json5", cwd=cwd)
    # (seed 0: robot 1 asks and the lead moves twice in 150 steps; 4 of 5 goals found)
    start_sim(procs, tls, "alpha", seed=0, agents=2, goals=5, max_steps=150, config="alpha-sim.json5", cwd=cwd)
    for rid in range(2):
        start_agent(procs, rid, tls, "alpha", config=f"alpha-robot-{rid}.json5", cwd=cwd)
    watch = ScoreWatch([tls], "alpha", conf=_client(secure, "alpha-dashboard", tls))
    beta = open_session(_client(secure, "beta-operator", tls), wait_s=20)
    beta2 = open_session(_client(secure, "beta-robot-0", tls), wait_s=20)
    seen_by = open_session(_client(secure, "alpha-dashboard", tls), wait_s=20)
    robot1 = open_session(_client(secure, "alpha-robot-1", tls), wait_s=20)
    cb = zenoh.handlers.Callback
    reset = encode(EpisodeRequest(op="reset", seed=999, agents=1, goals=1, max_steps=5))
    try:
        first = watch.until(lambda s: s.round >= 5, timeout=120, group=procs)
        # Another team's session is connected and works on its own keys ...
        own: list[str] = []
        beta.declare_subscriber("camon/beta/**", cb(lambda s: own.append(str(s.key_expr)), None, indirect=False))
        # ... but sees nothing of this team's, and cannot write into it.
        stolen: list[str] = []
        beta.declare_subscriber(f"{root}/**", cb(lambda s: stolen.append(str(s.key_expr)), None, indirect=False))
        seen: list[tuple[str, bytes]] = []
        seen_by.declare_subscriber(f"{root}/**", cb(lambda s: seen.append((str(s.key_expr), s.payload.to_bytes())),
                                                    None, indirect=False))
        seen_by_alpha = watch.q.qsize()
        time.sleep(1.5)
        beta2.put("camon/beta/telemetry/0", b"hi")
        for i in range(20):
            beta2.put(f"{root}/agent/{i % 2}/act", b"\x00forged")
            beta2.put(f"{root}/leader/claim/0", b"\x00forged")
        replies = list(beta2.get(f"{root}/sim/episode", payload=b"{}", timeout=2.0))
        tokens = list(beta2.liveliness().get(f"{root}/**", timeout=1.0))
        # Robot 1's credentials: its own keys work ...
        robot1.put(f"{root}/leader/claim/1", b"\x00probe")
        mine = [r for r in robot1.get(f"{root}/agent/1/observe",
                                      payload=encode(EpisodeRequest(op="observe", robot=1)), timeout=5.0)]
        # ... robot 0's do not: no claim, ask, observation or action in its name, no reset.
        claim, ask, obs, act = _robot0_forgeries(first.episode)
        robot1.put(f"{root}/leader/claim/0", claim)
        robot1.put(f"{root}/agent/0/obs", obs)
        robot1.put(f"{root}/agent/0/act", act)
        asked = list(robot1.get(f"{root}/leader/ask/0", payload=ask, timeout=2.0))
        observed = list(robot1.get(f"{root}/agent/0/observe",
                                   payload=encode(EpisodeRequest(op="observe", robot=0)), timeout=2.0))
        robot_reset = list(robot1.get(f"{root}/sim/reset", payload=reset, timeout=2.0))
        time.sleep(1.0)
        assert own == ["camon/beta/telemetry/0"]
        assert stolen == []
        assert watch.q.qsize() > seen_by_alpha  # the team's own traffic flowed meanwhile
        assert [r for r in replies if r.ok is not None] == []
        assert [t for t in tokens if t.ok is not None] == []
        assert (f"{root}/leader/claim/1", b"\x00probe") in seen
        assert [r for r in mine if r.ok is not None], "robot 1 could not observe as itself"
        assert not [k for k, data in seen if data in (claim, obs, act)], "a forgery in robot 0's name got through"
        assert asked == [] and observed == [] and robot_reset == []
        final = watch.until(lambda s: s.done, timeout=240, group=procs)
        assert final.episode == first.episode  # nobody but the operator resets
        time.sleep(1.0)  # the robots' last telemetry
        # The team itself lost nothing to the policy: its asks were served, by a leader that moved.
        from camon.protocol import Telemetry

        last = {}
        for k, data in seen:
            if k.startswith(f"{root}/telemetry/"):
                t = decode(data, Telemetry)
                last[t.robot] = t
        assert sorted(last) == [0, 1]
        assert sum(t.asks for t in last.values()) > 0
        assert all(not t.fallbacks for t in last.values()), {r: t.fallbacks for r, t in last.items()}
        assert max(t.epoch for t in last.values()) > 2, "the lead never moved"
        # The operator's identity may.
        with open_session(_client(secure, "alpha-operator", tls), wait_s=20) as operator:
            (r,) = list(operator.get(f"{root}/sim/reset", payload=reset, timeout=30.0))
            assert r.ok is not None and decode(r.ok.payload.to_bytes(), EpisodeInfo).episode == first.episode + 1
    finally:
        for s in (beta, beta2, seen_by, robot1):
            s.close()
        watch.close()
    assert final.metrics["progress"] > 0
    # The forged actions never reached the simulator.
    assert final.dropped.get("malformed", 0) == 0 and final.dropped.get("unknown_robot", 0) == 0, final.dropped
    for rid in range(2):
        assert procs.wait(f"agent{rid}", 30) == 0
    # Without credentials, with a wrong password, or over plain TCP: no session.
    for conf in (_client(secure, None, tls), _client(secure, "alpha-robot-0", tls, password="wrong"),
                 _client(secure, "alpha-robot-0", f"tcp/127.0.0.1:{port}")):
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


@pytest.mark.slow
def test_hand_started_robots_exit_within_seconds_when_the_simulator_that_routes_them_is_killed(procs, endpoint,
                                                                                                 tmp_path):
    """`camon-sim` as the router (its default), `camon-agent` started by hand
    and connected to it: the simulator's SIGKILL takes the router and every
    token with it, so only the router check can tell. Before it, the robots
    waited out the observation timeout (120 s)."""
    procs.spawn("sim", python_cmd("sim_server.cli", "--listen", endpoint, "--team", "routed", "--seed", "4",
                                  "--agents", "2", "--goals", "3", "--max-steps", "300", "--frame-hz", "0"))
    for rid in range(2):
        start_agent(procs, rid, endpoint, "routed")
    watch = ScoreWatch([endpoint], "routed")
    try:
        watch.until(lambda s: s.round >= 10, timeout=120, group=procs)
    finally:
        watch.close()
    procs.signal("sim", signal.SIGKILL)
    t0 = time.monotonic()
    rcs = [procs.wait(f"agent{rid}", 60) for rid in range(2)]
    waited = time.monotonic() - t0
    assert rcs == [1, 1] and waited < 5.0, (rcs, waited)
    for rid in range(2):
        log = (tmp_path / "logs" / f"agent{rid}.log").read_text()
        assert "the simulator was this robot's router" in log and "giving up" in log, log[-2000:]
    print(f"both robots exited {waited:.1f} s after the simulator's SIGKILL")


@pytest.mark.slow
def test_a_robot_whose_internal_task_dies_exits_with_the_traceback(procs, endpoint, tmp_path):
    """An internal task of robot 1 dies at step 20: robot 1 exits 1 with the
    traceback instead of staying half alive; robot 0 finishes."""
    start_router(procs, endpoint)
    watch = ScoreWatch([endpoint], "dies")
    try:
        start_sim(procs, endpoint, "dies", agents=2, max_steps=150)
        start_agent(procs, 0, endpoint, "dies")
        start_agent(procs, 1, endpoint, "dies", env={"CAMON_FAULT": "task:1@20"})
        assert procs.wait("agent1", 120) == 1
        final = watch.until(lambda s: s.done, timeout=240, group=procs)
    finally:
        watch.close()
    assert procs.wait("agent0", 30) == 0
    assert final.robots[1].steps < final.robots[0].steps
    log = (tmp_path / "logs" / "agent1.log").read_text()
    assert "internal task injected-fault died" in log and "Traceback" in log and "InjectedFault" in log, log[-2000:]
    assert "giving up" in log
