"""The result of `camon run`: the JSON it writes (metrics, communication,
the leader timeline, chaos, invariants) and the table it prints."""

from __future__ import annotations

import json
import os
import time
from dataclasses import asdict

from camon.protocol import lock_violations
from camon.tools.result import AgentResult, Ask, Comm, EpisodeResult, Invariants, Leader
from camon.tools.steps import ordered_causes, steps_table, team_causes

SERVED_OUTCOMES = ("leader", "recovered", "self", "superseded", "broadcast")
# What the result JSON carries from the simulator's score (docs/metrics.md).
RESULT_METRICS = ("success", "progress", "spl", "ppl", "ppl_multion", "makespan", "time_spl", "l_star", "t_star",
                  "steps", "path_length", "collisions", "teammate_collisions", "failed_found")


def _percentiles(values: list[float]) -> dict:
    import numpy as np

    if not values:
        return {"p50": None, "p95": None, "p99": None, "count": 0}
    a = np.asarray(values)
    return {"p50": round(float(np.percentile(a, 50)), 3), "p95": round(float(np.percentile(a, 95)), 3),
            "p99": round(float(np.percentile(a, 99)), 3), "count": int(a.size)}


TEAM_KINDS = ("ask", "ask_reply", "leader_ask", "leader_ask_reply", "recover_ask", "recover_ask_reply",
              "direct_ask", "direct_ask_reply", "broadcast_ask", "broadcast_ask_reply", "claim", "interrupt",
              "status_get", "status_get_reply", "status", "status_reply", "finding")
# A consultation's own messages: the request, the replies and the handoff's
# claim (interrupts, findings and status gets are counted on their own).
CONSULT_KINDS = tuple(k for k in TEAM_KINDS if k not in ("interrupt", "finding") and not k.startswith("status"))


def llm_summary(by_kind: dict, decisions: int) -> dict:
    """The language-model cost of a robot or a team: calls and tokens, by kind
    and in all, and per decision (a decision is a robot's proposal: every
    decision of every organization starts with one). The server's own `usage`
    figures, where it sent them, are beside the counted ones."""
    from camon.planning.tokens import total

    t = total(by_kind)
    tokens = t.prompt_tokens + t.completion_tokens
    return {"calls": t.calls, "prompt_tokens": t.prompt_tokens, "completion_tokens": t.completion_tokens,
            "tokens": tokens, "decisions": decisions,
            "tokens_per_decision": round(tokens / decisions, 1) if decisions else None,
            "usage": {"calls": t.usage_calls, "prompt_tokens": t.usage_prompt_tokens,
                      "completion_tokens": t.usage_completion_tokens},
            "shortened": t.shortened, "over_budget": t.over_budget,
            "by_kind": {k: {"calls": c.calls, "prompt_tokens": c.prompt_tokens,
                            "completion_tokens": c.completion_tokens, "usage_prompt_tokens": c.usage_prompt_tokens,
                            "usage_completion_tokens": c.usage_completion_tokens}
                        for k, c in sorted(by_kind.items())},
            "encoding": "o200k_base"}


def _decisions(by_kind: dict) -> int:
    c = by_kind.get("proposal")
    return c.calls if c is not None else 0


