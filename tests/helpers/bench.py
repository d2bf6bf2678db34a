"""Running `camon bench ... --json` as a user would, for the tests of its rows."""

import json
import os
import subprocess
import sys

CAMON = os.path.join(os.path.dirname(sys.executable), "camon")


def bench_rows(*args: str, timeout: float = 300) -> list[dict]:
    """The rows `camon bench ARGS --json` prints; fails the test on a non-zero exit."""
    r = subprocess.run([CAMON, "bench", *args, "--json"], capture_output=True, text=True, timeout=timeout)
    assert r.returncode == 0, r.stderr[-3000:]
    return json.loads(r.stdout)
