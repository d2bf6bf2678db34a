"""camon eval --cluster on a Ray cluster that the test starts: the same table
as a local evaluation of the same episodes (run two at a time, --jobs 2).

The cluster, and both evaluations, run in a network and PID namespace of the
test's own (Ray's servers listen on every interface; there, that is only
loopback), so nothing is reachable from outside and nothing outlives the
test: when the namespace's first process ends, the kernel ends the rest.
Needs root and util-linux's unshare (CI runs as root); skipped otherwise.

The rows compared are the CAMON team's (lockstep in turns: an episode is a
function of its configuration, whichever worker runs it and whatever else
runs beside it) and the greedy explorer's.
"""

from __future__ import annotations

import json
import os
import secrets
import shutil
import subprocess
import sys
import tempfile

import pytest

BIN = os.path.dirname(sys.executable)
ARGS = "--organizations camon --agents 2 --seeds 0-1 --max-steps 150 --house small --goals 2"


def _rows(path) -> list[dict]:
    table = json.loads(path.read_text())
    return [{k: v for k, v in r.items() if not k.startswith("wall_s")} for r in table["rows"]]


@pytest.mark.slow
def test_an_evaluation_on_a_local_ray_cluster_gives_the_local_table(tmp_path):
    if os.geteuid() != 0 or shutil.which("unshare") is None:
        pytest.skip("needs root and unshare for a namespace of its own (CI has both)")
    pytest.importorskip("ray")
    # Ray's own files in a short folder of the test's (its socket paths must
    # stay under the 107 characters of a Unix socket), removed afterwards.
    ray_tmp = tempfile.mkdtemp(prefix="camon-ray-", dir="/tmp")
    script = f"""
set -e
ip link set lo up
export RAY_USAGE_STATS_ENABLED=0 RAY_AUTH_TOKEN={secrets.token_hex(16)}
"{BIN}/ray" start --head --port=6390 --node-ip-address=127.0.0.1 --num-cpus=2 --include-dashboard=false \\
    --disable-usage-stats --temp-dir="{ray_tmp}" > "{tmp_path}/ray.log" 2>&1
trap '"{BIN}/ray" stop --force > /dev/null 2>&1' EXIT
"{BIN}/camon" eval {ARGS} --cluster 127.0.0.1:6390 --out "{tmp_path}/cluster" > "{tmp_path}/cluster.log" 2>&1
"{BIN}/camon" eval {ARGS} --jobs 2 --out "{tmp_path}/local" > "{tmp_path}/local.log" 2>&1
"{BIN}/camon" eval {ARGS} --cluster 127.0.0.1:1 --out "{tmp_path}/nobody" > "{tmp_path}/nobody.log" 2>&1 \\
    && exit 9 || true
"""
    # --kill-child: if the test is stopped, the namespace's first process
    # goes, and with it the cluster.
    try:
        r = subprocess.run(["unshare", "--net", "--pid", "--fork", "--kill-child", "--mount-proc", "bash", "-c",
                            script], capture_output=True, text=True, timeout=600)
    finally:
        shutil.rmtree(ray_tmp, ignore_errors=True)
    logs = "\n".join(f"--- {p.name}\n{p.read_text()[-2000:]}" for p in sorted(tmp_path.glob("*.log")))
    assert r.returncode == 0, r.stdout + r.stderr + logs
    cluster, local = tmp_path / "cluster", tmp_path / "local"
    assert len(list((cluster / "episodes").glob("*.json"))) == 4  # 2 seeds x (camon, greedy)
    assert "on its worker" in (tmp_path / "cluster.log").read_text()
    assert (cluster / "table.md").read_text() == (local / "table.md").read_text()
    assert _rows(cluster / "table.json") == _rows(local / "table.json")
    rows = _rows(local / "table.json")
    assert any(row["progress"] > 0 for row in rows), rows  # a table with something in it
    camon = next(row for row in rows if row["organization"] == "camon")
    assert camon["messages"] > 0, camon  # a team that talked
    # A cluster nobody serves: a clear error, exit 1.
    assert "cannot join the Ray cluster at 127.0.0.1:1" in (tmp_path / "nobody.log").read_text()