def result_of(cfg, info, last, group, watch, chaos: list[dict], log_dir: str, t0: float) -> EpisodeResult:
    """The result JSON of a finished episode, from the last score and what the watch saw."""
    tel = dict(watch.telemetry)
    asks = {k: list(v) for k, v in watch.asks.items()}
    claims = list(watch.claims)
    wire_msgs, wire_bytes = dict(watch.messages), dict(watch.bytes)
    all_asks = [a for v in asks.values() for a in v]
    # Team messages as each robot's bus counted them at its wire boundary
    # (queries and replies are not seen by a subscriber).
    sent: dict[str, int] = {}
    sent_bytes: dict[str, int] = {}
    for t in tel.values():
        for k, n in t.sent.items():
            sent[k] = sent.get(k, 0) + n
        for k, n in t.sent_bytes.items():
            sent_bytes[k] = sent_bytes.get(k, 0) + n
    team_msgs = sum(n for k, n in sent.items() if k in TEAM_KINDS)
    consultations = sum(t.asks for t in tel.values())
    # The bootstrap (the first claim; status gets, should a tool send any)
    # is paid once, not per consultation. A consultation's own messages are the request, the
    # replies and the handoff's claim; interrupts (the leader's directives to
    # others) and findings (a find or sighting told to the team) are counted
    # on their own.
    bootstrap = sum(n for k, n in sent.items() if k.startswith("status")) + (1 if claims else 0)
    consult_msgs = sum(n for k, n in sent.items() if k in CONSULT_KINDS) - (1 if claims else 0)
    interrupts = sent.get("interrupt", 0)
    # A leader deciding for itself sends nothing: that is the point of the
    # migrating lead, but it is also shown apart, per decision that did go
    # to another robot, so that nothing hides behind free decisions.
    remote = sum(1 for a in all_asks if a[2] != "self")
    leaders = []
    seen = set()
    holders: dict[int, set] = {}
    double = 0
    forged = forged_claims([c for _, c in claims], cfg.agents)
    for ts, c in sorted(claims, key=lambda tc: (tc[1].epoch, tc[0])):
        if (c.epoch, c.holder) in forged:
            continue
        holders.setdefault(c.epoch, set()).add(c.holder)
        if c.state is not None:
            d, f = lock_violations(c.state)
            double += d + f
        if (c.epoch, c.holder) not in seen:
            seen.add((c.epoch, c.holder))
            leaders.append(Leader(epoch=c.epoch, holder=c.holder, chain=list(c.chain), round=c.round,
                                  t=round(ts, 3), why=c.why))
    for entry in chaos:
        after = sorted(a for a in all_asks if a[0] >= entry["t"])
        entry["next_ask_ms"] = round(after[0][1], 2) if after else None
        entry["next_ask_outcome"] = after[0][2] if after else None
        # From the chaos to the end of the first decision the team served after it.
        served = sorted(a[0] + a[1] / 1000 for a in all_asks
                        if a[2] in SERVED_OUTCOMES and a[0] + a[1] / 1000 >= entry["t"])
        entry["first_served_after_ms"] = round((served[0] - entry["t"]) * 1000, 1) if served else None
    recoveries = sum(1 for a in all_asks if a[2] in ("recovered",))
    fallbacks: dict[str, int] = {}
    team_dropped: dict[str, int] = {}
    for t in tel.values():
        for k, n in t.fallbacks.items():
            fallbacks[k] = fallbacks.get(k, 0) + n
        for k, n in t.dropped.items():
            team_dropped[k] = team_dropped.get(k, 0) + n
    from camon.planning.tokens import sum_by_kind

    team_llm = sum_by_kind(t.llm for t in tel.values())
    return EpisodeResult(
        config={**asdict(cfg), "log_dir": log_dir},
        episode=info.episode,
        goals=list(info.goals),
        found=list(last.found),
        metrics={k: last.metrics[k] for k in RESULT_METRICS if k in last.metrics},
        comm=Comm(
            messages=team_msgs, bytes=sum(n for k, n in sent_bytes.items() if k in TEAM_KINDS),
            consultations=consultations,
            messages_per_consultation=round(consult_msgs / consultations, 3) if consultations else None,
            interrupts_per_consultation=round(interrupts / consultations, 3) if consultations else None,
            remote_consultations=remote,
            messages_per_remote_consultation=round(consult_msgs / remote, 3) if remote else None,
            bootstrap_messages=bootstrap,
            asks=consultations, handoffs=max(0, len(leaders) - 1),
            interrupts=wire_msgs.get("interrupt", 0), findings=sent.get("finding", 0), recoveries=recoveries,
            fallbacks=fallbacks,
            supersessions=sum(t.supersessions for t in tel.values()),
            refutations=sum(t.refutations for t in tel.values()),
            grants_taken_back=sum(t.grants_taken_back for t in tel.values()),
            foregone=sum(t.foregone for t in tel.values()),
            traffic=sent.get("traffic", 0), maps=sent.get("map", 0),
            dropped_by_robots=team_dropped,
            ask_latency_ms=_percentiles([a[1] for a in all_asks]),
            by_kind=sent, wire={"messages": wire_msgs, "bytes": wire_bytes},
            ask_log=[Ask(*e) for e in sorted([round(a[0], 3), round(a[1], 2), a[2], rid]
                                            for rid, v in asks.items() for a in v)],
        ),
        leaders=leaders,
        llm=llm_summary(team_llm, _decisions(team_llm)),
        agents=[AgentResult(id=r.id, steps=r.steps, path_length=r.path_length, collisions=r.collisions,
                            found=list(tel[r.id].found) if r.id in tel else [],
                            found_rounds=dict(tel[r.id].found_rounds) if r.id in tel else {},
                            llm=llm_summary(tel[r.id].llm, _decisions(tel[r.id].llm)) if r.id in tel else None,
                            # Exited cleanly, or still running and still in the simulator's sight: a
                            # SIGSTOPped robot is a running process but gone from the team.
                            alive=bool(group.returncode(f"agent{r.id}") == 0
                                       or (group.alive(f"agent{r.id}") and r.alive)),
                            steps_by_cause=ordered_causes(r.steps_by_cause),
                            teammate_collisions=r.teammate_collisions, position=(round(r.x, 3), round(r.y, 3)))
                for r in last.robots],
        steps_by_cause=team_causes([r.steps_by_cause for r in last.robots]),
        chaos=chaos,
        invariants=Invariants(double_locks=double,
                              split_brain_epochs=sum(1 for h in holders.values() if len(h) > 1),
                              two_leaders=two_leaders(list(watch.reports)), forged_claims=len(forged)),
        dropped=dict(last.dropped),
        wall_s=round(time.monotonic() - t0, 3),
    )


