"""The criteria of PLAN.md from the episode archives beside this file:
`python docs/eval/scaling/criteria.py` (from the repository root, in its
virtual environment) prints every figure README.md quotes. The before part
needs docs/eval/episodes.tar.xz and `after.tar.xz`."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from camon.tools.archive import episodes, interval, series
from camon.tools.scaling import speedup

HERE = Path(__file__).parent


def main() -> int:
    m, o, lg = (episodes(HERE / f"{x}.tar.xz") for x in ("medium", "orgs", "large"))
    print("M, camon by team size")
    for n in (1, 3, 6):
        ms = series(m, "camon", n, "makespan")
        print(f"  {n}: {len(ms)} episodes, makespan {np.mean(list(ms.values())):.1f}, "
              f"success {np.mean(list(series(m, 'camon', n, 'success').values())):.3f}")
    m1, m3, m6 = (series(m, "camon", n, "makespan") for n in (1, 3, 6))
    print("  speed-up 3/1", speedup(m1, m3)["speedup"], speedup(m1, m3)["ci95"],
          "6/1", speedup(m1, m6)["speedup"], speedup(m1, m6)["ci95"], "6/3", speedup(m3, m6)["speedup"],
          speedup(m3, m6)["ci95"])
    print("  makespan(3) - 0.55 makespan(1):", interval(m3, m1, 0.55))
    print("  makespan(6) - 0.8 makespan(3):", interval(m6, m3, 0.8))
    for n in (3, 6):
        eps = [r for (org, k, _), r in m.items() if org == "camon" and k == n]
        steps = sum(sum(r["steps_by_cause"].values()) for r in eps)
        coll = sum(r["metrics"]["collisions"] for r in eps)
        mates = sum(r["metrics"]["teammate_collisions"] for r in eps)
        print(f"  {n} robots: collisions per robot-step {coll / steps:.5f}, "
              f"teammate collisions per 1000 {1000 * mates / steps:.3f}")
    print("M, camon minus the others")
    for n in (3, 6):
        for other in ("broadcast", "independent"):
            for k in ("ppl", "makespan"):
                print(f"  {n} robots, {other}, {k}: {interval(series(o, 'camon', n, k), series(o, other, n, k))}")
        msgs = {x: np.mean([r["comm"]["messages"] for (org, k, _), r in o.items() if org == x and k == n])
                for x in ("camon", "broadcast")}
        print(f"  {n} robots, messages camon / broadcast: {msgs['camon']:.1f} / {msgs['broadcast']:.1f}")
    print("L, camon by team size")
    ls = {n: series(lg, "camon", n, "makespan") for n in (2, 4, 8)}
    for n in (2, 4, 8):
        print(f"  {n}: makespan {np.mean(list(ls[n].values())):.1f}, "
              f"success {np.mean(list(series(lg, 'camon', n, 'success').values())):.3f}")
    print("  makespan(8) - 0.5 makespan(2):", interval(ls[8], ls[2], 0.5))
    print("  4 - 2:", interval(ls[4], ls[2]), " 8 - 4:", interval(ls[8], ls[4]))
    after, before = HERE / "after.tar.xz", HERE.parent / "episodes.tar.xz"
    if after.exists() and before.exists():
        a, b = episodes(after), episodes(before)
        print("Tuning seeds, after minus before")
        for org in ("camon", "broadcast", "independent", "fixed-leader"):
            for n in (3, 6):
                if series(a, org, n, "makespan"):
                    ms = interval(series(a, org, n, "makespan"), series(b, org, n, "makespan"))
                    ppl = interval(series(a, org, n, "ppl"), series(b, org, n, "ppl"))
                    print(f"  {org} {n}: makespan {ms}, PPL {ppl}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
