"""The figures of PLAN.md from the archives beside this file:
`python docs/eval/recovery/criteria.py` (from the repository root, in its
virtual environment). after.tar.xz: seeds 700-739 on the way-out change;
before.tar.xz: the same seeds on the code before it (697530d); tuning.tar.xz:
seeds 0-24 on the change, paired with ../fanout/after.tar.xz."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from camon.tools.archive import episodes, interval, series, step_totals

HERE = Path(__file__).parent


def rates(eps: dict, label: str) -> dict[int, float]:
    """Per team size: collisions per robot-step (pooled), and the rest of the plan's figures."""
    out = {}
    for n in (3, 6):
        rs, steps, coll, mates = step_totals(eps, "camon", n)
        if not rs:
            continue
        out[n] = coll / steps
        print(f"  {label}, {n} robots: {len(rs)} episodes, collisions per robot-step {coll / steps:.5f} "
              f"({coll:.0f} in {steps} steps), teammate collisions per 1000 {1000 * mates / steps:.3f}, "
              f"success {np.mean([r['metrics']['success'] for r in rs]):.3f}, "
              f"makespan {np.mean([r['metrics']['makespan'] for r in rs]):.1f}")
    if 3 in out and 6 in out:
        print(f"  {label}: collisions per robot-step at 6 over 3: {out[6] / out[3]:.2f} (limit 1.5)")
    return out


def paired_figures(a: dict, b: dict, label: str) -> None:
    for n in (3, 6):
        for key in ("makespan", "ppl", "collisions", "success"):
            sa, sb = series(a, "camon", n, key), series(b, "camon", n, key)
            if sa and sb:
                print(f"  {label}, {n} robots, {key}: {interval(sa, sb)}")


def main() -> int:
    after, before, tuning = (episodes(HERE / f"{x}.tar.xz") for x in ("after", "before", "tuning"))
    print("Seeds 700-739 (confirmatory)")
    if not after:
        print("  not run")
        return 0
    rates(after, "after")
    if before:
        rates(before, "before")
        paired_figures(after, before, "after minus before")
    else:
        print("  before: not run")
    fanout = episodes(HERE.parent / "fanout" / "after.tar.xz")
    if tuning and fanout:
        print("Seeds 0-24 (tuning; not evidence)")
        rates(tuning, "after")
        paired_figures(tuning, fanout, "after minus the fan-out's code")
    return 0


if __name__ == "__main__":
    sys.exit(main())