def forged_claims(claims: list, agents: int) -> set[tuple[int, int]]:
    """(epoch, holder) of the claims no robot made: for a robot the team does
    not have, or in a robot's name and refuted by it (its refutation leads at
    the next epoch of its own, `agents` above the forged one)."""
    out = {(c.epoch, c.holder) for c in claims if not 0 <= c.holder < agents}
    seen = {(c.epoch, c.holder) for c in claims}
    for c in claims:
        if c.why == "refute" and (c.epoch - agents, c.holder) in seen:
            out.add((c.epoch - agents, c.holder))
    return out


def two_leaders(reports: list[tuple[float, int, int | None]]) -> int:
    """Telemetry reports (t, robot, epoch it leads at or None) in which a
    robot leads at an epoch below, or at the same as, one another robot
    reported leading at before, and did so in its report before too: a
    belief that outlived a handoff by five steps is a second leader."""
    top: dict[int, int] = {}  # robot -> the highest epoch it reported leading at so far
    stale_before: set[int] = set()
    count = 0
    for _, robot, epoch in sorted(reports, key=lambda r: r[0]):
        others = max((e for r, e in top.items() if r != robot), default=None)
        stale = epoch is not None and others is not None and epoch <= others
        if stale and robot in stale_before:
            count += 1
        if stale:
            stale_before.add(robot)
        else:
            stale_before.discard(robot)
        if epoch is not None:
            top[robot] = max(epoch, top.get(robot, epoch))
    return count


