"""`camon eval`: organizations x team sizes x seeds, each episode a real
`camon run` (simulator and robot processes), plus the greedy frontier
explorer without communication as a baseline row.

Every episode's result goes to DIR/episodes/<name>.json as soon as it ends
(the same JSON as `camon run --out`), so an interrupted evaluation resumes
where it stopped: episodes with a result are not run again; failed ones are.
The table and the plots are computed from those files only. An episode's
logs go to DIR/logs/<name>/ and stay there only when it failed (or with
`keep_logs`), so a long evaluation leaves no trail of temp folders.
"""

from __future__ import annotations

import functools
import json
import os
import shutil
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import asdict
from pathlib import Path

from camon.tools.config import GREEDY, EvalConfig
from camon.tools.evaltable import (  # noqa: F401 - the table's functions are camon eval's too
    METRICS,
    aggregate,
    episode_name,
    load_result,
    markdown,
    write_atomic,
    write_table,
)
from camon.tools.executor import Workers


def _run_one(cfg: EvalConfig, row: str, n: int, seed: int, stop: threading.Event,
             workers: Workers | None = None) -> dict:
    from camon.tools.executor import isolated
    from camon.tools.launcher import run_episode, run_in_process
    from camon.tools.solo import greedy_row

    # A row is an organization, or the greedy explorer's row. Several jobs at
    # once need a process each to use the cores (a kept worker's, where the
    # caller keeps them); one job is a call.
    child = workers.run if workers is not None else isolated
    if row == GREEDY:
        if cfg.jobs > 1:
            return child("greedy", {"seed": seed, "agents": n, "goals": cfg.goals, "max_steps": cfg.max_steps,
                                    "house": cfg.house}, stop)
        return greedy_row(seed=seed, agents=n, goals=cfg.goals, max_steps=cfg.max_steps, house=cfg.house)
    run = _run_config(cfg, row, n, seed)
    if cfg.in_process:
        return child("team", asdict(run), stop) if cfg.jobs > 1 else run_in_process(run, progress=False, stop=stop)
    return run_episode(run, progress=False, stop=stop)


def _run_config(cfg: EvalConfig, org: str, n: int, seed: int, logs: str | None = None):
    from camon.tools.launcher import RunConfig

    # On a cluster the worker's own temp folder: DIR is on this machine.
    log_dir = None if cfg.cluster else str(log_dir_of(cfg, logs or episode_name(org, n, seed)))
    record = str(recording_of(cfg, episode_name(org, n, seed))) if cfg.record else None
    return RunConfig(agents=n, seed=seed, goals=cfg.goals, max_steps=cfg.max_steps, house=cfg.house,
                     organization=org, planner=cfg.planner, team=f"eval{os.getpid()}{org[:3]}{n}s{seed}",
                     timeout_s=cfg.timeout_s, log_dir=log_dir, record=record, **cfg.extra)


def recording_of(cfg: EvalConfig, name: str) -> Path:
    return Path(cfg.out) / "recordings" / f"{name}.mcap"


def log_dir_of(cfg: EvalConfig, name: str) -> Path:
    return Path(cfg.out) / "logs" / name


def _drop_logs(cfg: EvalConfig, name: str) -> None:
    if not cfg.keep_logs:
        shutil.rmtree(log_dir_of(cfg, name), ignore_errors=True)


def _sweep_logs(cfg: EvalConfig) -> None:
    """Every log folder no failed episode's record points to goes: those of
    episodes that were stopped, or that failed before and have run since."""
    logs = Path(cfg.out) / "logs"
    if not logs.is_dir():
        return
    wanted = set()
    for f in (Path(cfg.out) / "episodes").glob("*.json"):
        try:
            d = json.loads(f.read_text())
        except (OSError, json.JSONDecodeError):
            continue
        if isinstance(d, dict) and "error" in d and d.get("log_dir"):
            wanted.add(Path(d["log_dir"]).name)
    for d in logs.iterdir():
        if d.name not in wanted:
            shutil.rmtree(d, ignore_errors=True)
    if not any(logs.iterdir()):
        logs.rmdir()


