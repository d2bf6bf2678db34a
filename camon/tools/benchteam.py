"""`camon bench comm`'s team at size: the leadership of a team of N robots,
each its own OS process on one Zenoh router, every robot asking the leader
at its own pace (`benchpeer --robot --pace-s`), so that the leader key
migrates among all of them as it does in an episode. The team asks at a
fixed rate in all, whatever its size (TEAM_RATE): in an episode on one
machine the simulator serves a team a fixed number of robot-steps a
second, and a robot consults about once every 200 of its steps, so a
team's consultations come at a rate its size does not change. The robots are the
team runtime without the simulator or a map (the issue's "robots that do
not map"): what is measured is the protocol at size, not navigation.

Per team size: the ask's round trip (p50, p99), messages per consultation
(the request, the replies, the handoff's claim; the one bootstrap claim
left out, as in an episode's result), how the leader's load spreads (asks
served per robot) and the asks that got no answer (fallbacks). Each is
printed beside the same figure at the smallest size, measured in the same
run: flat means a ratio near 1."""

from __future__ import annotations

import json
import sys
import tempfile
import time

import numpy as np

from camon.bus.zconf import free_port
from camon.tools.procgroup import ProcessGroup, python_cmd
from camon.tools.report import CONSULT_KINDS

# Asks a second for the whole team: four times what a team reaches in an
# episode here (about 200 robot-steps a second served on 2 cores, one
# consultation per 200 robot-steps: docs/bench/README.md).
TEAM_RATE = 4.0


def team_at_size(n: int, asks: int, rate: float = TEAM_RATE, out=sys.stderr, log_dir: str | None = None) -> dict:
    """One team of `n` bench robots, each making `asks` asks, `rate` asks a
    second in all; its figures. The robots' logs (their warnings) go to
    LOG_DIR/robotI.log."""
    pace_s = n / rate
    log_dir = log_dir or tempfile.mkdtemp(prefix=f"camon-benchteam{n}-")
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    team = f"benchteam{n}"
    seconds = 60 + asks * pace_s * 4
    t0 = time.monotonic()
    with ProcessGroup(log_dir=log_dir) as group:
        group.spawn("router", python_cmd("camon.tools.benchpeer", "--router", "--connect", endpoint, "--team", team,
                                         "--seconds", str(seconds + 120)))
        procs = [group.spawn(f"robot{i}", python_cmd("camon.tools.benchpeer", "--robot", str(i), "--connect",
                                                     endpoint, "--team", team, "--agents", str(n), "--asks",
                                                     str(asks), "--seconds", str(seconds), "--pace-s", str(pace_s)),
                             capture=True) for i in range(n)]
        reports = []
        for i, p in enumerate(procs):
            stdout, _ = p.communicate(timeout=seconds + 120)
            try:
                reports.append(json.loads(stdout.strip().splitlines()[-1]))
            except (IndexError, json.JSONDecodeError) as e:
                raise RuntimeError(f"bench robot {i} of {n} gave no report: {stdout[-500:]!r}") from e
    rtts = [x for r in reports for x in r["rtt_ms"]]
    if not rtts:
        raise RuntimeError(f"no leader ask completed in a team of {n}")
    consultations = sum(sum(r["sources"].values()) for r in reports)
    msgs = sum(k for r in reports for kind, k in r["sent"].items() if kind in CONSULT_KINDS) - 1  # the bootstrap
    served = sorted((len(r["serve_ms"]) for r in reports), reverse=True)
    fallbacks: dict[str, int] = {}
    for r in reports:
        for k, v in r["fallbacks"].items():
            fallbacks[k] = fallbacks.get(k, 0) + v
    print(f"bench comm: a team of {n}: {consultations} consultations, {time.monotonic() - t0:.0f} s", file=out,
          flush=True)
    return {"robots": n, "asks_per_robot": asks, "team_rate": rate, "pace_s": pace_s, "consultations": consultations,
            "answered": len(rtts), "ask_p50_ms": float(np.percentile(rtts, 50)),
            "ask_p99_ms": float(np.percentile(rtts, 99)),
            "messages_per_consultation": msgs / consultations if consultations else 0.0,
            "served_max_share": served[0] / max(1, sum(served)), "robots_that_served": sum(1 for s in served if s),
            "served": served, "fallbacks": fallbacks,
            # A holder silent for over a second was superseded, or a grant
            # never claimed was taken back: each a stall of the whole team.
            "supersessions": sum(r.get("supersessions", 0) for r in reports),
            "grants_taken_back": sum(r.get("grants_taken_back", 0) for r in reports), "log_dir": log_dir}


def bench_team(sizes: list[int], asks: int, rate: float = TEAM_RATE, out=sys.stderr) -> list[dict]:
    """Rows for every team size, each figure's limit the same figure at the smallest size."""
    from camon.tools.bench import row

    teams = [team_at_size(n, asks, rate, out) for n in sorted(set(sizes))]
    base = teams[0]
    rows = []
    for t in teams:
        params = {k: t[k] for k in ("robots", "asks_per_robot", "team_rate", "pace_s", "consultations", "answered",
                                    "robots_that_served", "served", "fallbacks", "supersessions",
                                    "grants_taken_back", "log_dir")}
        params["limit_is"] = f"the same figure in a team of {base['robots']}, this run"
        for figure, unit in (("team_ask_p50_ms", "ms"), ("team_ask_p99_ms", "ms"),
                             ("team_messages_per_consultation", "messages")):
            key = figure.removeprefix("team_")
            rows.append(row(figure, t[key], unit, base[key], dict(params)))
        # The leader's load: the largest share of the asks one robot served,
        # against an even spread (1/N).
        rows.append(row("team_served_max_share", t["served_max_share"], "share", 1.0 / t["robots"],
                        {**params, "limit_is": "an even spread, 1/N"}))
    return rows


def print_team_rows(rows: list[dict]) -> None:
    by: dict[int, dict[str, dict]] = {}
    for r in rows:
        by.setdefault(r["params"]["robots"], {})[r["figure"]] = r
    print(f"\n{'team':>5}{'asks':>7}{'p50 ms':>9}{'p99 ms':>9}{'x smallest':>12}{'msgs/cons.':>12}"
          f"{'x smallest':>12}{'most served':>13}{'1/N':>7}{'served by':>11}{'no answer':>11}{'stalls':>8}")
    for n, f in sorted(by.items()):
        p99, m, s = f["team_ask_p99_ms"], f["team_messages_per_consultation"], f["team_served_max_share"]
        p = p99["params"]
        print(f"{n:>5}{p['consultations']:>7}{f['team_ask_p50_ms']['value']:>9.2f}{p99['value']:>9.2f}"
              f"{p99['ratio']:>12.2f}{m['value']:>12.2f}{m['ratio']:>12.2f}{s['value']:>13.3f}{s['limit']:>7.3f}"
              f"{p['robots_that_served']:>8}/{n:<2}{sum(p['fallbacks'].values()):>11}"
              f"{p['supersessions'] + p['grants_taken_back']:>8}")
    rate = rows[0]["params"]["team_rate"] if rows else TEAM_RATE
    print(f"a team at size: N robot processes (the team runtime, no simulator, no map) asking their migrating "
          f"leader, {rate:g} asks a second in all, each robot after a drawn wait; x smallest is the ratio to the "
          "smallest team of this run (flat: near 1); most served is the largest share of the asks one robot served "
          "as leader, against an even 1/N; stalls are supersessions of a silent holder and grants taken back")
