"""The kept episode worker of `camon eval --in-process --jobs N`: a real child
process that runs one episode after another and gives the same episodes as
a child for each (`isolated`), starts again after a failure, stops on a
signal and leaves no process behind."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from dataclasses import asdict

import pytest

from camon.tools.compare import differences, exact_episode_of
from camon.tools.evaluate import EvalConfig, run_eval
from camon.tools.executor import Worker, Workers, isolated
from camon.tools.launcher import RunConfig, RunError


def _config(seed: int, steps: int = 40, tmp_path=None) -> dict:
    return asdict(RunConfig(agents=2, seed=seed, goals=2, max_steps=steps, house="small",
                            log_dir=str(tmp_path / f"logs{seed}") if tmp_path else None))


@pytest.mark.slow
def test_a_kept_worker_runs_the_same_episodes_as_a_child_each(tmp_path):
    stop = threading.Event()
    with Workers() as workers:
        kept = [workers.run("team", _config(s, tmp_path=tmp_path), stop) for s in (3, 4, 3)]
        assert workers.started == 1  # one child ran all three
    fresh = [isolated("team", _config(s, tmp_path=tmp_path), stop) for s in (3, 4)]
    for k, f in zip(kept, fresh, strict=False):
        assert differences(exact_episode_of(k), exact_episode_of(f)) == []
    assert differences(exact_episode_of(kept[2]), exact_episode_of(kept[0])) == []  # nothing left from before
    assert kept[0]["metrics"]["steps"] > 0 and kept[0]["config"]["seed"] == 3


@pytest.mark.slow
def test_a_failed_episode_is_an_error_and_the_next_gets_a_new_worker(tmp_path):
    stop, w = threading.Event(), Worker()
    try:
        with pytest.raises(RunError, match="max-steps must be positive"):
            w.run("team", {**_config(1), "max_steps": -1}, stop)
        with pytest.raises(RunError, match="unexpected keyword"):
            w.run("team", {**_config(1), "no_such_field": 1}, stop)
        assert w.run("team", _config(1, 10, tmp_path), stop)["metrics"]["steps"] <= 10
        assert w.started == 3  # a worker that failed one is not trusted with the next
    finally:
        w.close()


@pytest.mark.slow
def test_a_stop_ends_the_episode_and_its_worker(tmp_path):
    stop, w = threading.Event(), Worker()
    # A medium house's four goals take a team of three well over the 4 s given.
    config = {**_config(1, 100000, tmp_path), "agents": 3, "house": "medium", "goals": 4}
    threading.Timer(4.0, stop.set).start()
    t0 = time.monotonic()
    try:
        with pytest.raises(RunError, match="interrupted"):
            w.run("team", config, stop)
        assert time.monotonic() - t0 < 30
        assert w._child is None  # closed: the next run starts another
    finally:
        w.close()


def test_an_idle_worker_exits_on_a_signal_and_at_the_end_of_its_input():
    for how in ("sigterm", "eof"):
        p = subprocess.Popen([sys.executable, "-m", "camon.tools.executor", "serve"], stdin=subprocess.PIPE,
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        try:
            p.stdin.write(json.dumps({"what": "team", "config": {"nope": 1}}) + "\n")
            p.stdin.flush()
            assert "error" in json.loads(p.stdout.readline())  # it serves: its imports are done
            if how == "sigterm":
                p.send_signal(signal.SIGTERM)
            else:
                p.stdin.close()
            assert p.wait(timeout=20) == (130 if how == "sigterm" else 0)
        finally:
            if p.poll() is None:
                p.kill()
                p.wait()


def test_a_request_that_is_not_json_is_a_reply_with_an_error():
    p = subprocess.run([sys.executable, "-m", "camon.tools.executor", "serve"], input="{not json\n",
                       capture_output=True, text=True, timeout=60)
    assert p.returncode == 0
    assert "JSONDecodeError" in json.loads(p.stdout.strip().splitlines()[-1])["error"]


@pytest.mark.slow
def test_eval_with_jobs_keeps_a_worker_a_job_and_gets_the_same_episodes(tmp_path, monkeypatch):
    kept, fresh = tmp_path / "kept", tmp_path / "fresh"
    starts = []
    start = Worker._start
    monkeypatch.setattr(Worker, "_start", lambda self: (starts.append(1), start(self)))
    for out, keep, workers in ((kept, True, 2), (fresh, False, 0)):
        starts.clear()
        cfg = EvalConfig(organizations=["camon"], agents=[2], seeds=[0, 1, 2, 3], out=str(out), goals=2,
                         max_steps=40, house="small", greedy=False, in_process=True, jobs=2, keep_processes=keep)
        assert run_eval(cfg, out=open(os.devnull, "w"))["missing"] == 0
        assert len(starts) == workers  # four episodes, two jobs: one worker each, or a child an episode
    for seed in (0, 1, 2, 3):
        name = f"camon-2r-seed{seed}.json"
        a, b = (json.loads((d / "episodes" / name).read_text()) for d in (kept, fresh))
        assert differences(exact_episode_of(a), exact_episode_of(b)) == []


@pytest.mark.slow
def test_a_kept_worker_runs_the_greedy_row_as_a_child_does():
    stop, config = threading.Event(), {"seed": 1, "agents": 2, "goals": 2, "max_steps": 40, "house": "small"}
    with Workers() as workers:
        kept = workers.run("greedy", config, stop)
    assert kept["metrics"] == isolated("greedy", config, stop)["metrics"]
