"""`camon eval`'s table and plots, from the episode files alone: one row per
organization and team size (means and spreads), paired differences against
a baseline row seed by seed (`camon.tools.paired`), DIR/table.md,
DIR/table.json and the PNG plots."""

from __future__ import annotations

import json
import os
import statistics
from dataclasses import asdict
from pathlib import Path
from typing import Any

from camon.tools.config import GREEDY, EvalConfig
from camon.tools.result import EpisodeResult
from camon.tools.scaling import cause_series, plot_scaling, speedup_markdown, speedups, steps_markdown

METRICS = ("success", "progress", "spl", "ppl", "ppl_multion", "makespan", "time_spl", "collisions",
           "teammate_collisions", "t_star")


def episode_name(org: str, agents: int, seed: int) -> str:
    return f"{org}-{agents}r-seed{seed}"


def write_atomic(path: Path, data: dict[str, Any]) -> None:
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps(data, indent=1))
    os.replace(tmp, path)


def load_result(path: Path) -> EpisodeResult | None:
    """An episode's result, typed; None for none yet, a failed episode's
    record (run again), or a file that is not a result of this version."""
    try:
        return EpisodeResult.load(path)
    except (OSError, ValueError):
        return None


def _mean_sd(xs: list[float]) -> tuple[float | None, float | None]:
    if not xs:
        return None, None
    return statistics.fmean(xs), (statistics.stdev(xs) if len(xs) > 1 else 0.0)


def _by_seed(cfg: EvalConfig, org: str, n: int) -> tuple[list[int], dict[str, dict[int, float]]]:
    """The seeds with a result, and each figure's value by seed (a metric an
    older result file lacks is absent for that seed, never a zero)."""
    eps = Path(cfg.out) / "episodes"
    got = [(s, r) for s in cfg.seeds if (r := load_result(eps / f"{episode_name(org, n, s)}.json")) is not None]
    series: dict[str, dict[int, float]] = {
        k: {s: float(r.metrics[k]) for s, r in got if k in r.metrics} for k in (*METRICS, "steps")}
    series["messages"] = {s: float(r.comm.messages) for s, r in got}
    series["messages_per_consultation"] = {s: float(r.comm.messages_per_consultation) for s, r in got
                                           if r.comm.messages_per_consultation is not None}
    # Language-model cost (prompt and answer tokens, o200k_base); older results have none.
    series["tokens"] = {s: float(r.llm["tokens"]) for s, r in got if r.llm}
    series["tokens_per_decision"] = {s: float(r.llm["tokens_per_decision"]) for s, r in got
                                     if r.llm and r.llm.get("tokens_per_decision") is not None}
    series["llm_calls"] = {s: float(r.llm["calls"]) for s, r in got if r.llm}
    series["wall_s"] = {s: r.wall_s for s, r in got}
    series["in_process"] = {s: float(bool(r.config.get("in_process"))) for s, r in got}
    series.update(cause_series(got))
    return [s for s, _ in got], series


def aggregate(cfg: EvalConfig) -> list[dict]:
    """One row per organization and team size from the episode files; with a
    baseline, each other row's paired differences against it (`paired`)."""
    from camon.tools.paired import PAIRED_METRICS, paired

    rows: list[dict[str, Any]] = []
    data = {}
    for org in [*cfg.organizations, *([GREEDY] if cfg.greedy else [])]:
        for n in cfg.agents:
            seeds, series = data[(org, n)] = _by_seed(cfg, org, n)
            row: dict[str, Any] = {"organization": org, "agents": n, "episodes": len(seeds), "seeds": seeds}
            for k, by_seed in series.items():
                m, sd = _mean_sd(list(by_seed.values()))
                row[k] = None if m is None else round(m, 4)
                row[f"{k}_sd"] = None if sd is None else round(sd, 4)
            rows.append(row)
    scaling = speedups(data)
    for row in rows:
        row["speedup"] = next((s for s in scaling if (s["organization"], s["agents"]) == (row["organization"],
                                                                                         row["agents"])), None)
    base = cfg.baseline_org
    for row in rows:
        if base is None or row["organization"] == base or (base, row["agents"]) not in data:
            continue
        mine, theirs = data[(row["organization"], row["agents"])][1], data[(base, row["agents"])][1]
        row["paired"] = {}
        for k in PAIRED_METRICS:
            common = sorted(set(mine.get(k, {})) & set(theirs.get(k, {})))
            if common:
                c = paired([mine[k][s] for s in common], [theirs[k][s] for s in common])
                row["paired"][k] = c.as_dict()
    return rows


def write_table(cfg: EvalConfig) -> dict:
    root = Path(cfg.out)
    rows = aggregate(cfg)
    table = {"config": asdict(cfg), "baseline": cfg.baseline_org, "rows": rows}
    write_atomic(root / "table.json", table)
    (root / "table.md").write_text(markdown(rows, cfg))
    table["plots"] = plot(rows, cfg, root)
    return table