KEPT_SEEDS = 10  # seeds per kept team: long enough to pay for its start, short enough to share out


def _batches(cfg: EvalConfig, todo: list[tuple[str, int, int]], runner) -> list[list[tuple[str, int, int]]]:
    """Episodes grouped for one kept team each (same organization and size),
    at most KEPT_SEEDS to a batch; an episode alone where nothing is kept (a
    runner of the caller's own runs one episode at a time)."""
    if not cfg.keep_processes or cfg.in_process or cfg.record or runner is not _run_one:
        return [[e] for e in todo]
    groups: dict[tuple[str, int], list] = {}
    for e in todo:
        groups.setdefault(e[:2], []).append(e)
    out = []
    for (row, _), eps in groups.items():
        size = 1 if row == GREEDY else KEPT_SEEDS
        out += [eps[i:i + size] for i in range(0, len(eps), size)]
    return out


def _run_batch(cfg: EvalConfig, batch: list[tuple[str, int, int]], runner, on_result, on_error,
               stop: threading.Event) -> None:
    """The episodes of one batch in order: on one kept team when the batch
    has several, a new team after an episode that failed. `on_error` also
    gets the name of the logs that tell why (DIR/logs/<name>)."""
    rest = list(batch)
    while rest and not stop.is_set():
        org, n, seed = rest[0]
        # A kept team's processes log to one folder for all its episodes.
        logs = episode_name(org, n, seed) if len(batch) == 1 else f"{org}-{n}r-team-seed{seed}"

        def failed_with(key, e, logs=logs):
            on_error(key, e, logs)

        try:
            if len(batch) == 1:
                _run_seeds(rest, lambda key: runner(cfg, *key, stop), on_result, failed_with, stop)
            else:
                from camon.tools.launcher import Team

                with Team(_run_config(cfg, org, n, seed, logs), stop) as team:
                    failed = _run_seeds(rest, lambda key: team.run(key[2]), on_result, failed_with, stop)
                if not failed:
                    _drop_logs(cfg, logs)
        except Exception as e:  # the team did not start
            if not stop.is_set():
                failed_with(rest.pop(0), e)


def _run_seeds(rest: list, run_one, on_result, on_error, stop: threading.Event) -> bool:
    """Run and record the episodes in `rest`, taking each off as it runs;
    stop after one that failed (a team that failed one is not trusted with
    the next). True when one failed or was stopped."""
    while rest and not stop.is_set():
        key = rest.pop(0)
        t0 = time.monotonic()
        try:
            res = run_one(key)
        except Exception as e:  # one bad episode must not lose the others
            if not stop.is_set():
                on_error(key, e)
            return True
        on_result(key, res, t0)
    return stop.is_set()