def format_table(result: dict) -> str:
    m = result["metrics"]
    c = result["config"]
    lines = [
        f"CAMON episode: seed {c['seed']}, {c.get('house', 'small')} house, {c['agents']} robots, "
        f"organization {c['organization']}, "
        f"planner {c['planner']}, clock {c['clock']}",
        f"goals: {', '.join(result['goals'])}   found: {', '.join(result['found']) or '-'}",
        "",
        f"{'metric':<14}{'value':>10}",
        f"{'-' * 24}",
    ]
    for k in ("success", "progress", "spl", "ppl", "ppl_multion", "time_spl"):
        if k in m:
            lines.append(f"{k:<14}{m[k]:>10.3f}")
    for k in ("steps", "makespan", "t_star", "collisions", "teammate_collisions", "failed_found"):
        if k in m:
            lines.append(f"{k:<14}{int(m[k]):>10d}")
    lines.append(f"{'path_length':<14}{m['path_length']:>9.2f}m")
    if "l_star" in m:
        lines.append(f"{'l_star':<14}{m['l_star']:>9.2f}m")
    lines.append(f"{'wall time':<14}{result['wall_s']:>9.1f}s")
    comm = result.get("comm")
    if comm:
        lat = comm["ask_latency_ms"]
        lines += ["", f"{'communication':<24}", f"{'-' * 24}",
                  f"{'messages':<14}{comm['messages']:>10d}", f"{'consultations':<14}{comm['consultations']:>10d}",
                  f"{'  of them remote':<14}{comm.get('remote_consultations', 0):>8d}",
                  f"{'handoffs':<14}{comm['handoffs']:>10d}", f"{'interrupts':<14}{comm['interrupts']:>10d}",
                  f"{'recoveries':<14}{comm['recoveries']:>10d}",
                  f"{'traffic':<14}{comm.get('traffic', 0):>10d}  (poses and next steps, not in messages)",
                  f"{'map patches':<14}{comm.get('maps', 0):>10d}  (maps' new cells, not in messages)"]
        if lat["count"]:
            lines.append(f"ask latency ms p50 {lat['p50']}  p95 {lat['p95']}  p99 {lat['p99']}")
        inv = result["invariants"]
        lines.append(f"invariants: double locks {inv['double_locks']}, split-brain epochs "
                     f"{inv['split_brain_epochs']}, two leaders {inv.get('two_leaders', 0)}"
                     + (f", forged claims {inv['forged_claims']}" if inv.get("forged_claims") else ""))
        for ch in result.get("chaos", []):
            lines.append(f"chaos: {ch['action']} robot {ch['target']} at round {ch['round']}; next ask "
                         f"{ch.get('next_ask_ms')} ms ({ch.get('next_ask_outcome')})")
    llm = result.get("llm")
    if llm and llm["calls"]:
        lines += ["", f"{'language model (' + llm['encoding'] + ' tokens)':<24}", f"{'-' * 24}",
                  f"{'calls':<14}{llm['calls']:>10d}", f"{'prompt tokens':<14}{llm['prompt_tokens']:>10d}",
                  f"{'answer tokens':<14}{llm['completion_tokens']:>10d}",
                  f"{'per decision':<14}{llm['tokens_per_decision'] or 0:>10.1f}"]
        lines.append("by kind: " + ", ".join(f"{k} {v['calls']} calls {v['prompt_tokens'] + v['completion_tokens']} "
                                             "tokens" for k, v in llm["by_kind"].items()))
        u = llm["usage"]
        if u["calls"]:
            lines.append(f"server usage ({u['calls']} calls): {u['prompt_tokens']} prompt + "
                         f"{u['completion_tokens']} answer tokens")
        if llm["shortened"] or llm["over_budget"]:
            lines.append(f"context budget: {llm['shortened']} prompts shortened, {llm['over_budget']} still over")
    lines += ["", f"{'robot':<7}{'steps':>7}{'path m':>9}{'collisions':>12}{'tokens':>9}  goals it knows are found"]
    for a in result["agents"]:
        tokens = (a.get("llm") or {}).get("tokens", 0)
        lines.append(f"{a['id']:<7}{a['steps']:>7}{a['path_length']:>9.2f}{a['collisions']:>12}{tokens:>9}  "
                     f"{', '.join(a.get('found', [])) or '-'}{'' if a['alive'] else '  (dead)'}")
    lines += steps_table(result)
    if c.get("log_dir"):
        lines += ["", f"logs: {c['log_dir']} (and each robot's prompts and answers)"]
    return "\n".join(lines)


def write_json(result: dict, path: str) -> None:
    """The result JSON at `path`, its folder made if missing (an episode's
    result is never lost to a folder not there yet)."""
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    with open(path, "w") as f:
        json.dump(result, f, indent=2)
        f.write("\n")
