"""Episodes from an evaluation's archive, keyed and paired the way the
pre-registered criteria read them (docs/eval/*/criteria.py)."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from camon.tools.compare import load
from camon.tools.paired import paired
from camon.tools.scaling import speedup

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


def collision_ratio(eps: dict, org: str, a_n: int, b_n: int, seed: int = 0,
                    n_boot: int = 10_000) -> tuple[float, float, float, int]:
    """Collisions per robot-step of `org` at b_n robots over those at a_n,
    each pooled over the seeds both ran, with the 95% bootstrap interval of
    the ratio (seeds resampled together): (ratio, lo, hi, seeds). A few
    dozen collisions decide it, so the ratio is read with its spread."""
    def per_seed(n: int) -> dict[int, tuple[float, int]]:
        return {s: (r["metrics"]["collisions"], sum(r["steps_by_cause"].values()))
                for (o, k, s), r in eps.items() if o == org and k == n}
    a, b = per_seed(a_n), per_seed(b_n)
    common = sorted(set(a) & set(b))
    ca, sa = (np.array([a[s][i] for s in common], float) for i in (0, 1))
    cb, sb = (np.array([b[s][i] for s in common], float) for i in (0, 1))
    ratio = float((cb.sum() / sb.sum()) / (ca.sum() / sa.sum())) if ca.sum() > 0 else float("inf")
    idx = np.random.default_rng(seed).integers(0, len(common), (n_boot, len(common)))
    ra, rb = ca[idx].sum(1) / sa[idx].sum(1), cb[idx].sum(1) / sb[idx].sum(1)
    ok = ra > 0
    lo, hi = np.percentile(rb[ok] / ra[ok], [2.5, 97.5]) if ok.any() else (float("inf"), float("inf"))
    return ratio, float(lo), float(hi), len(common)


def speedup_lines(eps: dict, org: str, sizes: tuple[int, ...] = (1, 3, 6),
                  bars: tuple[tuple[int, int, float], ...] = ((3, 1, 0.55), (6, 3, 0.8))) -> list[str]:
    """Issue 36's speed-up figures as the criteria print them: the speed-up
    of each size over the one before it, with its interval, then each bar
    makespan(big) - f makespan(small) as a paired difference."""
    m = {n: series(eps, org, n, "makespan") for n in sizes}
    out = []
    for a, b in zip(sizes, sizes[1:], strict=False):
        s = speedup(m[a], m[b])
        if s is not None:
            out.append(f"  speed-up {b}/{a}: {s['speedup']} {s['ci95']} (n {s['n']})")
    for big, small, f in bars:
        if m.get(big) and m.get(small):
            out.append(f"  makespan({big}) - {f:g} makespan({small}): {interval(m[big], m[small], f)}")
    return out


def size_summary(eps: dict, org: str, n: int) -> tuple[str, float] | None:
    """One organization at one team size as the criteria print it: its
    episodes, mean makespan, success and T*, pooled collisions per
    robot-step and teammate collisions per 1,000 robot-steps, with the
    collision rate; None when it did not run."""
    rs, steps, coll, mates = step_totals(eps, org, n)
    if not rs:
        return None
    mean = {k: float(np.mean([r["metrics"][k] for r in rs])) for k in ("makespan", "success", "t_star")}
    return (f"  {org} {n} robots: {len(rs)} episodes, makespan {mean['makespan']:.1f}, success {mean['success']:.3f},"
            f" T* {mean['t_star']:.1f}, collisions per robot-step {coll / steps:.5f} ({coll:.0f} in {steps}"
            f" robot-steps), teammate collisions per 1000 robot-steps {1000 * mates / steps:.3f}", coll / steps)


def message_ratio(eps: dict, n: int = 6) -> str | None:
    """Camon's mean coordination messages over broadcast's at n robots, on
    the seeds both ran, as the criteria print it (issue 36's bar: 0.25);
    None when they share no seed."""
    common = sorted(set(series(eps, "camon", n, "makespan")) & set(series(eps, "broadcast", n, "makespan")))
    if not common:
        return None
    msgs = {o: float(np.mean([eps[(o, n, s)]["comm"]["messages"] for s in common])) for o in ("camon", "broadcast")}
    return (f"  {n} robots, coordination messages camon / broadcast: {msgs['camon']:.2f} / "
            f"{msgs['broadcast']:.2f} ({msgs['camon'] / msgs['broadcast']:.3f}, bar 0.25)")


def large_lines(eps: dict, org: str = "camon") -> list[str]:
    """Issue 36's large-house bars as the criteria print them: two robots'
    successes (at least half), the speed-up 8/2 with makespan(8) - 0.5
    makespan(2), and makespan falling from 2 to 4 and from 4 to 8."""
    m = {n: series(eps, org, n, "makespan") for n in (2, 4, 8)}
    out = []
    if m[2]:
        ok = sum(eps[(org, 2, s)]["metrics"]["success"] for s in m[2])
        out.append(f"  two robots succeed in {ok:.0f} of {len(m[2])} (bar: at least half)")
    if m[2] and m[8]:
        s = speedup(m[2], m[8])
        if s is not None:
            out.append(f"  speed-up 8/2: {s['speedup']} {s['ci95']} (n {s['n']}); "
                       f"makespan(8) - 0.5 makespan(2): {interval(m[8], m[2], 0.5)}")
    for a, b in ((2, 4), (4, 8)):
        if m[a] and m[b]:
            out.append(f"  makespan({b}) - makespan({a}): {interval(m[b], m[a])}")
    return out
