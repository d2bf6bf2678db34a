"""The one place an episode runs in a child process of its own where
isolation is the point: `camon eval --jobs N` runs in-process episodes and
greedy rows N at a time, and only processes use N cores. Everything else
(`camon run --in-process`, `camon solo`, one job of `camon eval`) calls the
same functions in its own process.

`python -m camon.tools.executor team|greedy JSON` runs one and prints its
result JSON on its last line; `isolated` starts that child and reads it.
`python -m camon.tools.executor serve` is a kept worker: one request a line
on its stdin, one reply a line on its stdout, so that `camon eval --jobs N`
pays the imports and the token counter's load once a worker, not once an
episode (`Workers`: one kept worker for each thread of a pool)."""

from __future__ import annotations

import gc
import json
import os
import queue
import signal
import subprocess
import sys
import threading
import time

from camon.tools.launcher import RunConfig, RunError


def isolated(what: str, config: dict, stop: threading.Event, progress: bool = False) -> dict:
    """`what` ("team": a `RunConfig`; "greedy": `run_solo`'s arguments) in a
    child process; its result."""
    argv = [sys.executable, "-m", "camon.tools.executor", what, json.dumps(config)]
    return child_result([*argv, *(["--progress"] if progress else [])], stop)


def child_result(argv: list[str], stop: threading.Event) -> dict:
    """Run a child that prints its result JSON on its last line of stdout;
    SIGTERM to it when `stop` is set (SIGKILL 10 s later). RunError when it
    fails or is stopped."""
    child = subprocess.Popen(argv, stdout=subprocess.PIPE, text=True)
    asked_at: float | None = None
    try:
        while True:
            try:  # reading all along: a result larger than the pipe's buffer must not block the child
                stdout, _ = child.communicate(timeout=0.2)
                break
            except subprocess.TimeoutExpired:
                asked_at = _stop_child(child, stop, asked_at)
    finally:
        if child.poll() is None:
            child.kill()
            child.wait()
    out = stdout.strip().splitlines()
    if stop.is_set():
        raise RunError("interrupted before the episode ended")
    if child.returncode != 0 or not out:
        raise RunError(f"the in-process episode failed (exit {child.returncode}): see the error above")
    try:
        return json.loads(out[-1])
    except json.JSONDecodeError as e:
        raise RunError(f"the in-process episode's last line is not its result JSON: {e}") from e


EPISODES_PER_WORKER = 40  # then a new one: whatever a long-lived process gathers is bounded
KILL_AFTER_S = 10.0


def _stop_child(child: subprocess.Popen, stop: threading.Event, asked_at: float | None) -> float | None:
    """Once `stop` is set, SIGTERM to the child (it ends its episode and
    exits 130), SIGKILL KILL_AFTER_S later; when it was asked, for the next call."""
    if stop.is_set() and asked_at is None:
        child.terminate()
        return time.monotonic()
    if asked_at is not None and time.monotonic() - asked_at > KILL_AFTER_S:
        child.kill()
    return asked_at


