"""`camon run` end to end: real simulator and robot processes, the result
table and JSON, Ctrl-C, and no process left behind."""

import json
import os
import signal
import subprocess
import sys
import time

import pytest

BIN = os.path.dirname(sys.executable)
CAMON = os.path.join(BIN, "camon")


def processes_with(marker: str) -> list[int]:
    found = []
    for pid in os.listdir("/proc"):
        if not pid.isdigit() or int(pid) == os.getpid():
            continue
        try:
            with open(f"/proc/{pid}/cmdline", "rb") as f:
                cmd = f.read().replace(b"\0", b" ").decode(errors="replace")
        except OSError:
            continue
        if marker in cmd:
            found.append(int(pid))
    return found


def assert_all_gone(marker: str, within_s: float = 10.0) -> None:
    """Every process whose command line names `marker` exits within `within_s`."""
    deadline = time.monotonic() + within_s
    while processes_with(marker) and time.monotonic() < deadline:
        time.sleep(0.2)
    assert processes_with(marker) == []


@pytest.mark.slow
def test_camon_run_writes_a_result_and_leaves_nothing(tmp_path):
    team = f"runtest{os.getpid()}"
    out = tmp_path / "result.json"
    r = subprocess.run([CAMON, "run", "--agents", "3", "--seed", "5", "--max-steps", "150", "--team", team,
                        "--out", str(out), "--log-dir", str(tmp_path / "logs")],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-3000:]
    assert "progress" in r.stdout and "robot" in r.stdout
    assert f"logs: {tmp_path / 'logs'} " in r.stdout  # where to look, said after the table
    assert (tmp_path / "logs" / "conversation-0.jsonl").exists()
    res = json.loads(out.read_text())
    assert res["config"]["agents"] == 3 and res["config"]["seed"] == 5
    assert len(res["goals"]) == 4 and set(res["found"]) <= set(res["goals"])  # the default: 4 goals
    assert res["config"]["house"] == "medium"
    assert 0.0 <= res["metrics"]["progress"] <= 1.0
    assert res["metrics"]["progress"] == pytest.approx(len(res["found"]) / 4)
    assert [a["id"] for a in res["agents"]] == [0, 1, 2]
    assert all(0 < a["steps"] <= 150 for a in res["agents"])
    # Real work: the robots moved.
    assert sum(a["path_length"] for a in res["agents"]) > 1.0
    # Every step under one cause, said by the robot over Zenoh and counted by the simulator.
    for a in res["agents"]:
        assert sum(a["steps_by_cause"].values()) == a["steps"] and a["steps_by_cause"]["path"] > 0
        assert a["steps_by_cause"].get("collide_wall", 0) + a["steps_by_cause"].get("collide_teammate", 0) \
            == a["collisions"]
        assert "other" not in a["steps_by_cause"]  # the robots said why
    assert sum(res["steps_by_cause"].values()) == sum(a["steps"] for a in res["agents"])
    assert "where the steps went" in r.stdout
    # Every planner call's tokens: what each robot logged equals what its
    # telemetry told the launcher, and the team's figure is the robots' sum.
    from camon.planning.log import read_log
    from camon.planning.tokens import count_messages

    assert res["llm"]["calls"] > 0 and res["llm"]["by_kind"]["proposal"]["calls"] == res["llm"]["decisions"]
    for a in res["agents"]:
        entries = read_log(tmp_path / "logs" / f"conversation-{a['id']}.jsonl")
        assert a["llm"]["calls"] == len(entries)
        assert a["llm"]["prompt_tokens"] == sum(e["prompt_tokens"] for e in entries)
        assert a["llm"]["completion_tokens"] == sum(e["completion_tokens"] for e in entries)
        assert all(e["prompt_tokens"] == count_messages(e["messages"]) for e in entries)
    assert res["llm"]["tokens"] == sum(a["llm"]["tokens"] for a in res["agents"]) > 0
    assert "prompt tokens" in r.stdout and "per decision" in r.stdout
    assert processes_with(team) == []


