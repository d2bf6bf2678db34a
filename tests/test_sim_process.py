"""camon-sim as a real OS process, driven over Zenoh on 127.0.0.1 by separate
client processes."""

import json
import os
import signal
import subprocess
import sys

import pytest

from tests.conftest import ROOT, logs_of

pytestmark = pytest.mark.slow
BIN = os.path.dirname(sys.executable)


def start_sim(procs, endpoint, team, *extra):
    return procs.spawn("sim", [os.path.join(BIN, "camon-sim"), "--listen", endpoint, "--team", team,
                               "--log-level", "info", *extra])


def helper(name, *args, timeout=240):
    r = subprocess.run([sys.executable, os.path.join(ROOT, "tests", "helpers", name), *args], cwd=ROOT,
                       capture_output=True, text=True, timeout=timeout)
    try:
        report = json.loads(r.stdout.strip().splitlines()[-1])
    except (IndexError, json.JSONDecodeError):
        report = None
    return r, report


@pytest.mark.parametrize("clock", ["lockstep", "lockstep-turns", "realtime"])
def test_three_robots_200_steps(procs, endpoint, tmp_path, clock):
    team = f"t{clock.replace('-', '')}"
    turns = ["--turns"] if clock.endswith("turns") else []
    clock = clock.split("-")[0]
    start_sim(procs, endpoint, team, "--clock", clock)
    r, report = helper("drive_robots.py", "--connect", endpoint, "--team", team, "--robots", "3",
                       "--steps", "200", "--clock", clock, *turns)
    assert r.returncode == 0 and report is not None, f"{r.stdout[-3000:]}\n{r.stderr[-3000:]}\n{logs_of(tmp_path)}"
    assert report["errors"] == []
    assert report["steps"] == {"0": 200, "1": 200, "2": 200}
    assert all(report["done"])  # the budget of 200 ends the episode
    assert procs.alive("sim")


def test_garbage_is_dropped_and_counted_and_the_server_keeps_serving(procs, endpoint, tmp_path):
    team = "tgarbage"
    start_sim(procs, endpoint, team)
    r, report = helper("send_garbage.py", "--connect", endpoint, "--team", team, "--steps", "10")
    assert r.returncode == 0 and report is not None, f"{r.stdout[-3000:]}\n{r.stderr[-3000:]}\n{logs_of(tmp_path)}"
    assert report["steps"] == 10 and report["robot_steps"] == 10
    assert len(report["query_errors"]) == 5 and report["empty_query_is_error"]
    d = report["dropped"]
    assert d.get("malformed", 0) >= 10 + 3  # raw junk on act/0 and the bad action names
    assert d.get("stale_episode", 0) >= 10
    assert d.get("out_of_order", 0) >= 10
    assert d.get("unknown_robot", 0) >= 10
    assert procs.alive("sim")
    # And it still serves a full client afterwards.
    r, report = helper("drive_robots.py", "--connect", endpoint, "--team", team, "--robots", "3", "--steps", "20")
    assert r.returncode == 0 and report["errors"] == [], r.stdout[-2000:]
    assert "dropped (malformed" in logs_of(tmp_path)


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_clean_shutdown_on_signals(procs, endpoint, tmp_path, sig):
    p = start_sim(procs, endpoint, "tsig")
    r, report = helper("drive_robots.py", "--connect", endpoint, "--team", "tsig", "--robots", "1", "--steps", "3")
    assert r.returncode == 0, r.stdout
    p.send_signal(sig)
    assert p.wait(timeout=20) == 0
    assert "stopped" in logs_of(tmp_path)


def test_bad_arguments_exit_nonzero():
    sim = os.path.join(BIN, "camon-sim")
    for argv in (["--listen", "nonsense"], ["--clock", "sometimes"], ["--width", "3", "--seed", "1"],
                 ["--render-house", "/nonexistent-dir/x.png", "--seed", "1"], ["--render-house", "x.png"]):
        r = subprocess.run([sim, *argv], capture_output=True, text=True, timeout=60)
        assert r.returncode != 0, argv
        assert r.stderr.strip(), argv
        assert "Traceback" not in r.stderr, (argv, r.stderr)


def test_render_house_png(tmp_path):
    import cv2
    import numpy as np

    out = tmp_path / "house.png"
    r = subprocess.run([os.path.join(BIN, "camon-sim"), "--render-house", str(out), "--seed", "7"],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    img = cv2.imread(str(out))
    assert img is not None and img.shape[0] > 200 and img.shape[1] > 200
    # Many distinct colours: rooms, walls, doors, objects by category.
    colours = np.unique(img.reshape(-1, 3), axis=0)
    assert len(colours) > 20
