"""The figures of PLAN.md from the archives beside this file and the
fan-out's (../fanout/): `python docs/eval/rerun/criteria.py` (from the
repository root, in its virtual environment). r1.tar.xz: camon, broadcast
and independent at 3 and 6 robots, seeds 400-439; r2.tar.xz: fixed-leader
at 3 and 6, seeds 0-24; r3.tar.xz: large houses, camon at 2, 4 and 8, seeds
600-619. A run that did not happen has no archive, and its part says so."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from camon.tools.archive import episodes, interval, series, step_totals

HERE = Path(__file__).parent
FANOUT = HERE.parent / "fanout"


def merged(*names: str) -> dict:
    out: dict = {}
    for name in names:
        out.update(episodes(FANOUT / name))
    return out


def no_worse(after: dict, before: dict, orgs: tuple[str, ...], label: str) -> None:
    print(f"{label}: after minus before (the fan-out's code, 34d5edd)")
    if not after:
        print("  not run")
        return
    for org in orgs:
        for n in (3, 6):
            a, b = series(after, org, n, "makespan"), series(before, org, n, "makespan")
            if not a:
                print(f"  {org} {n}: not run")
                continue
            ppl = interval(series(after, org, n, "ppl"), series(before, org, n, "ppl"))
            ok = np.mean(list(series(after, org, n, "success").values()))
            print(f"  {org} {n}: makespan {interval(a, b)}, PPL {ppl}, success after {ok:.3f}")


def against(r1: dict) -> None:
    print("R1: camon minus the others")
    for other in ("broadcast", "independent"):
        for n in (3, 6):
            if not series(r1, other, n, "makespan"):
                print(f"  {other} {n}: not run")
                continue
            for k in ("ppl", "makespan"):
                print(f"  {n} robots, {other}, {k}: {interval(series(r1, 'camon', n, k), series(r1, other, n, k))}")
            msgs = {x: np.mean([r["comm"]["messages"] for (o, kk, _), r in r1.items() if o == x and kk == n])
                    for x in ("camon", other)}
            ratio = msgs["camon"] / msgs[other] if msgs[other] else float("nan")
            print(f"  {n} robots, coordination messages camon / {other}: {msgs['camon']:.1f} / {msgs[other]:.1f}"
                  f" ({ratio:.3f})")


def bars(r1: dict) -> None:
    print("R1: issue 36's bars on camon")
    m3, m6 = series(r1, "camon", 3, "makespan"), series(r1, "camon", 6, "makespan")
    if not m3 or not m6:
        print("  not run")
        return
    per_step = {}
    for n in (3, 6):
        rs, steps, coll, mates = step_totals(r1, "camon", n)
        per_step[n] = coll / steps
        print(f"  {n} robots: {len(rs)} episodes, makespan {np.mean([r['metrics']['makespan'] for r in rs]):.1f}, "
              f"success {np.mean([r['metrics']['success'] for r in rs]):.3f}, collisions per robot-step "
              f"{per_step[n]:.5f}, teammate collisions per 1000 robot-steps {1000 * mates / steps:.3f}")
    print(f"  collisions per robot-step, 6 over 3: {per_step[6] / per_step[3]:.2f}")
    print(f"  makespan(6) - 0.8 makespan(3): {interval(m6, m3, 0.8)}")


def large(r3: dict, before: dict) -> None:
    print("R3: large houses, 8 goals, 1500 steps")
    if not r3:
        print("  not run")
        return
    ls = {n: series(r3, "camon", n, "makespan") for n in (2, 4, 8)}
    for n, ms in ls.items():
        if ms:
            print(f"  {n}: {len(ms)} episodes, makespan {np.mean(list(ms.values())):.1f}, success "
                  f"{np.mean(list(series(r3, 'camon', n, 'success').values())):.3f}, after minus before "
                  f"{interval(ms, series(before, 'camon', n, 'makespan'))}")
    if all(ls.values()):
        print("  makespan(8) - 0.5 makespan(2):", interval(ls[8], ls[2], 0.5))
        print("  4 - 2:", interval(ls[4], ls[2]), " 8 - 4:", interval(ls[8], ls[4]))


def main() -> int:
    r1, r2, r3 = (episodes(HERE / f"{x}.tar.xz") for x in ("r1", "r2", "r3"))
    no_worse(r1, merged("medium.tar.xz", "orgs.tar.xz"), ("camon", "broadcast", "independent"), "R1, seeds 400-439")
    no_worse(r2, merged("after.tar.xz"), ("fixed-leader",), "R2, seeds 0-24")
    against(r1)
    bars(r1)
    large(r3, merged("large.tar.xz"))
    return 0


if __name__ == "__main__":
    sys.exit(main())