@pytest.mark.slow
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_camon_run_stops_everything_on_a_signal(tmp_path, sig):
    team = f"sigtest{os.getpid()}{int(sig)}"
    logs = tmp_path / "logs"
    p = subprocess.Popen([CAMON, "run", "--agents", "2", "--max-steps", "100000", "--team", team, "--quiet",
                          "--log-dir", str(logs)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 60
        while len(processes_with(team)) < 4 and time.monotonic() < deadline:  # camon, sim, 2 robots
            time.sleep(0.2)
        # (Once, in CI, one of them was gone at start-up: its log says why.)
        assert len(processes_with(team)) >= 4, {f.name: f.read_text()[-2000:] for f in logs.glob("*.log")}
        time.sleep(2.0)
        p.send_signal(sig)
        rc = p.wait(timeout=30)
        assert rc != 0  # interrupted, not a result
        assert_all_gone(team)
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()


@pytest.mark.parametrize("argv,msg", [
    (["run", "--agents", "0"], "--agents"),
    (["run", "--seed", "-3"], "--seed"),
    (["run", "--team", "a/b"], "team"),
    (["run", "--clock", "fast"], "clock"),
    (["run", "--agents", "2", "--starts", "1,2,0"], "1 poses for 2 robots"),
    (["run", "--agents", "1", "--starts", "1,nan,0"], "not finite"),
    (["run", "--agents", "1", "--starts", "1,2"], "not x,y,yaw"),
    (["run", "--agents", "2", "--goto", "1,2;3"], "--goto"),
    (["bench", "sim", "--robots", "x"], "integers"),
    (["bench", "sim", "--rounds", "2"], "rounds"),
    (["nothing"], "invalid choice"),
])
def test_bad_arguments_say_what_is_wrong(argv, msg):
    r = subprocess.run([CAMON, *argv], capture_output=True, text=True, timeout=60)
    assert r.returncode == 2
    assert msg in r.stderr and "Traceback" not in r.stderr


def test_agent_bad_arguments():
    agent = os.path.join(BIN, "camon-agent")
    for argv in (["--id", "-1"], ["--id", "1", "--connect", "nonsense"], ["--id", "x"], ["--id", "1", "--goto", "1"]):
        r = subprocess.run([agent, *argv], capture_output=True, text=True, timeout=60)
        assert r.returncode == 2, (argv, r.stderr)
        assert "Traceback" not in r.stderr


@pytest.mark.slow
def test_robots_describe_rooms_with_a_vision_model_over_http(tmp_path):
    """`--describer openai`: each robot sends the last frame of a room's
    panorama to a real chat-completions server on 127.0.0.1, and what the
    model wrote is what the planners read."""
    from tests.helpers.chat_server import ChatServer

    note = "A tiled room seen by the vision model."
    with ChatServer(text=note) as server:
        r = subprocess.run([CAMON, "run", "--agents", "2", "--seed", "1", "--max-steps", "60", "--team",
                            f"desc{os.getpid()}", "--describer", "openai", "--llm-base-url", server.base_url,
                            "--llm-model", "vision-test", "--quiet", "--log-dir", str(tmp_path / "logs")],
                           capture_output=True, text=True, timeout=300)
        requests = list(server.requests)
    assert r.returncode == 0, r.stderr[-3000:]
    described = [q for q in requests if q.get("response_format", {}).get("json_schema", {}).get("name")
                 == "room_description"]
    assert described, f"no description request among {len(requests)}"
    for q in described:
        assert q["model"] == "vision-test"
        parts = q["messages"][0]["content"]
        assert any(p.get("type") == "image_url" and p["image_url"]["url"].startswith("data:image/jpeg;base64,")
                   for p in parts)
    logs = "".join((tmp_path / "logs" / f"conversation-{i}.jsonl").read_text() for i in range(2))
    assert note in logs  # the model's description reached the prompts


@pytest.mark.slow
def test_a_find_reaches_every_robot_within_one_round(tmp_path):
    # Real processes over Zenoh: the finder tells the team on its finding key
    # in its turn, so every teammate knows before its next one.
    team = f"findtest{os.getpid()}"
    out = tmp_path / "result.json"
    r = subprocess.run([CAMON, "run", "--agents", "3", "--seed", "5", "--max-steps", "200", "--house", "small",
                        "--goals", "3", "--team", team, "--out", str(out), "--log-dir", str(tmp_path / "logs"),
                        "--quiet"], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-3000:]
    res = json.loads(out.read_text())
    rounds = {g: [a["found_rounds"].get(g) for a in res["agents"]] for g in res["found"]}
    # The find that completes the task ends the episode before anyone acts
    # again, its finder included: nobody is told of that one.
    untold = [g for g, r in rounds.items() if r == [None] * len(r)]
    assert len(untold) <= (1 if res["metrics"]["success"] == 1.0 else 0), rounds
    told = {g: r for g, r in rounds.items() if g not in untold}
    assert told, f"seed 5 finds something before the end: {rounds}"
    for goal, r in told.items():
        assert None not in r and max(r) - min(r) <= 1, (goal, r)
    # One put per find or sighting, counted with the team's messages.
    assert res["comm"]["findings"] >= len(res["found"])
    assert res["comm"]["by_kind"]["finding"] == res["comm"]["findings"]
