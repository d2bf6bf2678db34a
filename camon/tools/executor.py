"""The one place an episode runs in a child process of its own where
isolation is the point: `camon eval --jobs N` runs in-process episodes and
greedy rows N at a time, and only processes use N cores. Everything else
(`camon run --in-process`, `camon solo`, one job of `camon eval`) calls the
same functions in its own process.

`python -m camon.tools.executor team|greedy JSON` runs one and prints its
result JSON on its last line; `isolated` starts that child and reads it."""

from __future__ import annotations

import json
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
    import json
    import subprocess

    child = subprocess.Popen(argv, stdout=subprocess.PIPE, text=True)
    asked_at = None
    try:
        while True:
            try:  # reading all along: a result larger than the pipe's buffer must not block the child
                stdout, _ = child.communicate(timeout=0.2)
                break
            except subprocess.TimeoutExpired:
                if stop.is_set() and asked_at is None:
                    child.terminate()  # it ends its episode and exits 130
                    asked_at = time.monotonic()
                elif asked_at is not None and time.monotonic() - asked_at > 10.0:
                    child.kill()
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


def _main(argv: list[str]) -> int:
    from camon.bus.process import stop_on_signals

    if len(argv) < 2 or argv[0] not in ("team", "greedy"):
        print("usage: python -m camon.tools.executor team|greedy CONFIG_JSON [--progress]", file=sys.stderr)
        return 2
    what, progress = argv[0], "--progress" in argv[2:]
    try:
        config = json.loads(argv[1])
        if what == "team":
            cfg = RunConfig(**config)
    except (TypeError, ValueError) as e:
        print(f"camon.tools.executor {what}: a bad config: {e}", file=sys.stderr)
        return 2
    stop = stop_on_signals()
    try:
        if what == "team":
            from camon.tools.local_team import run_team

            result = run_team(cfg, progress=progress, stop=stop)
        else:
            from camon.tools.solo import greedy_row

            result = greedy_row(**config)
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
