"""The criteria of PLAN.md from the episode archives beside this file:
`python docs/eval/fanout/criteria.py` (from the repository root, in its
virtual environment) prints every figure README.md quotes. A run of the
plan that did not happen has no archive, and its part says so. The before
part pairs `after.tar.xz` with ../scaling/after.tar.xz (0ce6875, the code
before the fan-out) and ../episodes.tar.xz (the code before issue 36)."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from camon.tools.archive import episodes, interval, series, step_totals
from camon.tools.scaling import speedup

HERE = Path(__file__).parent


def sizes(eps: dict, org: str) -> list[int]:
    return sorted({k for o, k, _ in eps if o == org})


def medium(m: dict) -> None:
    print("M2, camon by team size")
    for n in sizes(m, "camon"):
        rs = [r for (o, k, _), r in m.items() if o == "camon" and k == n]
        wall = [r["wall_s"] for r in rs if r.get("wall_s")]
        print(f"  {n}: {len(rs)} episodes, makespan {np.mean([r['metrics']['makespan'] for r in rs]):.1f}, "
              f"success {np.mean([r['metrics']['success'] for r in rs]):.3f}, "
              f"T* {np.mean([r['metrics']['t_star'] for r in rs]):.1f}, "
              f"wall {np.mean(wall):.1f} s an episode")
    m1, m3, m6 = (series(m, "camon", n, "makespan") for n in (1, 3, 6))
    if m1 and m3 and m6:
        for a, b, name in ((m1, m3, "3/1"), (m1, m6, "6/1"), (m3, m6, "6/3")):
            s = speedup(a, b)
            print(f"  speed-up {name}: {s['speedup']} {s['ci95']}")
        print("  makespan(3) - 0.55 makespan(1):", interval(m3, m1, 0.55))
        print("  makespan(6) - 0.8 makespan(3):", interval(m6, m3, 0.8))
    for n in (3, 6):
        eps, steps, coll, mates = step_totals(m, "camon", n)
        if not eps:
            continue
        causes: dict[str, int] = {}
        for r in eps:
            for c, v in r["steps_by_cause"].items():
                causes[c] = causes.get(c, 0) + v
        shares = ", ".join(f"{c} {100 * v / steps:.1f}%" for c, v in sorted(causes.items(), key=lambda x: -x[1]))
        print(f"  {n} robots: collisions per robot-step {coll / steps:.5f}, "
              f"teammate collisions per 1000 {1000 * mates / steps:.3f}; steps: {shares}")


def organizations(m: dict, o: dict) -> None:
    print("M2, camon minus the others")
    both = {**o, **{k: v for k, v in m.items() if k[0] == "camon"}}
    for other in ("broadcast", "independent"):
        if not sizes(both, other):
            print(f"  {other}: not run")
            continue
        for n in sizes(both, other):
            for k in ("ppl", "makespan"):
                print(f"  {n} robots, {other}, {k}: {interval(series(both, 'camon', n, k), series(both, other, n, k))}")
            msgs = {x: np.mean([r["comm"]["messages"] for (org, kk, _), r in both.items() if org == x and kk == n])
                    for x in ("camon", other)}
            mates = [r["metrics"]["teammate_collisions"] for (org, kk, _), r in both.items()
                     if org == other and kk == n]
            print(f"  {n} robots, messages camon / {other}: {msgs['camon']:.1f} / {msgs[other]:.1f}; "
                  f"{other}'s teammate collisions an episode {np.mean(mates):.1f}")


def large(lg: dict) -> None:
    print("L2, camon by team size")
    if not lg:
        print("  not run")
        return
    ls = {n: series(lg, "camon", n, "makespan") for n in sizes(lg, "camon")}
    for n, ms in ls.items():
        print(f"  {n}: {len(ms)} episodes, makespan {np.mean(list(ms.values())):.1f}, "
              f"success {np.mean(list(series(lg, 'camon', n, 'success').values())):.3f}")
    if {2, 4, 8} <= set(ls):
        print("  makespan(8) - 0.5 makespan(2):", interval(ls[8], ls[2], 0.5))
        print("  4 - 2:", interval(ls[4], ls[2]), " 8 - 4:", interval(ls[8], ls[4]))


def before(a: dict) -> None:
    for label, path in (("0ce6875 (before the fan-out)", HERE.parent / "scaling" / "after.tar.xz"),
                        ("the code before issue 36", HERE.parent / "episodes.tar.xz")):
        b = episodes(path)
        print(f"Tuning seeds, after minus {label}")
        if not a or not b:
            print("  not run" if not a else f"  {path} missing")
            continue
        for org in ("camon", "broadcast", "fixed-leader", "independent"):
            for n in (3, 6):
                if series(a, org, n, "makespan") and series(b, org, n, "makespan"):
                    ms = interval(series(a, org, n, "makespan"), series(b, org, n, "makespan"))
                    ppl = interval(series(a, org, n, "ppl"), series(b, org, n, "ppl"))
                    print(f"  {org} {n}: makespan {ms}, PPL {ppl}")


def main() -> int:
    m, o, lg, a = (episodes(HERE / f"{x}.tar.xz") for x in ("medium", "orgs", "large", "after"))
    medium(m)
    organizations(m, o)
    large(lg)
    before(a)
    return 0


if __name__ == "__main__":
    sys.exit(main())
