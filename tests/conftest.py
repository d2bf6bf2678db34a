"""Shared fixtures: real OS processes that are always cleaned up."""

from __future__ import annotations

import os
import sys
import tempfile

import pytest

from camon.bus.zconf import free_port
from camon.tools.procgroup import ProcessGroup

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


@pytest.fixture(autouse=True, scope="session")
def _temp_folder(tmp_path_factory):
    """The temp folder of this process and every process it starts is one
    under pytest's base temp, which pytest prunes: the logs of a `camon run`
    without --log-dir, say, leave no folder behind in /tmp."""
    folder = str(tmp_path_factory.mktemp("tmp"))
    before_env, before = os.environ.get("TMPDIR"), tempfile.tempdir
    os.environ["TMPDIR"], tempfile.tempdir = folder, folder
    try:
        yield folder
    finally:
        tempfile.tempdir = before
        if before_env is None:
            os.environ.pop("TMPDIR", None)
        else:
            os.environ["TMPDIR"] = before_env


@pytest.fixture
def procs(tmp_path):
    """A ProcessGroup whose children are stopped (SIGTERM, then SIGKILL) at the
    end of the test, pass or fail; their logs are in tmp_path/logs."""
    group = ProcessGroup(log_dir=str(tmp_path / "logs"))
    try:
        yield group
    finally:
        group.close()


@pytest.fixture
def endpoint() -> str:
    return f"tcp/127.0.0.1:{free_port()}"


def py(*args: str) -> list[str]:
    return [sys.executable, *args]


def logs_of(tmp_path) -> str:
    d = tmp_path / "logs"
    if not d.exists():
        return ""
    return "\n".join(f"--- {p.name}\n{p.read_text(errors='replace')[-3000:]}" for p in sorted(d.iterdir()))