class Worker:
    """One kept child process (`python -m camon.tools.executor serve`), started
    when first asked and again after it failed, was stopped or has run
    EPISODES_PER_WORKER episodes. Not for several threads at once."""

    def __init__(self) -> None:
        self._child: subprocess.Popen | None = None
        self._lines: queue.Queue[str | None] = queue.Queue()
        self._episodes = 0
        self.started = 0  # children started, for the tests and the bench

    def run(self, what: str, config: dict, stop: threading.Event) -> dict:
        """`what` ("team" or "greedy", as `isolated`) on the kept child; its
        result. RunError when the episode fails or is stopped; the child is
        then not trusted with the next one."""
        if self._child is None or self._child.poll() is not None or self._episodes >= EPISODES_PER_WORKER:
            self.close()
            self._start()
        child = self._child
        assert child is not None and child.stdin is not None
        try:
            child.stdin.write(json.dumps({"what": what, "config": config}) + "\n")
            child.stdin.flush()
        except OSError as e:
            self.close()
            raise RunError(f"the episode worker is gone: {e}") from e
        line = self._reply(child, stop)
        if stop.is_set():
            self.close()
            raise RunError("interrupted before the episode ended")
        if line is None:
            code = child.wait()
            self.close()
            raise RunError(f"the episode worker ended (exit {code}) before its result: see the error above")
        try:
            reply = json.loads(line)
        except json.JSONDecodeError as e:
            self.close()
            raise RunError(f"the episode worker's reply is not JSON: {e}") from e
        if "error" in reply:
            self.close()
            raise RunError(f"the in-process episode failed: {reply['error']}")
        self._episodes += 1
        return reply["result"]

    def _start(self) -> None:
        argv = [sys.executable, "-m", "camon.tools.executor", "serve"]
        self._child = subprocess.Popen(argv, stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
        self._lines = queue.Queue()
        self._episodes = 0
        self.started += 1
        threading.Thread(target=_pump, args=(self._child.stdout, self._lines), daemon=True,
                         name="episode-worker-reader").start()

    def _reply(self, child: subprocess.Popen, stop: threading.Event) -> str | None:
        """The child's next line (None at its end), read all along so that a
        large result never blocks it; SIGTERM when `stop` is set, SIGKILL
        KILL_AFTER_S later."""
        asked_at: float | None = None
        while True:
            try:
                return self._lines.get(timeout=0.2)
            except queue.Empty:
                asked_at = _stop_child(child, stop, asked_at)

    def close(self) -> None:
        """End the child: its stdin closed is its cue to exit; SIGKILL when it
        has not within KILL_AFTER_S."""
        child, self._child = self._child, None
        if child is None:
            return
        try:
            if child.stdin is not None:
                child.stdin.close()
        except OSError:
            pass
        try:
            child.wait(timeout=KILL_AFTER_S)
        except subprocess.TimeoutExpired:
            child.kill()
            child.wait()


def _pump(stream, lines: queue.Queue) -> None:
    for line in stream:
        lines.put(line)
    lines.put(None)


class Workers:
    """A kept worker for each thread that asks (the threads of a pool), all
    ended by `close` or on leaving the `with` block."""

    def __init__(self) -> None:
        self._local = threading.local()
        self._all: list[Worker] = []
        self._lock = threading.Lock()

    def run(self, what: str, config: dict, stop: threading.Event) -> dict:
        worker = getattr(self._local, "worker", None)
        if worker is None:
            worker = self._local.worker = Worker()
            with self._lock:
                self._all.append(worker)
        return worker.run(what, config, stop)

    @property
    def started(self) -> int:
        with self._lock:
            return sum(w.started for w in self._all)

    def close(self) -> None:
        with self._lock:
            workers, self._all = self._all, []
        for w in workers:
            w.close()

    def __enter__(self) -> Workers:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _episode(what: str, config: dict, stop: threading.Event, progress: bool = False) -> dict:
    if what == "team":
        from camon.tools.local_team import run_team

        return run_team(RunConfig(**config), progress=progress, stop=stop)
    from camon.tools.solo import greedy_row

    return greedy_row(**config)


def _serve() -> int:
    """The kept worker's loop. Replies go to the stdout it was started with;
    whatever an episode prints goes to stderr. SIGINT or SIGTERM during an
    episode ends it (reply, then exit 130); between episodes, at once. The
    parent gone or done (stdin at its end): exit 0."""
    replies = os.fdopen(os.dup(1), "w")
    os.dup2(2, 1)
    sys.stdout = sys.stderr
    stop, busy = threading.Event(), [False]

    def handler(signum: int, frame: object) -> None:  # noqa: ARG001 - signal API
        stop.set()
        if not busy[0]:
            raise SystemExit(130)

    signal.signal(signal.SIGINT, handler)
    signal.signal(signal.SIGTERM, handler)
    for line in sys.stdin:
        busy[0] = True
        reply: dict[str, object]
        try:
            request = json.loads(line)
            reply = {"result": _episode(request["what"], request["config"], stop)}
        except (KeyError, TypeError, ValueError, RunError) as e:  # a bad request or a failed episode
            reply = {"error": f"{type(e).__name__}: {e}"}
        replies.write(json.dumps(reply) + "\n")
        replies.flush()
        # An episode leaves cycles holding its maps: collected now, a worker
        # stays at its first episode's size (a 6-robot episode left 65 MB more
        # each time without this, and none with it).
        reply = {}
        gc.collect()
        busy[0] = False
        if stop.is_set():
            return 130
    return 0


def _main(argv: list[str]) -> int:
    from camon.bus.process import stop_on_signals

    if argv[:1] == ["serve"]:
        return _serve()
    if len(argv) < 2 or argv[0] not in ("team", "greedy"):
        print("usage: python -m camon.tools.executor team|greedy CONFIG_JSON [--progress] | serve", file=sys.stderr)
        return 2
    what, progress = argv[0], "--progress" in argv[2:]
    try:
        config = json.loads(argv[1])
        if what == "team":
            RunConfig(**config)
    except (TypeError, ValueError) as e:
        print(f"camon.tools.executor {what}: a bad config: {e}", file=sys.stderr)
        return 2
    stop = stop_on_signals()
    try:
        result = _episode(what, config, stop, progress)
    except ValueError as e:
        print(f"camon: {e}", file=sys.stderr)
        return 2
    except RunError as e:
        print(f"camon: {e}", file=sys.stderr)
        return 130 if stop.is_set() else 1
    print(json.dumps(result))
    return 0


if __name__ == "__main__":
    sys.exit(_main(sys.argv[1:]))
