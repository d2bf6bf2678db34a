"""The conversation log: every prompt and answer of a robot as JSON lines, so
that a user (or the dashboard) can read what the robots said to each other."""

from __future__ import annotations

import json
import os
import threading
import time
from typing import IO


class ConversationLog:
    def __init__(self, path: str | os.PathLike | None = None, stream: IO[str] | None = None):
        self.path = str(path) if path is not None else None
        self._own = None
        if self.path is not None:
            os.makedirs(os.path.dirname(os.path.abspath(self.path)), exist_ok=True)
            self._own = open(self.path, "a", encoding="utf-8")  # noqa: SIM115 - closed in close()
        self._stream = stream or self._own
        self._lock = threading.Lock()
        self.entries = 0

    @property
    def enabled(self) -> bool:
        return self._stream is not None

    def write(self, entry: dict) -> None:
        if self._stream is None:
            return
        line = json.dumps({"t": round(time.time(), 3), **entry}, ensure_ascii=False)
        with self._lock:
            self._stream.write(line + "\n")
            self._stream.flush()
            self.entries += 1

    def close(self) -> None:
        if self._own is not None:
            self._own.close()
            self._own = None
            self._stream = None


def read_log(path: str | os.PathLike) -> list[dict]:
    """The entries of a conversation log; a torn last line is skipped."""
    out = []
    with open(path, encoding="utf-8") as f:
        for line in f:
            try:
                out.append(json.loads(line))
            except json.JSONDecodeError:
                continue
    return out