def run_eval(cfg: EvalConfig, stop: threading.Event | None = None, out=sys.stderr,
             runner: Callable[..., dict] = _run_one) -> dict:
    """Run what is missing, then write DIR/table.md, DIR/table.json and the plots."""
    from rich.console import Console
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    cfg.validate()
    stop = stop or threading.Event()
    root = Path(cfg.out)
    eps = root / "episodes"
    eps.mkdir(parents=True, exist_ok=True)
    if cfg.record:
        (root / "recordings").mkdir(exist_ok=True)
    write_atomic(root / "config.json", asdict(cfg))
    todo = [e for e in cfg.episodes() if load_result(eps / f"{episode_name(*e)}.json") is None]
    done_before = len(cfg.episodes()) - len(todo)
    console = Console(file=out, highlight=False)
    if done_before:
        console.print(f"camon eval: {done_before} of {len(cfg.episodes())} episodes already in {eps}; "
                      f"running the other {len(todo)}")
    failed = 0
    columns = (TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
               TextColumn("left"), TimeRemainingColumn())
    with Progress(*columns, console=console, transient=False) as bar:
        task = bar.add_task("episodes", total=len(todo))

        def on_result(key: tuple[str, int, int], res: dict, t0: float | None = None) -> None:
            name = episode_name(*key)
            if not cfg.keep_logs and isinstance(res.get("config"), dict) and \
                    Path(str(res["config"].get("log_dir"))).parent == root / "logs":
                res["config"]["log_dir"] = None  # its own or its kept team's: removed, as the result says
            write_atomic(eps / f"{name}.json", res)
            _drop_logs(cfg, name)
            if cfg.record and res["metrics"].get("success", 0) >= 1:
                recording_of(cfg, name).unlink(missing_ok=True)  # only what went wrong is kept
            took = f"{time.monotonic() - t0:.1f} s" if t0 is not None else f"{res.get('wall_s', 0):.1f} s on its worker"
            tokens = f"{res['llm']['tokens']} tokens, " if res.get("llm") else ""
            console.print(f"{name}: progress {res['metrics']['progress']:.2f}, "
                          f"{res['comm'].get('messages', 0)} messages, {tokens}{took}")
            bar.advance(task)

        def on_error(key: tuple[str, int, int], e: BaseException, logs_name: str | None = None) -> None:
            nonlocal failed
            failed += 1
            name = episode_name(*key)
            logs = log_dir_of(cfg, logs_name or name)
            write_atomic(eps / f"{name}.json", {"error": f"{type(e).__name__}: {e}", "organization": key[0],
                                                 "agents": key[1], "seed": key[2],
                                                 "log_dir": str(logs) if logs.exists() else None})
            where = f"; its logs: {logs}" if logs.exists() else ""
            if cfg.record and recording_of(cfg, name).exists():
                where += f"; its recording: {recording_of(cfg, name)}"
            console.print(f"[red]{name} failed[/red]: {e} (run again to retry it{where})")
            bar.advance(task)

        if cfg.cluster:
            from camon.tools.cluster import run_on_cluster

            bar.update(task, description=f"episodes on {cfg.cluster}")
            run_on_cluster(cfg, todo, on_result, on_error, stop)
        elif cfg.jobs > 1:
            _run_concurrently(cfg, todo, runner, on_result, on_error, stop)
        for batch in [] if cfg.cluster or cfg.jobs > 1 else _batches(cfg, todo, runner):
            if stop.is_set():
                break
            org, n, _ = batch[0]
            bar.update(task, description=f"{org} {n} robots seeds {', '.join(str(e[2]) for e in batch)}")
            _run_batch(cfg, batch, runner, on_result, on_error, stop)
    if not cfg.keep_logs:
        _sweep_logs(cfg)
    table = write_table(cfg)
    missing = sum(1 for e in cfg.episodes() if load_result(eps / f"{episode_name(*e)}.json") is None)
    table["missing"] = missing
    if stop.is_set() and missing:
        console.print(f"camon eval: interrupted with {missing} episodes to go; run the same command to resume")
    elif failed:
        console.print(f"camon eval: {failed} episodes failed; run the same command to retry them")
    return table


def _run_concurrently(cfg: EvalConfig, todo: list[tuple[str, int, int]], runner, on_result, on_error,
                      stop: threading.Event) -> None:
    """`--jobs N`: N batches at once, each its own simulator and robot
    processes on their own port; results recorded as each episode ends."""
    from concurrent.futures import ThreadPoolExecutor, wait

    lock = threading.Lock()

    def locked(f):
        def call(*a):
            with lock:
                f(*a)
        return call

    batches = _batches(cfg, todo, runner)
    workers = Workers()
    if runner is _run_one and cfg.keep_processes:  # a worker kept by each thread for all its episodes
        runner = functools.partial(_run_one, workers=workers)
    with workers, ThreadPoolExecutor(max_workers=cfg.jobs, thread_name_prefix="episode") as pool:
        futures = [pool.submit(_run_batch, cfg, b, runner, locked(on_result), locked(on_error), stop)
                   for b in batches]
        pending = set(futures)
        while pending:
            _, pending = wait(pending, timeout=0.5)
            if stop.is_set():
                for f in pending:
                    f.cancel()  # not started yet: resumed next time; running ones see `stop`
        for f in futures:
            if not f.cancelled() and f.exception() is not None:
                raise f.exception()
