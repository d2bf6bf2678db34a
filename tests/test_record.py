"""The flight recorder on real processes over Zenoh on 127.0.0.1:

- a 3-robot `camon run --record --dashboard` with a killed leader: the live
  page in Chromium shows the kill and the recovery; the MCAP file reads
  back with the `mcap` library, a schema on every channel; its counts by
  kind equal the result JSON's and those of an independent Zenoh subscriber
  of this test's own; `camon replay --summary --against` agrees with the
  result (leader timeline included); and the replayed dashboard, in
  Chromium, shows what the live page must show, and seeks back;
- a team SIGKILLed mid-episode (simulator and robots) leaves the recorder to
  close a complete, readable file by itself.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from collections import Counter

import httpx
import pytest
from mcap.reader import make_reader

from camon.bus.zconf import free_port, make_config, open_session
from camon.protocol import Score, decode, wire_kind
from camon.tools.recording import read
from tests.test_dashboard import browser, check_pages, open_page, read_page, watch_live_page

CAMON = os.path.join(os.path.dirname(sys.executable), "camon")


class Listener:
    """An independent subscriber: a plain Zenoh session of this test's own,
    counting every put under camon/<team>/** by kind."""

    def __init__(self, endpoint: str, team: str):
        self.counts: Counter = Counter()
        self.lock = threading.Lock()
        self.stop = threading.Event()
        self.ready = threading.Event()
        self.thread = threading.Thread(target=self._run, args=(endpoint, team), daemon=True)
        self.thread.start()

    def _run(self, endpoint: str, team: str) -> None:
        def on_sample(s) -> None:
            with self.lock:
                self.counts[wire_kind(str(s.key_expr))] += 1

        with open_session(make_config("client", connect=[endpoint]), wait_s=120, stop=self.stop) as session:
            sub = session.declare_subscriber(f"camon/{team}/**", on_sample)
            self.ready.set()
            self.stop.wait()
            sub.undeclare()

    def close(self) -> Counter:
        self.stop.set()
        self.thread.join(timeout=30)
        with self.lock:
            return Counter(self.counts)


def _without_frames(counts: dict) -> dict:
    return {k: n for k, n in counts.items() if k != "frame"}


@pytest.mark.slow
def test_a_recorded_episode_with_a_killed_leader_reads_back_and_replays(tmp_path):
    endpoint, team = f"tcp/127.0.0.1:{free_port()}", f"rec{os.getpid()}"
    mcap_path, out = tmp_path / "ep.mcap", tmp_path / "r.json"
    # Seed 2: the lead held by robot 0 at the kill, and a recovery after it (seed 4, before robots shared their
    # maps, now never asks again after round 60 until round 251 and recovers nothing).
    cmd = [CAMON, "run", "--agents", "3", "--seed", "2", "--goals", "5", "--max-steps", "400", "--team", team,
           "--chaos", "kill-leader@60", "--record", str(mcap_path), "--endpoint", endpoint, "--quiet",
           "--out", str(out), "--log-dir", str(tmp_path / "logs")]
    dash_port = free_port()
    cmd += ["--dashboard", str(dash_port), "--dashboard-linger", "6"]
    run = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, start_new_session=True)
    listener = Listener(endpoint, team)
    try:
        live = watch_live_page(run, dash_port)
        stdout, _ = run.communicate(timeout=120)
    finally:
        if run.poll() is None:
            os.killpg(run.pid, signal.SIGINT)
            run.wait(timeout=30)
        heard = listener.close()
    assert run.returncode == 0, stdout[-3000:]
    assert listener.ready.is_set()
    res = json.loads(out.read_text())
    (chaos,) = res["chaos"]
    assert chaos["action"] == "kill-leader"
    check_pages(live, res)  # the live page, in Chromium, through the kill

    # The mcap library's own indexed reader: a complete file, a schema on every channel.
    with open(mcap_path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None
        assert all(c.schema_id != 0 and summary.schemas[c.schema_id].encoding == "jsonschema"
                   for c in summary.channels.values())
        by_kind: Counter = Counter()
        for _schema, channel, _message in reader.iter_messages():
            if channel.metadata.get("camon") == "sample":
                by_kind[channel.metadata["kind"]] += 1
    wire = res["comm"]["wire"]["messages"]
    # Frames come on the wall clock: each listener heard them over its own span.
    assert _without_frames(by_kind) == _without_frames(wire) == _without_frames(heard), (by_kind, wire, heard)
    assert by_kind["claim"] >= 2 and by_kind["obs"] > 100

    # The summary agrees with the result on every field they share.
    check = subprocess.run([CAMON, "replay", str(mcap_path), "--summary", "--json", "--against", str(out)],
                           capture_output=True, text=True, timeout=120)
    assert check.returncode == 0, check.stderr[-3000:]
    s = json.loads(check.stdout)
    assert s["leaders"] == [{k: v for k, v in c.items() if k != "t"} for c in res["leaders"]]
    assert len(s["leaders"]) >= 2 and s["complete"]
    assert any(e.present is False and e.key.endswith(f"alive/agent/{chaos['target']}")
               for e in read(str(mcap_path)).events)  # the kill, as its token going

    # The dashboard from the recording, in Chromium, shows what the live one must.
    b = browser()
    port = free_port()
    replay = subprocess.Popen([CAMON, "replay", str(mcap_path), "--port", str(port), "--speed", "2"],
                              stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, start_new_session=True)
    seen: list[dict] = []
    try:
        open_page(b, f"http://127.0.0.1:{port}/", 60)
        deadline = time.monotonic() + 180
        while time.monotonic() < deadline:
            p = read_page(b)
            seen.append(p)
            if httpx.get(f"http://127.0.0.1:{port}/api/state", timeout=10).json()["replay"]["done"]:
                time.sleep(1.0)  # the page's next poll
                seen.append(read_page(b))
                break
            time.sleep(0.5)
        check_pages(seen, res)
        # Seek back to before the kill, paused: the leader of round 29 leads again, and the killed robot is alive.
        first = [ld for ld in res["leaders"] if ld["round"] <= 29][-1]
        st = httpx.post(f"http://127.0.0.1:{port}/api/replay?round=30&action=pause", timeout=30).json()
        assert st["round"] == 29 and not st["playing"], st
        time.sleep(1.5)
        back = read_page(b)
        assert (back["epoch"], back["holder"]) == (str(first["epoch"]), str(first["holder"])), back
        assert [str(chaos["target"]), "true"] in back["rows"], back["rows"]
        assert httpx.post(f"http://127.0.0.1:{port}/api/replay?action=jump", timeout=10).status_code == 400
    finally:
        b.quit()
        os.killpg(replay.pid, signal.SIGINT)
        replay.wait(timeout=30)


@pytest.mark.slow
def test_a_team_killed_mid_episode_leaves_a_complete_recording(procs, endpoint, tmp_path):
    from camon.bus import ZenohBus
    from camon.bus.simclient import SimClient, next_score
    from camon.protocol import TeamKeys

    team, path = "killed", tmp_path / "k.mcap"
    procs.spawn("sim", [sys.executable, "-m", "sim_server.cli", "--listen", endpoint, "--team", team])
    recorder = procs.spawn("recorder", [sys.executable, "-m", "camon.tools.recorder", "--connect", endpoint,
                                        "--team", team, "--out", str(path), "--linger", "1"])
    for i in range(2):
        procs.spawn(f"agent{i}", [sys.executable, "-m", "agent_process.main", "--id", str(i), "--connect", endpoint,
                                  "--team", team, "--policy", "scripted"])

    async def until_round(n: int) -> int:
        import asyncio

        with open_session(make_config("client", connect=[endpoint]), wait_s=60) as session:
            bus = ZenohBus(session, f"camon/{team}")
            try:
                sim = SimClient(bus)
                await sim.wait_for_sim(60)
                while not await bus.alive("alive/recorder"):
                    await asyncio.sleep(0.1)
                while len(await bus.alive(TeamKeys.ALIVE_AGENTS)) < 2:
                    await asyncio.sleep(0.1)
                scores = bus.subscribe(TeamKeys.SCORE, "score")
                info = await sim.reset(3, 2, 3, 10_000)
                last = -1
                while last < n:
                    s = await next_score(scores, info.episode, 5.0)
                    assert s is not None, "no score within 5 s"
                    last = s.round
                return last
            finally:
                bus.close()

    import asyncio

    seen = asyncio.run(until_round(40))
    for name in ("sim", "agent0", "agent1"):
        procs.signal(name, signal.SIGKILL)
    t0 = time.monotonic()
    assert recorder.wait(timeout=30) == 0  # by itself: its simulator and router are gone
    assert time.monotonic() - t0 < 15
    with open(path, "rb") as f:  # closed: indexed, with its summary
        summary = make_reader(f).get_summary()
        assert summary is not None and summary.statistics.message_count > 0
    rec = read(str(path))
    assert rec.complete
    rounds = [decode(e.payload, Score).round for e in rec.events if e.kind == "score"]
    # Everything up to the kill, but for the last round's score, which the
    # dying router may have sent to the test's subscriber and not yet to it.
    assert max(rounds) >= seen - 1


@pytest.mark.slow
def test_eval_keeps_the_recording_of_an_episode_that_missed_a_goal(tmp_path):
    r = subprocess.run([CAMON, "eval", "--organizations", "camon", "--agents", "2", "--seeds", "5", "--no-greedy",
                        "--max-steps", "25", "--record", "--out", str(tmp_path)],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-3000:]
    res = tmp_path / "episodes" / "camon-2r-seed5.json"
    assert json.loads(res.read_text())["metrics"]["success"] == 0.0  # 25 steps find nothing like everything
    path = tmp_path / "recordings" / "camon-2r-seed5.mcap"
    check = subprocess.run([CAMON, "replay", str(path), "--summary", "--against", str(res)],
                           capture_output=True, text=True, timeout=120)
    assert check.returncode == 0, check.stderr[-3000:]
    assert "agrees with" in check.stderr


def test_bad_record_and_replay_arguments_exit_2(tmp_path):
    junk = tmp_path / "junk.mcap"
    junk.write_text("not an mcap file")
    for args, says in ((["run", "--record", "/nonexistent/x.mcap"], "no folder /nonexistent"),
                       (["run", "--endpoint", "bogus"], "invalid Zenoh endpoint"),
                       (["run", "--in-process", "--record", str(tmp_path / "x.mcap")], "no --record"),
                       (["record", "--out", "/nonexistent/x.mcap"], "no folder"),
                       (["record", "--out", str(tmp_path / "x.mcap"), "--nice", "30"], "--nice 0..19"),
                       (["replay", str(tmp_path / "missing.mcap")], "No such file"),
                       (["replay", str(junk)], "not a camon recording"),
                       (["replay", str(junk), "--json"], "go with --summary"),
                       (["replay", str(junk), "--speed", "0"], "--speed must be")):
        r = subprocess.run([CAMON, *args], capture_output=True, text=True, timeout=60)
        assert r.returncode == 2 and says in r.stderr, (args, r.returncode, r.stderr)
