"""`camon eval --cluster ADDRESS`: the episodes of one evaluation as tasks on
an existing Ray cluster (`ray start --head` on one machine, `ray start
--address HEAD:PORT` on the others; every node needs this package installed,
`pip install 'camon-runtime[cluster]'`).

Each task is one whole episode on one worker: the same `camon run` as a local
evaluation, its simulator and robot processes all on that node over its own
loopback, so a team never spans machines. Results come back to the process
that runs `camon eval`, which writes `episodes/` and the table exactly as a
local evaluation does, as each task ends: an interrupted evaluation resumes
where it stopped, locally or on a cluster.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from dataclasses import asdict

Key = tuple[str, int, int]  # organization, team size, seed


class ClusterError(RuntimeError):
    """The cluster could not be reached or used."""


def _episode_task(cfg: dict, org: str, agents: int, seed: int) -> dict:
    from camon.tools.evaluate import EvalConfig, _run_one

    return _run_one(EvalConfig(**cfg), org, agents, seed, threading.Event())


def _reachable(address: str, timeout_s: float = 5.0) -> None:
    """A quick TCP connect first: Ray itself retries an address nobody
    serves for minutes before it gives up."""
    import socket

    host, _, port = address.rpartition(":")
    if not host or not port.isdigit():
        raise ClusterError(f"--cluster wants HOST:PORT (the address `ray start --head` printed), got {address!r}")
    try:
        socket.create_connection((host, int(port)), timeout=timeout_s).close()
    except OSError as e:
        raise ClusterError(f"cannot join the Ray cluster at {address}: {e}") from e


def run_on_cluster(cfg, todo: list[Key], on_result: Callable[[Key, dict], None],
                   on_error: Callable[[Key, BaseException], None], stop: threading.Event,
                   cpus_per_episode: float = 1.0) -> None:
    """Submit every episode of `todo` and hand each result over as it comes."""
    try:
        import ray
    except ImportError as e:
        raise ClusterError("--cluster needs Ray: pip install 'camon-runtime[cluster]'") from e
    _reachable(cfg.cluster)
    try:
        ray.init(address=cfg.cluster, logging_level="ERROR", log_to_driver=False,  # type: ignore[arg-type]
                 configure_logging=False)
    except Exception as e:  # Ray raises several kinds for an address nobody serves
        raise ClusterError(f"cannot join the Ray cluster at {cfg.cluster}: {e}") from e
    try:
        task = ray.remote(num_cpus=cpus_per_episode, max_retries=0)(_episode_task)
        pending = {task.remote(asdict(cfg), org, n, seed): (org, n, seed) for org, n, seed in todo}
        while pending and not stop.is_set():
            done, _ = ray.wait(list(pending), num_returns=1, timeout=0.5)
            for ref in done:
                key = pending.pop(ref)
                try:
                    res = ray.get(ref)
                except Exception as e:  # the episode failed on its worker: recorded, retried next run
                    on_error(key, e)
                else:
                    on_result(key, res)
        for ref in pending:  # interrupted: what is still running is given up, and resumed next time
            ray.cancel(ref)  # a KeyboardInterrupt in the task: its launcher stops the episode's processes
    finally:
        ray.shutdown()
