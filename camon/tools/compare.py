"""Are two sets of episodes the same episodes? `python -m camon.tools.compare
NEW OLD` compares result JSONs (a folder of them, or a .tar.xz archive of an
evaluation's `episodes/`) file by file on what the robots did, and ignores
what depends on the machine (wall times, latencies, timestamps, log
folders) and figures the older files may not have (tokens). With `--exact`
the whole result is compared, and only what the machine decides is left
out: wall times, latencies and timestamps, the log folder and team name, and
the simulator's frames (published at 2 Hz of the wall clock) and the size of
the telemetry (which carries latencies). Exit 0 when
every file present in both is the same, 1 otherwise; a change that claims to
leave episodes alone proves it with this, not by eye."""

from __future__ import annotations

import argparse
import json
import sys
import tarfile
from pathlib import Path

AGENT_FIELDS = ("id", "steps", "path_length", "collisions", "found", "found_rounds", "alive")
COMM_FIELDS = ("messages", "bytes", "consultations", "remote_consultations", "handoffs", "interrupts", "findings",
               "recoveries", "fallbacks", "foregone")


def episode_of(result: dict) -> dict:
    """The part of a result JSON that is the episode itself."""
    from camon.tools.report import TEAM_KINDS

    comm = result.get("comm", {})
    # The team's messages by kind; how the simulator was reached (sim_info
    # queries of a kept team, telemetry) is the machinery's, not the episode's.
    by_kind = {k: n for k, n in (comm.get("by_kind") or {}).items() if k in TEAM_KINDS}
    return {
        "goals": result.get("goals"), "found": result.get("found"), "metrics": result.get("metrics"),
        "comm": {**{k: comm[k] for k in COMM_FIELDS if k in comm}, "by_kind": by_kind},
        "leaders": [(c["epoch"], c["holder"], c.get("round"), c.get("why")) for c in result.get("leaders", [])],
        "agents": [{k: a.get(k) for k in AGENT_FIELDS} for a in result.get("agents", [])],
        "invariants": result.get("invariants"),
    }


# What the machine decides in a result JSON: everything else is the episode.
MACHINE_CONFIG = ("team", "log_dir", "endpoint", "dashboard_port", "timeout_s")


def exact_episode_of(result: dict) -> dict:
    """The whole result but what depends on the machine (`--exact`)."""
    r = json.loads(json.dumps(result))
    r.pop("wall_s", None)
    r.pop("version", None)  # the file format's, not the episode's
    for k in MACHINE_CONFIG:
        r.get("config", {}).pop(k, None)
    comm = r.get("comm", {})
    comm.pop("ask_latency_ms", None)
    # An ask's entry is (wall time, latency, outcome, round): the last two are the episode's.
    comm["ask_log"] = [e[2:] for e in comm.get("ask_log", [])]
    for part in comm.get("wire", {}).values():
        part.pop("frame", None)
    # Telemetry carries its latencies and wall times: its size is the machine's too.
    comm.get("wire", {}).get("bytes", {}).pop("telemetry", None)
    for c in r.get("leaders", []):
        c.pop("t", None)
    return r


def differences(a: dict, b: dict, path: str = "") -> list[str]:
    """Where two values differ, as paths."""
    if isinstance(a, dict) and isinstance(b, dict):
        return [d for k in sorted(set(a) | set(b)) for d in differences(a.get(k), b.get(k), f"{path}.{k}")]
    if isinstance(a, list | tuple) and isinstance(b, list | tuple) and len(a) == len(b):
        return [d for i, (x, y) in enumerate(zip(a, b, strict=True)) for d in differences(x, y, f"{path}[{i}]")]
    return [] if a == b else [f"{path}: {a!r} != {b!r}"]


def load(where: str | Path) -> dict[str, dict]:
    """name -> result, from a folder of JSONs or a tar archive; failed episodes are left out."""
    where = Path(where)
    out: dict[str, dict] = {}
    if where.is_dir():
        items = [(p.name, p.read_bytes()) for p in sorted(where.glob("*.json"))]
    else:
        with tarfile.open(where) as tar:
            items = [(Path(m.name).name, tar.extractfile(m).read()) for m in tar.getmembers()
                     if m.isfile() and m.name.endswith(".json")]
    for name, data in items:
        r = json.loads(data)
        if isinstance(r, dict) and "metrics" in r and "error" not in r:
            out[name] = r
    return out


def compare(new: dict[str, dict], old: dict[str, dict],
            exact: bool = False) -> tuple[list[str], dict[str, list[str]]]:
    """(names compared, name -> differences for those that differ)."""
    common = sorted(set(new) & set(old))
    diff = {}
    for n in common:
        if exact:
            if d := differences(exact_episode_of(new[n]), exact_episode_of(old[n])):
                diff[n] = d
            continue
        a, b = episode_of(new[n]), episode_of(old[n])
        # A count or a metric one of the files predates (foregone decisions,
        # teammate collisions) is not a difference.
        for part in ("comm", "metrics"):
            both = set(a[part] or {}) & set(b[part] or {})
            a[part], b[part] = ({k: v for k, v in (x[part] or {}).items() if k in both} for x in (a, b))
        if d := differences(a, b):
            diff[n] = d
    return common, diff


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m camon.tools.compare", description=__doc__.split("\n\n")[0])
    p.add_argument("new", help="a folder of result JSONs or a .tar.xz of one")
    p.add_argument("old", help="the same, to compare with")
    p.add_argument("--exact", action="store_true",
                   help="the whole result, less wall times, latencies, timestamps and frames")
    args = p.parse_args(argv)
    try:
        new, old = load(args.new), load(args.old)
    except (OSError, tarfile.TarError, json.JSONDecodeError) as e:
        print(f"compare: {e}", file=sys.stderr)
        return 2
    common, diff = compare(new, old, exact=args.exact)
    for name, d in diff.items():
        print(f"{name}: {len(d)} difference(s): " + "; ".join(d[:5]))
    print(f"{len(common) - len(diff)} of {len(common)} episodes the same ({len(new)} new, {len(old)} old files)")
    if not common:
        print("compare: no episode is in both", file=sys.stderr)
        return 1
    return 1 if diff else 0


if __name__ == "__main__":
    sys.exit(main())
