"""The figures of PLAN.md from the archives beside this file:
`python docs/eval/turns/criteria.py` (from the repository root, in its
virtual environment). after.tar.xz: seeds 800-839 with the turn cost;
before.tar.xz: the same seeds on the code before it (912f6c5)."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from camon.tools.archive import episodes, interval, series
from camon.tools.scaling import speedup

HERE = Path(__file__).parent


def report(eps: dict, label: str) -> None:
    for n in (1, 3, 6):
        rs = [r for (o, k, _), r in eps.items() if o == "camon" and k == n]
        steps = sum(sum(r["steps_by_cause"].values()) for r in rs)
        turns = sum(r["steps_by_cause"].get("turn", 0) for r in rs)
        coll = sum(r["metrics"]["collisions"] for r in rs)
        ms = np.mean([r["metrics"]["makespan"] for r in rs])
        ok = np.mean([r["metrics"]["success"] for r in rs])
        print(f"  {label}, {n} robots: {len(rs)} episodes, makespan {ms:.1f}, success {ok:.3f}, "
              f"turns {100 * turns / steps:.1f}% of steps, collisions per robot-step {coll / steps:.5f}")
    m1, m3, m6 = (series(eps, "camon", n, "makespan") for n in (1, 3, 6))
    for a, b, name in ((m1, m3, "3/1"), (m3, m6, "6/3")):
        s = speedup(a, b)
        print(f"  {label}, speed-up {name}: {s['speedup']} {s['ci95']}")
    print(f"  {label}, makespan(3) - 0.55 makespan(1): {interval(m3, m1, 0.55)}")
    print(f"  {label}, makespan(6) - 0.8 makespan(3): {interval(m6, m3, 0.8)}")


def main() -> int:
    after, before = (episodes(HERE / f"{x}.tar.xz") for x in ("after", "before"))
    if not after or not before:
        print("not run")
        return 0
    print("Seeds 800-839")
    report(after, "after")
    report(before, "before")
    for n in (1, 3, 6):
        for key in ("makespan", "ppl", "success"):
            print(f"  after minus before, {n} robots, {key}: "
                  f"{interval(series(after, 'camon', n, key), series(before, 'camon', n, key))}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
