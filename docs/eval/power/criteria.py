"""The figures of PLAN.md from the archive beside this file:
`python docs/eval/power/criteria.py` (from the repository root, in its
virtual environment). power.tar.xz: seeds 900-959, camon at 1, 3 and 6
robots and broadcast at 6, today's code (and independent robots at 3 and
6, run after the plan's). A run that did not happen has no episodes, and
its part says so."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from camon.tools.archive import collision_ratio, episodes, interval, series, speedup_lines, step_totals

HERE = Path(__file__).parent


def sizes(eps: dict) -> None:
    per_step = {}
    for n in (1, 3, 6):
        rs, steps, coll, mates = step_totals(eps, "camon", n)
        if not rs:
            print(f"  camon {n}: not run")
            continue
        per_step[n] = coll / steps
        ms = np.mean([r["metrics"]["makespan"] for r in rs])
        print(f"  camon {n} robots: {len(rs)} episodes, makespan {ms:.1f}, "
              f"success {np.mean([r['metrics']['success'] for r in rs]):.3f}, collisions per robot-step "
              f"{per_step[n]:.5f} ({coll:.0f} in {steps} robot-steps), teammate collisions per 1000 robot-steps "
              f"{1000 * mates / steps:.3f}")
    if 3 in per_step and 6 in per_step:
        print(f"  collisions per robot-step, 6 over 3: {per_step[6] / per_step[3]:.2f} {collision_ratio_ci(eps)}"
              " (bar 1.5)")
    print("\n".join(speedup_lines(eps, "camon")))


def collision_ratio_ci(eps: dict) -> str:
    """The 95% bootstrap interval of the 6-over-3 ratio of pooled collision
    rates (`camon.tools.archive.collision_ratio`)."""
    _, lo, hi, n = collision_ratio(eps, "camon", 3, 6)
    return f"[{lo:.2f}, {hi:.2f}] (n {n})"


def against_broadcast(eps: dict) -> None:
    if not series(eps, "broadcast", 6, "makespan"):
        print("  broadcast 6: not run")
        return
    for k in ("ppl", "makespan"):
        print(f"  6 robots, camon minus broadcast, {k}: "
              f"{interval(series(eps, 'camon', 6, k), series(eps, 'broadcast', 6, k))}")
    common = sorted(set(series(eps, "camon", 6, "makespan")) & set(series(eps, "broadcast", 6, "makespan")))
    msgs = {o: np.mean([eps[(o, 6, s)]["comm"]["messages"] for s in common]) for o in ("camon", "broadcast")}
    finds = np.mean([eps[("camon", 6, s)]["comm"]["findings"] for s in common])
    print(f"  6 robots, coordination messages camon / broadcast: {msgs['camon']:.2f} / {msgs['broadcast']:.2f} "
          f"({msgs['camon'] / msgs['broadcast']:.3f}, bar 0.25; camon's findings {finds:.2f} of them)")


def against_independent(eps: dict) -> None:
    """Not in the plan: run after it, on the same seeds (README says so)."""
    for n in (3, 6):
        if not series(eps, "independent", n, "makespan"):
            print(f"  independent {n}: not run")
            continue
        for k in ("ppl", "makespan"):
            print(f"  {n} robots, camon minus independent, {k}: "
                  f"{interval(series(eps, 'camon', n, k), series(eps, 'independent', n, k))}")


def main() -> int:
    eps = episodes(HERE / "power.tar.xz")
    if not eps:
        print("not run")
        return 0
    print("Seeds 900-959, medium houses, 4 goals, 500 steps")
    sizes(eps)
    against_broadcast(eps)
    against_independent(eps)
    return 0


if __name__ == "__main__":
    sys.exit(main())
