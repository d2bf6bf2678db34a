"""The figures of PLAN.md from the archives beside this file:
`python docs/eval/paired/criteria.py` (from the repository root, in its
virtual environment). medium.tar.xz: seeds 1000-1059, medium houses, 4
goals, 500 steps, camon at 1, 3 and 6 robots, broadcast and independent
robots at 3 and 6; large.tar.xz: seeds 1100-1119, large houses, 8 goals,
1500 steps, camon at 2, 4 and 8. A run that did not happen has no
episodes, and its part says so."""

from __future__ import annotations

import sys
from pathlib import Path

from camon.tools.archive import (
    collision_ratio,
    episodes,
    interval,
    large_lines,
    message_ratio,
    series,
    size_summary,
    speedup_lines,
)

HERE = Path(__file__).parent


def one_task(eps: dict, sizes: tuple[int, ...]) -> None:
    """Every seed's goals at every size against its goals at the smallest."""
    goals = {(n, s): tuple(sorted(r["goals"])) for (o, n, s), r in eps.items() if o == "camon"}
    seeds = sorted({s for _, s in goals})
    same = [s for s in seeds if all((n, s) in goals for n in sizes)
            and len({goals[(n, s)] for n in sizes}) == 1]
    whole = [s for s in seeds if all((n, s) in goals for n in sizes)]
    print(f"  the same goals at {', '.join(map(str, sizes))} robots: {len(same)} of {len(whole)} seeds")


def collision_ratio_ci(eps: dict, a_n: int, b_n: int) -> str:
    """The 95% bootstrap interval of the b_n-over-a_n ratio of pooled
    collision rates (`camon.tools.archive.collision_ratio`)."""
    _, lo, hi, n = collision_ratio(eps, "camon", a_n, b_n)
    return f"[{lo:.2f}, {hi:.2f}] (n {n})"


def table(eps: dict, sizes: tuple[int, ...]) -> dict[int, float]:
    per_step = {}
    for n in sizes:
        line = size_summary(eps, "camon", n)
        if line is None:
            print(f"  camon {n}: not run")
            continue
        print(line[0])
        per_step[n] = line[1]
    return per_step


def medium(eps: dict) -> None:
    print("Seeds 1000-1059, medium houses, 4 goals, 500 steps")
    one_task(eps, (1, 3, 6))
    per_step = table(eps, (1, 3, 6))
    if 3 in per_step and 6 in per_step:
        print(f"  collisions per robot-step, 6 over 3: {per_step[6] / per_step[3]:.2f} "
              f"{collision_ratio_ci(eps, 3, 6)} (bar 1.5)")
    print("\n".join(speedup_lines(eps, "camon")))
    for other in ("broadcast", "independent"):
        for n in (3, 6):
            if not series(eps, other, n, "makespan"):
                print(f"  {other} {n}: not run")
                continue
            for k in ("ppl", "makespan"):
                print(f"  {n} robots, camon minus {other}, {k}: "
                      f"{interval(series(eps, 'camon', n, k), series(eps, other, n, k))}")
    line = message_ratio(eps)
    if line:
        print(line)


def large(eps: dict) -> None:
    print("Seeds 1100-1119, large houses, 8 goals, 1500 steps")
    one_task(eps, (2, 4, 8))
    table(eps, (2, 4, 8))
    print("\n".join(large_lines(eps)))


def main() -> int:
    for name, part in (("medium", medium), ("large", large)):
        eps = episodes(HERE / f"{name}.tar.xz")
        if not eps:
            eps = episodes(HERE / name)
        if eps:
            part(eps)
        else:
            print(f"{name}: not run")
    return 0


if __name__ == "__main__":
    sys.exit(main())
