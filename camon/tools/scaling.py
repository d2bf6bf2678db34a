"""How a team's speed grows with its size, for `camon eval --agents
1,2,3,4,6,8`: per organization, the speed-up makespan(smallest) /
makespan(N) on the seeds both sizes have (the same seeds at every size, so
the comparison is paired), with a 95% percentile-bootstrap interval over
those seeds, and the paired makespan difference; where the robot-steps go
(`camon.tools.steps`); and a plot of makespan against team size with the
ideal 1/N line and the oracle's T*."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from camon.protocol import STEP_CAUSES
from camon.tools.paired import N_BOOT, paired

Series = dict[str, dict[int, float]]


def speedup(ref: dict[int, float], mine: dict[int, float], seed: int = 0, n_boot: int = N_BOOT) -> dict | None:
    """makespan(ref) / makespan(mine) as a ratio of means over the seeds
    both have, with its bootstrap interval (seeds resampled together, a
    fixed generator), and the paired difference mine - ref; None without a
    common seed."""
    common = sorted(set(ref) & set(mine))
    if not common:
        return None
    a, b = np.array([ref[s] for s in common], float), np.array([mine[s] for s in common], float)
    ratio = float(a.mean() / b.mean()) if b.mean() > 0 else float("inf")
    if len(common) > 1:
        idx = np.random.default_rng(seed).integers(0, len(common), (n_boot, len(common)))
        lo, hi = np.percentile(a[idx].mean(axis=1) / np.maximum(b[idx].mean(axis=1), 1e-9), [2.5, 97.5])
    else:
        lo = hi = ratio
    return {"speedup": round(ratio, 4), "ci95": [round(float(lo), 4), round(float(hi), 4)], "n": len(common),
            "difference": paired(b.tolist(), a.tolist(), seed=seed).as_dict()}


def speedups(data: dict[tuple[str, int], tuple[list[int], Series]]) -> list[dict]:
    """Per organization and size above its smallest: the speed-up over the smallest size evaluated."""
    out = []
    for org in dict.fromkeys(o for o, _ in data):
        sizes = sorted(n for o, n in data if o == org)
        ref = sizes[0]
        for n in sizes[1:]:
            s = speedup(data[(org, ref)][1].get("makespan", {}), data[(org, n)][1].get("makespan", {}))
            if s is not None:
                out.append({"organization": org, "agents": n, "reference": ref, "ideal": n / ref, **s})
    return out


def cause_series(got: list[tuple[int, Any]]) -> Series:
    """Each seed's robot-steps by cause and in all, for the results that count them."""
    counted = [(s, r) for s, r in got if r.steps_by_cause]
    series: Series = {f"cause_{c}": {s: float(r.steps_by_cause.get(c, 0)) for s, r in counted} for c in STEP_CAUSES}
    series["robot_steps"] = {s: float(sum(r.steps_by_cause.values())) for s, r in counted}
    return series


def steps_markdown(rows: list[dict]) -> list[str]:
    """Where the robot-steps go, a row per organization and size."""
    from camon.tools.steps import CAUSE_LABELS

    counted = [r for r in rows if r.get("robot_steps")]
    if not counted:
        return []
    causes = [c for c in STEP_CAUSES if any(r.get(f"cause_{c}") for r in counted)]
    out = ["", "## Where the steps go", "",
           "Each cause's share of the team's robot-steps (mean over episodes of the counts; "
           + "; ".join(f"{c}: {CAUSE_LABELS[c]}" for c in causes)
           + "), and the teammate collisions per 1,000 robot-steps.", "",
           "| organization | robots | robot-steps | " + " | ".join(causes) + " | teammate collisions / 1000 |",
           "|---|---:|---:|" + "---:|" * (len(causes) + 1)]
    for r in counted:
        n = r["robot_steps"]
        tc = r.get("teammate_collisions")
        out.append(f"| {r['organization']} | {r['agents']} | {n:.0f} | "
                   + " | ".join(f"{100 * (r.get(f'cause_{c}') or 0) / n:.1f}%" for c in causes)
                   + f" | {'-' if tc is None else f'{1000 * tc / n:.2f}'} |")
    return out


def speedup_markdown(table: list[dict]) -> list[str]:
    if not table:
        return []
    out = ["", "## Speed-up with team size", "",
           "makespan(smallest size) / makespan(N), a ratio of means over the seeds both sizes ran, with its 95% "
           "bootstrap interval; the ideal is N / smallest. The makespan difference is N minus the smallest "
           "size, paired by seed, with its 95% bootstrap interval and Wilcoxon p.", "",
           "| organization | robots | against | pairs | speed-up | ideal | makespan difference (rounds) |",
           "|---|---:|---:|---:|---:|---:|---:|"]
    for s in table:
        d = s["difference"]
        p = "-" if d["p"] is None else f"{d['p']:.3f}"
        out.append(f"| {s['organization']} | {s['agents']} | {s['reference']} | {s['n']} | {s['speedup']:.2f} "
                   f"[{s['ci95'][0]:.2f}, {s['ci95'][1]:.2f}] | {s['ideal']:.2f} | "
                   f"{d['delta']:+.1f} [{d['ci95'][0]:+.1f}, {d['ci95'][1]:+.1f}] p {p} |")
    return out


def plot_scaling(rows: list[dict], root: Path, plt) -> list[str]:
    """Makespan against team size per organization, each with its ideal
    (the smallest size's makespan times smallest / N), and the oracle's T*."""
    sizes = sorted({r["agents"] for r in rows})
    if len(sizes) < 2:
        return []
    fig, ax = plt.subplots(figsize=(5.5, 3.6), dpi=110)
    for i, org in enumerate(dict.fromkeys(r["organization"] for r in rows)):
        pts = sorted((r["agents"], r["makespan"]) for r in rows if r["organization"] == org
                     and r.get("makespan") is not None)
        if not pts:
            continue
        line = ax.plot([n for n, _ in pts], [m for _, m in pts], marker="o", label=org)[0]
        n0, m0 = pts[0]
        ax.plot(sizes, [m0 * n0 / n for n in sizes], linestyle=":", color=line.get_color(), linewidth=1,
                label="ideal 1/N" if i == 0 else None)
    t_star = sorted({(r["agents"], r["t_star"]) for r in rows if r.get("t_star") is not None})
    if t_star:
        by_n: dict[int, list[float]] = {}
        for n, t in t_star:
            by_n.setdefault(n, []).append(t)
        ax.plot(sorted(by_n), [float(np.mean(by_n[n])) for n in sorted(by_n)], color="k", linestyle="--",
                label="oracle T*")
    ax.set_xlabel("robots")
    ax.set_ylabel("makespan (rounds)")
    ax.set_xticks(sizes)
    ax.set_title("Makespan by team size (mean over seeds)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    path = root / "scaling.png"
    fig.savefig(path)
    plt.close(fig)
    return [str(path)]
