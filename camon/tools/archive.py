"""Episodes from an evaluation's archive, keyed and paired the way the
pre-registered criteria read them (docs/eval/*/criteria.py)."""

from __future__ import annotations

import re
from pathlib import Path

from camon.tools.compare import load
from camon.tools.paired import paired

_NAME = re.compile(r"(.+)-(\d+)r-seed(\d+)\.json")


def episodes(archive: Path) -> dict[tuple[str, int, int], dict]:
    """(organization, robots, seed) -> result JSON of every episode in the
    archive (a folder or a .tar.xz); none when it is not there (a run of a
    plan that did not happen)."""
    out: dict[tuple[str, int, int], dict] = {}
    if not Path(archive).exists():
        return out
    for name, r in load(archive).items():
        m = _NAME.match(name)
        if m:
            out[(m[1], int(m[2]), int(m[3]))] = r
    return out


def series(eps: dict, org: str, n: int, key: str) -> dict[int, float]:
    """seed -> one metric of one organization at one team size."""
    return {s: r["metrics"][key] for (o, k, s), r in eps.items() if o == org and k == n and key in r["metrics"]}


def interval(a: dict[int, float], b: dict[int, float], f: float = 1.0) -> str:
    """a - f * b, paired by seed, with its 95% bootstrap interval."""
    common = sorted(set(a) & set(b))
    if not common:
        return "no pairs"
    c = paired([a[s] for s in common], [f * b[s] for s in common])
    return f"{c.delta:+.4f} [{c.lo:+.4f}, {c.hi:+.4f}] (n {c.n})"


def step_totals(eps: dict, org: str, n: int) -> tuple[list[dict], int, float, float]:
    """The episodes of one organization at one team size, with their robot-steps,
    collisions and teammate collisions pooled (per robot-step rates divide these)."""
    rs = [r for (o, k, _), r in eps.items() if o == org and k == n]
    steps = sum(sum(r["steps_by_cause"].values()) for r in rs)
    return (rs, steps, sum(r["metrics"]["collisions"] for r in rs),
            sum(r["metrics"]["teammate_collisions"] for r in rs))
