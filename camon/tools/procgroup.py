"""Child processes that never outlive their parent.

Every child is started with subprocess (never a fork of a process with an open
Zenoh session), asks the kernel for SIGTERM when its parent dies
(PR_SET_PDEATHSIG), and is stopped with SIGTERM, then SIGKILL, by `close()`.
"""

from __future__ import annotations

import ctypes
import os
import signal
import subprocess
import sys
import time
from collections.abc import Sequence
from typing import IO

_PR_SET_PDEATHSIG = 1


def _die_with_parent() -> None:  # runs in the child between fork and exec
    try:
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(_PR_SET_PDEATHSIG, signal.SIGTERM)
    except OSError:
        pass


class ProcessGroup:
    def __init__(self, log_dir: str | None = None):
        self.procs: dict[str, subprocess.Popen] = {}
        self.log_dir = log_dir
        self._logs: list = []

    def spawn(self, name: str, argv: Sequence[str], env: dict[str, str] | None = None,
              capture: bool = False, cwd: str | None = None) -> subprocess.Popen:
        """Start a child; with capture, its stdout is a text pipe (stderr to the log)."""
        if name in self.procs and self.procs[name].poll() is None:
            raise RuntimeError(f"process {name!r} is already running")
        out: int | IO[bytes] = subprocess.DEVNULL
        if self.log_dir:
            os.makedirs(self.log_dir, exist_ok=True)
            out = open(os.path.join(self.log_dir, f"{name}.log"), "ab")  # noqa: SIM115 - closed in close()
            self._logs.append(out)
        full_env = {**os.environ, "PYTHONUNBUFFERED": "1", **(env or {})}
        proc = subprocess.Popen(list(argv), stdout=subprocess.PIPE if capture else out,
                                stderr=out if capture else (subprocess.STDOUT if self.log_dir else out),
                                stdin=subprocess.DEVNULL, env=full_env, text=capture or None, cwd=cwd,
                                preexec_fn=_die_with_parent if sys.platform.startswith("linux") else None)
        self.procs[name] = proc
        return proc

    def alive(self, name: str) -> bool:
        p = self.procs.get(name)
        return p is not None and p.poll() is None

    def signal(self, name: str, sig: int) -> None:
        p = self.procs.get(name)
        if p is not None and p.poll() is None:
            p.send_signal(sig)

    def returncode(self, name: str) -> int | None:
        p = self.procs.get(name)
        return None if p is None else p.poll()

    def wait(self, name: str, timeout: float) -> int | None:
        try:
            return self.procs[name].wait(timeout)
        except subprocess.TimeoutExpired:
            return None

    def close(self, grace_s: float = 5.0) -> None:
        """SIGTERM every child, SIGKILL those still there after grace_s."""
        for p in self.procs.values():
            if p.poll() is None:
                try:
                    # A stopped (SIGSTOP) child must be continued to see SIGTERM.
                    p.send_signal(signal.SIGCONT)
                    p.terminate()
                except ProcessLookupError:
                    pass
        deadline = time.monotonic() + grace_s
        for p in self.procs.values():
            try:
                p.wait(max(0.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
        for f in self._logs:
            f.close()
        self._logs.clear()

    def __enter__(self) -> ProcessGroup:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def python_cmd(module: str, *args: str) -> list[str]:
    """Run a module of this installation with this interpreter."""
    return [sys.executable, "-m", module, *args]