def _cell(row: dict, k: str, digits: int) -> str:
    if row.get(k) is None:
        return "-"
    return f"{row[k]:.{digits}f} ± {row[f'{k}_sd']:.{digits}f}"


def markdown(rows: list[dict], cfg: EvalConfig) -> str:
    lines = [f"# camon eval: {len(cfg.seeds)} seeds, {cfg.house} houses, {cfg.goals} goals, {cfg.max_steps} steps, "
             f"planner {cfg.planner}", "",
             "Mean ± standard deviation over seeds. `greedy`: the greedy frontier explorer, each robot on its "
             "own with nothing on the wire (in process).", "",
             "Metrics as defined in docs/metrics.md: PPL counts the whole path, PPL (MultiON) the path up to "
             "the last find; makespan is in rounds, time SPL = success * T* / max(T*, makespan); collisions: "
             "the team's bumps an episode (walls, furniture, teammates); tokens: the language-model prompt and "
             "answer tokens of an episode (o200k_base, every planner call; docs/models.md), and per decision "
             "(a robot's proposal).", "",
             *_in_process_line(rows),
             "| organization | robots | episodes | success | progress | SPL | PPL | PPL (MultiON) | makespan | "
             "time SPL | messages | msgs/consultation | collisions | tokens | tokens/decision |",
             "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for r in rows:
        lines.append(f"| {r['organization']} | {r['agents']} | {r['episodes']} | {_cell(r, 'success', 3)} | "
                     f"{_cell(r, 'progress', 3)} | {_cell(r, 'spl', 3)} | {_cell(r, 'ppl', 3)} | "
                     f"{_cell(r, 'ppl_multion', 3)} | {_cell(r, 'makespan', 1)} | {_cell(r, 'time_spl', 3)} | "
                     f"{_cell(r, 'messages', 1)} | {_cell(r, 'messages_per_consultation', 2)} | "
                     f"{_cell(r, 'collisions', 1)} | {_cell(r, 'tokens', 0)} | {_cell(r, 'tokens_per_decision', 0)} |")
    scaling = [r["speedup"] for r in rows if r.get("speedup")]
    return "\n".join(lines + speedup_markdown(scaling) + steps_markdown(rows) + paired_markdown(rows, cfg)) + "\n"


def _in_process_line(rows: list[dict]) -> list[str]:
    """Which team rows ran in one process (`--in-process`), which gives the
    real runs' results: said, so that a reader knows what ran how."""
    mixed = [f"{r['organization']} {r['agents']} robots ({round(r['in_process'] * r['episodes'])} of "
             f"{r['episodes']})" for r in rows if r["organization"] != GREEDY and r.get("in_process")]
    if not mixed:
        return []
    return [f"Team episodes run in one process over the in-process bus (`--in-process`, the same results as a "
            f"real `camon run`): {', '.join(mixed)}; the others are real runs.", ""]


def paired_markdown(rows: list[dict], cfg: EvalConfig) -> list[str]:
    """The paired differences against the baseline, and in words the ones that are significant."""
    from camon.tools.paired import LABELS, Paired, digits, sentence

    base = cfg.baseline_org
    compared = [r for r in rows if r.get("paired")]
    if base is None or not compared:
        return ["", f"No paired comparison: {'no baseline was evaluated' if base is None else 'no pairs yet'}."]
    shown = ("progress", "spl", "ppl", "makespan", "messages", "tokens", "tokens_per_decision")
    costs = ("messages", "tokens", "tokens_per_decision")
    out = ["", f"## Paired differences against {base}", "",
           f"Each row minus {base} on the same seeds: the mean difference [95% bootstrap interval], and the "
           "Wilcoxon signed-rank p-value; each comparison at the 5% level on its own, not corrected for how "
           "many the table makes.", "",
           "| organization | robots | pairs | " + " | ".join(LABELS[k] for k in shown) + " |",
           "|---|---:|---:|" + "---:|" * len(shown)]
    said, unresolved = [], []
    for r in compared:
        cells = []
        for k in shown:
            c = r["paired"].get(k)
            if c is None:
                cells.append("-")
                continue
            d = digits(k)
            p = "-" if c["p"] is None else f"{c['p']:.3f}"
            cells.append(f"{c['delta']:+.{d}f} [{c['ci95'][0]:+.{d}f}, {c['ci95'][1]:+.{d}f}] p {p}")
        n = max((c["n"] for c in r["paired"].values()), default=0)
        out.append(f"| {r['organization']} | {r['agents']} | {n} | " + " | ".join(cells) + " |")
        for k, c in r["paired"].items():
            pc = Paired(c["delta"], c["ci95"][0], c["ci95"][1], c["p"], c["n"])
            if pc.significant:
                said.append(sentence(r["organization"], base, r["agents"], k, pc))
            elif k in shown and k not in costs and c.get("pairs_for_power"):
                unresolved.append(_unresolved(r, base, k, c))
    out += ["", "Significant at the 5% level:" if said else
            "No difference is significant at the 5% level: on these seeds, the organizations cannot be told "
            "apart from the baseline.", ""]
    out += [f"- {x}" for x in said]
    if unresolved:
        out += ["", "Not significant, with the pairs that would detect a difference of the size measured with 80% "
                "power (normal approximation with the measured standard deviation; for fixing the seeds of the "
                "next evaluation in advance, not a test of these):", ""]
        out += [f"- {x}" for x in unresolved]
    return out


def _unresolved(row: dict, base: str, metric: str, c: dict) -> str:
    from camon.tools.paired import LABELS, digits

    d = digits(metric)
    return (f"{row['organization']} against {base}, {row['agents']} robots, {LABELS[metric]}: "
            f"{c['delta']:+.{d}f} (sd {c['sd']:.{d}f}, {c['n']} pairs): about {c['pairs_for_power']} pairs.")


def plot(rows: list[dict], cfg: EvalConfig, root: Path) -> list[str]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    paths = []
    figures = [("progress", "Progress"), ("ppl", "PPL"), ("makespan", "Makespan (rounds)"),
               ("messages", "Messages per episode")]
    if any(r.get("tokens") is not None for r in rows):  # results from before token counting have none
        figures.append(("tokens", "Tokens per episode"))
    for key, label in figures:
        fig, ax = plt.subplots(figsize=(5.5, 3.6), dpi=110)
        orgs = list(dict.fromkeys(r["organization"] for r in rows))
        sizes = sorted(set(cfg.agents))
        # Side by side rather than on top of each other: a small shift per organization.
        dx = 0.06 * (min(b - a for a, b in zip(sizes, sizes[1:], strict=False)) if len(sizes) > 1 else 1.0)
        for i, name in enumerate(orgs):
            pts = [r for r in rows if r["organization"] == name and r.get(key) is not None]
            if not pts:
                continue
            shift = (i - (len(orgs) - 1) / 2) * dx
            ax.errorbar([r["agents"] + shift for r in pts], [r[key] for r in pts],
                        yerr=[r[f"{key}_sd"] for r in pts],
                        marker="o", capsize=3, label=name, linestyle="--" if name == GREEDY else "-")
        paths.append(_finish(plt, fig, ax, label, sorted(set(cfg.agents)),
                             f"{label} by team size ({len(cfg.seeds)} seeds, ± 1 sd)", root / f"{key}.png"))
    return paths + plot_scaling(rows, root, plt) + _plot_paired(rows, cfg, root, plt)


def _finish(plt, fig, ax, ylabel: str, sizes: list[int], title: str, path: Path) -> str:
    ax.set_xlabel("robots")
    ax.set_ylabel(ylabel)
    ax.set_xticks(sizes)
    ax.set_title(title)
    ax.grid(alpha=0.3)
    if ax.get_legend_handles_labels()[0]:  # an empty figure says so by having no legend
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return str(path)


def _plot_paired(rows: list[dict], cfg: EvalConfig, root: Path, plt) -> list[str]:
    """Each organization's paired difference against the baseline by team
    size, with its 95% bootstrap interval as the error bar."""
    from camon.tools.paired import LABELS

    compared = [r for r in rows if r.get("paired")]
    if not compared:
        return []
    paths = []
    sizes = sorted(set(cfg.agents))
    dx = 0.06 * (min(b - a for a, b in zip(sizes, sizes[1:], strict=False)) if len(sizes) > 1 else 1.0)
    orgs = list(dict.fromkeys(r["organization"] for r in compared))
    for key in ("spl", "ppl", "makespan", "progress"):
        fig, ax = plt.subplots(figsize=(5.5, 3.6), dpi=110)
        for i, org in enumerate(orgs):
            pts = [(r["agents"], r["paired"][key]) for r in compared if r["organization"] == org and key in r["paired"]]
            if not pts:
                continue
            shift = (i - (len(orgs) - 1) / 2) * dx
            ax.errorbar([n + shift for n, _ in pts], [c["delta"] for _, c in pts],
                        yerr=[[c["delta"] - c["ci95"][0] for _, c in pts], [c["ci95"][1] - c["delta"] for _, c in pts]],
                        marker="o", capsize=3, label=org, linestyle="none")
        ax.axhline(0.0, color="0.4", linewidth=0.8)
        paths.append(_finish(plt, fig, ax, f"{LABELS[key]} minus {cfg.baseline_org}", sizes,
                             f"Paired difference in {LABELS[key]} ({len(cfg.seeds)} seeds, 95% CI)",
                             root / f"paired_{key}.png"))
    return paths
