"""Every episode is the same after a change that says it leaves episodes
alone: `camon run --in-process` now against result JSONs written before
(tests/data/episodes/, from the commit before the composition and
organization redesign), compared by `python -m camon.tools.compare --exact`:
everything but wall times, latencies, timestamps and frames. A change that
means to alter episodes rewrites these files and says why in its commit."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

CAMON = os.path.join(os.path.dirname(sys.executable), "camon")
EPISODES = Path(__file__).parent / "data" / "episodes"


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(p.name for p in EPISODES.glob("*.json")))
def test_the_episode_is_the_same_as_before(name, tmp_path):
    cfg = json.loads((EPISODES / name).read_text())["config"]
    (tmp_path / "new").mkdir()
    (tmp_path / "old").mkdir()
    shutil.copy(EPISODES / name, tmp_path / "old" / name)
    r = subprocess.run([CAMON, "run", "--in-process", "--quiet", "--agents", str(cfg["agents"]),
                        "--seed", str(cfg["seed"]), "--goals", str(cfg["goals"]), "--house", cfg["house"],
                        "--max-steps", str(cfg["max_steps"]), "--organization", cfg["organization"],
                        "--out", str(tmp_path / "new" / name)], capture_output=True, text=True, timeout=280)
    assert r.returncode == 0, r.stderr[-3000:]
    c = subprocess.run([sys.executable, "-m", "camon.tools.compare", "--exact", str(tmp_path / "new"),
                        str(tmp_path / "old")], capture_output=True, text=True, timeout=60)
    assert c.returncode == 0 and "1 of 1 episodes the same" in c.stdout, c.stdout + c.stderr
