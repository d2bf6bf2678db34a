"""The figures of PLAN.md from the archives beside this file:
`python docs/eval/mapshare/criteria.py` (from the repository root, in its
virtual environment). after.tar.xz: seeds 1200-1259 on the code with map
sharing; before.tar.xz: the same seeds on the code before it (5d4fbcd).
Medium houses, 4 goals, 500 steps. large.tar.xz: the addendum's run 6,
large houses, 8 goals, 1500 steps, seeds 1100-1119, paired with the same
seeds before map sharing (../paired/large.tar.xz). headings.tar.xz: the
second addendum's runs 7-9 (the teammates' headings summed), paired with
after.tar.xz and large.tar.xz. lookahead.tar.xz: the third addendum's
runs 10-13 (straight on when a turn gains nothing), every bar from its own
episodes, paired with after.tar.xz and large.tar.xz. fixedleader.tar.xz
and fixedleader_before.tar.xz: the fourth addendum's runs 14-17, the fixed
leader after and before map sharing. power31.tar.xz: the fifth addendum's
runs 18-19, camon at 1 and 3 robots on seeds 1300-1539. midterm.tar.xz:
the sixth addendum's runs 20-21 (no mid-term waypoint behind the robot),
camon and broadcast paired with after.tar.xz. power82.tar.xz: the seventh
addendum's runs 22-23, camon at 2, 8 and 4 robots on large houses, seeds
1540-1579. A run that did not happen has no episodes, and its part says
so."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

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
ORGS = ("camon", "broadcast", "independent")
SEEDS = 60  # 1200-1259


def load(name: str) -> dict:
    eps = episodes(HERE / f"{name}.tar.xz")
    return eps or episodes(HERE / name)


def table(eps: dict, org: str, sizes: tuple[int, ...], seeds: int = SEEDS) -> dict[int, float]:
    per_step = {}
    for n in sizes:
        line = size_summary(eps, org, n)
        if line is None:
            print(f"  {org} {n}: not run")
            continue
        rs = [r for (o, k, _), r in eps.items() if o == org and k == n]
        if len(rs) < seeds:
            print(f"  ({org} {n}: {len(rs)} of {seeds} seeds, stopped: not run under the plan, for information)")
        print(f"{line[0]}, PPL {np.mean([r['metrics']['ppl'] for r in rs]):.3f}, messages"
              f" {np.mean([r['comm']['messages'] for r in rs]):.1f}, map patches"
              f" {np.mean([r['comm'].get('maps', 0) for r in rs]):.0f}")
        per_step[n] = line[1]
    return per_step


def against(eps: dict, rivals: list[tuple[int, str, dict]]) -> None:
    """Camon minus another organization on PPL and makespan, paired by seed:
    for each (robots, organization, the episodes it is taken from) that ran."""
    for n, other, rival in rivals:
        if series(eps, "camon", n, "makespan") and series(rival, other, n, "makespan"):
            for k in ("ppl", "makespan"):
                print(f"  {n} robots, camon minus {other}, {k}: "
                      f"{interval(series(eps, 'camon', n, k), series(rival, other, n, k))}")


def after(eps: dict, title: str = "After (map sharing)") -> None:
    print(f"{title}, seeds 1200-1259, medium houses, 4 goals, 500 steps")
    per_step = table(eps, "camon", (1, 3, 6))
    if 3 in per_step and 6 in per_step:
        ratio, lo, hi, n = collision_ratio(eps, "camon", 3, 6)
        print(f"  collisions per robot-step, 6 over 3: {ratio:.2f} [{lo:.2f}, {hi:.2f}] (n {n}, bar 1.5)")
    print("\n".join(speedup_lines(eps, "camon")))
    for other in ("broadcast", "independent"):
        table(eps, other, (3, 6))
        against(eps, [(n, other, eps) for n in (3, 6)])
    line = message_ratio(eps)
    if line:
        print(line)


def each_org(new: dict, old: dict) -> None:
    """After minus before for every organization and team size both ran."""
    for org in ORGS:
        for n in (1, 3, 6):
            if series(new, org, n, "makespan") and series(old, org, n, "makespan"):
                for k in ("makespan", "ppl", "success"):
                    print(f"  {org} {n} robots, {k}: {interval(series(new, org, n, k), series(old, org, n, k))}")


def before_after(new: dict, old: dict) -> None:
    print("After minus before, paired by seed")
    each_org(new, old)
    print("Before, for reference")
    table(old, "camon", (1, 3, 6))
    print("\n".join(speedup_lines(old, "camon")))


def same_episodes(new: dict, old: dict, org: str, n: int, label: str) -> None:
    """A team whose patches reach nobody (a lone robot) or that puts none
    (independent robots) should have the same episodes before and after in
    all but the count of patches (metrics, finds, steps by cause, each
    robot's steps, path and finds)."""
    def what(r: dict) -> tuple:
        return (r["metrics"], r["found"], r["steps_by_cause"],
                [(a["steps"], a["path_length"], a["found"]) for a in r["agents"]])
    seeds = sorted(s for (o, k, s) in new if o == org and k == n and (org, n, s) in old)
    same = sum(what(new[(org, n, s)]) == what(old[(org, n, s)]) for s in seeds)
    print(f"{label} before and after: {same} of {len(seeds)} episodes the same")


def large() -> None:
    """The addendum's run 6: issue 36's large-house bars after, and after
    minus before at each team size."""
    print("Large houses, 8 goals, 1500 steps, seeds 1100-1119, after")
    new, old = load("large"), episodes(HERE.parent / "paired" / "large.tar.xz")
    if not new:
        print("  not run")
        return
    table(new, "camon", (2, 4, 8), seeds=20)
    print("\n".join(large_lines(new)))
    for n in (2, 4, 8):
        if series(new, "camon", n, "makespan") and series(old, "camon", n, "makespan"):
            print(f"  camon {n} robots, after minus before, makespan: "
                  f"{interval(series(new, 'camon', n, 'makespan'), series(old, 'camon', n, 'makespan'))}")


def headings() -> None:
    """The second addendum's runs 7-9: the bars with the new team episodes
    and the lone and two-robot ones of before (with no teammate or one, the
    cost is what it was: the runs that check it), and after minus before."""
    new, old, big_old = load("headings"), load("after"), load("large")
    print("Second addendum: the teammates' headings summed (runs 7-9)")
    if not new:
        print("  not run")
        return
    same_episodes(new, old, "camon", 1, "  A lone robot")
    same_episodes(new, big_old, "camon", 2, "  Two robots, large houses,")
    medium = {k: r for k, r in new.items() if r["config"]["house"] == "medium"}
    large_new = {k: r for k, r in new.items() if r["config"]["house"] == "large"}
    team = {**{k: r for k, r in old.items() if k[0] == "camon" and k[1] == 1}, **medium}
    per_step = table(team, "camon", (1, 3, 6))
    if 3 in per_step and 6 in per_step:
        ratio, lo, hi, n = collision_ratio(team, "camon", 3, 6)
        print(f"  collisions per robot-step, 6 over 3: {ratio:.2f} [{lo:.2f}, {hi:.2f}] (n {n}, bar 1.5)")
    print("\n".join(speedup_lines(team, "camon")))
    for org, n in (("camon", 3), ("camon", 6), ("broadcast", 6)):
        if series(medium, org, n, "makespan"):
            table(medium, org, (n,), seeds=SEEDS if org == "camon" else 20)
            for k in ("makespan", "ppl", "success"):
                print(f"  {org} {n} robots, after minus before, {k}: "
                      f"{interval(series(medium, org, n, k), series(old, org, n, k))}")
    # Independent robots hear no traffic, so their episodes of before stand;
    # broadcast's change too, so camon is set against the 20 seeds of run 9.
    against(medium, [(3, "independent", old), (6, "independent", old), (6, "broadcast", medium)])
    line = message_ratio(medium)
    if line:
        print(line)
    if large_new:
        both = {**{k: r for k, r in big_old.items() if k[1] == 2}, **large_new}
        table(both, "camon", (2, 4, 8), seeds=20)
        print("\n".join(large_lines(both)))
        for n in (4, 8):
            if series(large_new, "camon", n, "makespan"):
                print(f"  camon {n} robots, large, after minus before, makespan: "
                      f"{interval(series(large_new, 'camon', n, 'makespan'), series(big_old, 'camon', n, 'makespan'))}")


def lookahead() -> None:
    """The third addendum's runs 10-13 (straight on when a turn gains
    nothing): every bar from the new episodes alone, since the change
    reaches every robot, and after minus before for each run."""
    new, old, big_old = load("lookahead"), load("after"), load("large")
    print("Third addendum: straight on when a turn gains nothing (runs 10-13)")
    if not new:
        print("  not run")
        return
    medium = {k: r for k, r in new.items() if r["config"]["house"] == "medium"}
    large_new = {k: r for k, r in new.items() if r["config"]["house"] == "large"}
    after(medium, "  The bars after")
    print("  After minus before, paired by seed")
    each_org(medium, old)
    if large_new:
        table(large_new, "camon", (2, 4, 8), seeds=20)
        print("\n".join(large_lines(large_new)))
        for n in (2, 4, 8):
            if series(large_new, "camon", n, "makespan"):
                print(f"  camon {n} robots, large, after minus before, makespan: "
                      f"{interval(series(large_new, 'camon', n, 'makespan'), series(big_old, 'camon', n, 'makespan'))}")
    else:
        print("  large houses: not run")


def fixed_leader() -> None:
    """The fourth addendum's runs 14-17: the fixed leader after minus before
    map sharing (the 'no organization gets worse' bar), and against camon's
    episodes of after.tar.xz on the same seeds, for information."""
    new, old, camon = load("fixedleader"), load("fixedleader_before"), load("after")
    print("Fourth addendum: fixed-leader before and after (runs 14-17)")
    if not new and not old:
        print("  not run")
        return
    for eps, when in ((new, "after"), (old, "before")):
        for n in (3, 6):
            if not series(eps, "fixed-leader", n, "makespan"):
                print(f"  fixed-leader {n} robots, {when}: not run")
                continue
            rs = [r for (o, k, _), r in eps.items() if o == "fixed-leader" and k == n]
            print(f"  fixed-leader {n} robots, {when}: {len(rs)} episodes, makespan "
                  f"{np.mean([r['metrics']['makespan'] for r in rs]):.1f}, success "
                  f"{np.mean([r['metrics']['success'] for r in rs]):.3f}, PPL "
                  f"{np.mean([r['metrics']['ppl'] for r in rs]):.3f}, messages "
                  f"{np.mean([r['comm']['messages'] for r in rs]):.1f}")
    for n in (3, 6):
        if series(new, "fixed-leader", n, "makespan") and series(old, "fixed-leader", n, "makespan"):
            for k in ("makespan", "ppl", "success"):
                print(f"  fixed-leader {n} robots, after minus before, {k}: "
                      f"{interval(series(new, 'fixed-leader', n, k), series(old, 'fixed-leader', n, k))}")
        if series(new, "fixed-leader", n, "makespan"):
            for k in ("makespan", "ppl"):
                print(f"  {n} robots, camon minus fixed-leader, {k}: "
                      f"{interval(series(camon, 'camon', n, k), series(new, 'fixed-leader', n, k))}")


def power31() -> None:
    """The fifth addendum's runs 18-19: the 3/1 speed-up bar on 240 new
    seeds, the code unchanged."""
    eps = load("power31")
    print("Fifth addendum: the speed-up 3/1 on seeds 1300-1539 (runs 18-19)")
    if not eps:
        print("  not run")
        return
    table(eps, "camon", (1, 3), seeds=240)
    print("\n".join(speedup_lines(eps, "camon", (1, 3), ((3, 1, 0.55),))))


def midterm() -> None:
    """The sixth addendum's runs 20-21 (no mid-term waypoint behind the
    robot): the bars these runs measure, from their own episodes, and after
    minus before for each run. Independent robots and the large houses were
    not part of the test."""
    new, old = load("midterm"), load("after")
    print("Sixth addendum: no mid-term waypoint behind the robot (runs 20-21)")
    if not new:
        print("  not run")
        return
    after(new, "  The bars after")
    print("  After minus before, paired by seed")
    each_org(new, old)
    print("  independent robots, large houses: not run")


def power82() -> None:
    """The seventh addendum's runs 22-23: the large-house bars on seeds
    1540-1579 alone (the test), then pooled with 1100-1119 (not the test)."""
    eps = load("power82")
    print("Seventh addendum: the large-house bars on seeds 1540-1579 (runs 22-23)")
    if not eps:
        print("  not run")
        return
    for n in (2, 4, 8):
        if len(series(eps, "camon", n, "makespan")) not in (0, 40):
            print(f"  (camon {n}: {len(series(eps, 'camon', n, 'makespan'))} of 40 seeds: not the test)")
    print("\n".join(large_lines(eps)))
    print("  Pooled with seeds 1100-1119 (60 seeds; not the test: those 20 were seen first)")
    print("\n".join(large_lines({**load("large"), **eps})))


def find_times(r: dict) -> list[float]:
    """The rounds at which the team found its first, second, ... goal (the
    makespan for one not found)."""
    first: dict[str, float] = {}
    for a in r["agents"]:
        for goal, t in a["found_rounds"].items():
            first[goal] = min(first.get(goal, np.inf), t)
    times = sorted(first.values())
    return (times + [r["metrics"]["makespan"]] * len(r["goals"]))[:len(r["goals"])]


def find_gaps() -> None:
    """Where 6 robots lose the 6/3 bar: the rounds to the team's first find
    and between finds, at 3 and 6 robots on after.tar.xz, with 6 − 3 and
    6 − 0.8 × 3 paired by seed (analysis of runs already made, not a test),
    and the same on seeds 0-49 (../seeds0-49/)."""
    for name, eps in (("after.tar.xz", load("after")),
                      ("../seeds0-49/episodes.tar.xz", episodes(HERE.parent / "seeds0-49" / "episodes.tar.xz"))):
        print(f"Rounds to each find, 3 and 6 robots ({name})")
        _find_gaps(eps)


def _find_gaps(eps: dict) -> None:
    for org in ("camon", "broadcast"):
        f = {n: {s: find_times(r) for (o, k, s), r in eps.items() if o == org and k == n} for n in (3, 6)}
        for j, name in enumerate(("first find", "to the second", "to the third", "to the fourth")):
            gap = {n: {s: t[j] - (t[j - 1] if j else 0.0) for s, t in f[n].items()} for n in (3, 6)}
            if not gap[3] or not gap[6]:
                continue
            print(f"  {org} {name}: 3 robots {np.mean(list(gap[3].values())):.1f}, 6 robots "
                  f"{np.mean(list(gap[6].values())):.1f}; 6 - 3 {interval(gap[6], gap[3])}; "
                  f"6 - 0.8 x 3 {interval(gap[6], gap[3], 0.8)}")


def oracle() -> None:
    """The speed-up bars with the oracle's T* (the least makespan of a team
    that knows where every goal is, sim_server/oracle.py) in place of the
    makespan: what the houses allow, whatever the robots do."""
    med, big = load("after"), load("large")
    print("The bars on the oracle's T* (the same seeds and houses)")
    for eps, a, b, f in ((med, 3, 1, 0.55), (med, 6, 3, 0.8), (big, 8, 2, 0.5)):
        if series(eps, "camon", a, "t_star") and series(eps, "camon", b, "t_star"):
            print(f"  T*({a}) - {f} T*({b}): "
                  f"{interval(series(eps, 'camon', a, 't_star'), series(eps, 'camon', b, 't_star'), f)}")


def main() -> int:
    new, old = load("after"), load("before")
    if not new:
        print("after: not run")
        return 0
    after(new)
    if old:
        before_after(new, old)
        same_episodes(new, old, "camon", 1, "A lone robot")
        same_episodes(new, old, "independent", 3, "Independent robots, 3")
    else:
        print("before: not run")
    large()
    headings()
    lookahead()
    fixed_leader()
    power31()
    midterm()
    power82()
    find_gaps()
    oracle()
    return 0


if __name__ == "__main__":
    sys.exit(main())
