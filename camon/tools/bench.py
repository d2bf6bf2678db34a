"""`camon bench`: figures printed beside the limit they are compared against,
measured in the same run. `--json` prints one list of rows
{"figure", "value", "unit", "limit", "ratio", "params"}."""

from __future__ import annotations

import asyncio
import json
import os
import sys
import threading
import time

from camon.bus import ZenohBus
from camon.bus.simclient import SimClient, next_score
from camon.bus.zconf import free_port, make_config, open_session
from camon.protocol import TeamKeys
from camon.protocol.sim import raw_observation_bytes
from camon.tools.benchpeer import ASK_GAP_S
from camon.tools.procgroup import ProcessGroup, python_cmd
from camon.tools.recorder import stop_recorder, wait_for_recorder

# The episode `bench comm` counts messages on (see bench_comm).
COMM_SEED = 1
# Counting episodes run with at most this many full robots (in the small
# house, on 2 cores); larger teams are measured by the team at size only.
EPISODE_MAX_ROBOTS = 12


def row(figure: str, value: float, unit: str, limit: float | None, params: dict) -> dict:
    return {"figure": figure, "value": round(value, 3), "unit": unit,
            "limit": None if limit is None else round(limit, 3),
            "ratio": None if not limit else round(value / limit, 3), "params": params}


def served_rate(robots: int, seed: int, rounds: int, width: int, height: int, warmup: int = 10,
                record: str | None = None) -> tuple[float, float]:
    """Robot-steps per second that camon-sim delivers over Zenoh (lockstep) to
    `robots` client processes that answer each observation at once, and the
    mean size of an observation on the wire (robot 0's, in bytes); with
    `record`, `camon record` writes everything to that file meanwhile."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    team = f"bench{robots}"
    total = rounds + warmup
    with ProcessGroup() as group:
        group.spawn("sim", python_cmd("sim_server.cli", "--listen", endpoint, "--team", team, "--width", str(width),
                                      "--height", str(height), "--log-level", "warning"))
        if record:
            group.spawn("recorder", python_cmd("camon.tools.recorder", "--connect", endpoint, "--team", team,
                                               "--out", record, "--log-level", "warning"))
        for i in range(robots):
            group.spawn(f"agent{i}", python_cmd("agent_process.main", "--id", str(i), "--connect", endpoint,
                                                "--team", team, "--policy", "scripted", "--log-level", "warning"))
        with open_session(make_config("client", connect=[endpoint]), wait_s=60.0) as session:
            start, end, obs_bytes = asyncio.run(_served(session, team, robots, seed, total, warmup, bool(record)))
        if record and (why := stop_recorder(group, None, 60.0)) is not None:
            raise RuntimeError(why)
    if start is None or end is None or end[0] <= start[0] or not obs_bytes:
        raise RuntimeError("the served episode produced no measurable rounds")
    return (end[1] - start[1]) / (end[0] - start[0]), sum(obs_bytes) / len(obs_bytes)



async def _served(session, team: str, robots: int, seed: int, total: int, warmup: int, recorder: bool = False):
    """(time, robot-steps) at the first measured round and at the last."""
    bus = ZenohBus(session, f"camon/{team}")
    try:
        sim = SimClient(bus)
        await sim.wait_for_sim(60)
        if recorder and (why := await wait_for_recorder(bus, lambda: True, time.monotonic() + 60,
                                                        threading.Event())) is not None:
            raise RuntimeError(why)
        # Every robot must be up before the reset, or the first rounds
        # would run with fewer robots than asked.
        deadline = time.monotonic() + 60
        while len(await bus.alive(TeamKeys.ALIVE_AGENTS)) < robots:
            if time.monotonic() > deadline:
                raise RuntimeError("benchmark robots did not come up")
            await asyncio.sleep(0.1)
        scores = bus.subscribe(TeamKeys.SCORE, "score")
        sizes: list[int] = []
        watched = bus.subscribe(TeamKeys.obs(0), "obs")

        async def count() -> None:
            async for sample in watched:
                sizes.append(len(sample.payload))

        counter = asyncio.get_running_loop().create_task(count())
        # Not in turns: this measures the simulator serving robots that all
        # act at once; turns (the team's determinism) cost what the robots'
        # thinking costs one after the other, measured by `camon eval`.
        info = await sim.reset(seed, robots, 3, total, turns=False)
        start: tuple[float, int] | None = None
        end: tuple[float, int] | None = None
        deadline = time.monotonic() + 30 + total * robots * 0.2
        while time.monotonic() < deadline:
            score = await next_score(scores, info.episode, 1.0)
            if score is None:
                continue
            t = time.perf_counter()
            steps = sum(r.steps for r in score.robots)
            if start is None and score.round >= warmup:
                start = (t, steps)
            if start is not None:
                end = (t, steps)
            if score.done:
                break
        scores.close()
        watched.close()
        await counter
        return start, end, sizes
    finally:
        bus.close()



def bench_sim(robot_counts: list[int], seed: int, rounds: int, width: int, height: int, out=sys.stderr,
              record: bool = False) -> list[dict]:
    from camon.tools.benchworld import raw_render_rate

    rows = []
    for n in robot_counts:
        print(f"bench sim: {n} robot(s), {rounds} rounds at {width}x{height} ...", file=out, flush=True)
        # The limit is the better of two raw runs, one either side of the
        # served run, so a busy moment cannot flatter the ratio.
        raw = raw_render_rate(n, seed, rounds, width, height)
        served, obs_bytes = served_rate(n, seed, rounds, width, height)
        raw = max(raw, raw_render_rate(n, seed, rounds, width, height))
        params = {"robots": n, "width": width, "height": height, "rounds": rounds, "seed": seed, "clock": "lockstep",
                  "turns": False}
        rows.append(row("sim_steps_per_s", served, "robot-steps/s", raw,
                        {**params, "limit_is": "raw in-process render loop"}))
        rows.append(row("obs_bytes_per_step", obs_bytes, "bytes", raw_observation_bytes(width, height),
                        {**params, "limit_is": "the four images unpacked (depth as float32), as sent before"}))
        if record:
            rows.append(_recorded_row(n, seed, rounds, width, height, served, params, out))
    return rows


def _recorded_row(n: int, seed: int, rounds: int, width: int, height: int, served: float, params: dict,
                  out, repeats: int = 3) -> dict:
    """Served steps/s with `camon record` writing everything against the same
    without it: runs taken in turns (plain, recorded, plain, ...), the median
    of each, so that a busy moment of the machine weighs on neither side."""
    import statistics
    import tempfile

    plain, recorded, sizes = [served], [], []
    with tempfile.TemporaryDirectory(prefix="camon-bench-") as tmp:
        for i in range(repeats):
            print(f"bench sim: {n} robot(s) with the recorder, then without ({i + 1}/{repeats}) ...", file=out,
                  flush=True)
            path = os.path.join(tmp, f"bench{i}.mcap")
            recorded.append(served_rate(n, seed, rounds, width, height, record=path)[0])
            sizes.append(os.path.getsize(path))
            plain.append(served_rate(n, seed, rounds, width, height)[0])
    return row("recorded_steps_per_s", statistics.median(recorded), "robot-steps/s", statistics.median(plain),
               {**params, "limit_is": "the median of the same served runs without a recorder, taken in turns",
                "recorded_runs": [round(x, 2) for x in recorded], "plain_runs": [round(x, 2) for x in plain],
                "mcap_bytes": max(sizes)})


def print_rows(rows: list[dict], as_json: bool, targets: dict[tuple[str, int], float] | None = None) -> None:
    if as_json:
        print(json.dumps(rows))
        return
    print(f"{'figure':<20}{'params':<22}{'value':>12}{'limit':>12}{'ratio':>8}  target")
    for r in rows:
        p = r["params"]
        desc = f"robots={p['robots']}" if "robots" in p else ""
        target = (targets or {}).get((r["figure"], p.get("robots")))
        t = f">= {target}" if target is not None else ""
        flag = "" if target is None or r["ratio"] is None else ("  ok" if r["ratio"] >= target else "  BELOW")
        print(f"{r['figure']:<20}{desc:<22}{r['value']:>12.1f}{(r['limit'] or 0):>12.1f}"
              f"{(r['ratio'] or 0):>8.3f}  {t}{flag}")
    if any(r["figure"] == "sim_steps_per_s" for r in rows):
        print("sim_steps_per_s: robot-steps/s served over Zenoh; limit: the raw in-process render loop of the same "
              "scene")
    if any(r["figure"] == "recorded_steps_per_s" for r in rows):
        print("recorded_steps_per_s: robot-steps/s served while `camon record` writes every message; limit: the "
              "same without it")
    if any(r["figure"] == "obs_bytes_per_step" for r in rows):
        print("obs_bytes_per_step: one observation on the wire; limit: its four images unpacked")


def print_ms_rows(rows: list[dict], as_json: bool, targets: dict[tuple[str, str], float] | None = None) -> None:
    if as_json:
        print(json.dumps(rows))
        return
    print(f"{'figure':<28}{'stat':<6}{'value ms':>10}{'limit ms':>10}{'ratio':>8}  target")
    for r in rows:
        stat = r["params"].get("stat", "")
        target = (targets or {}).get((r["figure"], stat))
        t = "" if target is None else f"< {target} ms " + ("ok" if r["value"] < target else "ABOVE")
        name = r["figure"] + (f"[{r['params']['size']}]" if "size" in r["params"] else "")
        print(f"{name:<28}{stat:<6}{r['value']:>10.2f}{(r['limit'] or 0):>10.2f}{(r['ratio'] or 0):>9.3f}  {t}")
    if rows:
        print(f"limit: {rows[0]['params']['limit_is']}")


def _raw_get_ms(endpoint: str, team: str, n: int, gap_s: float = 0.0) -> list[float]:
    with open_session(make_config("client", connect=[endpoint]), wait_s=30) as s:
        deadline = time.monotonic() + 30
        while not [r for r in s.liveliness().get(f"camon/{team}/alive/bench/raw", timeout=1.0) if r.ok]:
            if time.monotonic() > deadline:
                raise RuntimeError("the raw get peer did not come up")
            time.sleep(0.05)
        out = []
        for i in range(n + 20):
            if gap_s:
                time.sleep(gap_s)
            t0 = time.perf_counter()
            replies = list(s.get(f"camon/{team}/bench/raw", payload=bytes(2048), timeout=2.0))
            if i >= 20 and replies:
                out.append((time.perf_counter() - t0) * 1000)
        return out


def bench_comm(robot_counts: list[int], organizations: list[str], asks: int = 150, max_steps: int = 80,
               out=sys.stderr, team_asks: int = 0, team_rate: float | None = None, team_only: bool = False
               ) -> list[dict]:
    """The leader ask's round trip next to a raw Zenoh get between two
    processes, measured in the same run; messages per consultation from
    real episodes for each organization and team size (up to
    EPISODE_MAX_ROBOTS); and, with `team_asks`, a team of each size asking
    its migrating leader (camon.tools.benchteam)."""
    from camon.tools import benchteam

    team = benchteam.bench_team(robot_counts, team_asks, team_rate or benchteam.TEAM_RATE, out) if team_asks else []
    if team_only:
        return team
    return _bench_comm(robot_counts, organizations, asks, max_steps, out) + team


def _bench_comm(robot_counts: list[int], organizations: list[str], asks: int, max_steps: int, out) -> list[dict]:
    import numpy as np

    from camon.tools.launcher import RunConfig, run_episode

    rows = []
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    team = "benchcomm"
    print("bench comm: raw get and leader ask round trips between two processes ...", file=out, flush=True)
    with ProcessGroup() as group:
        group.spawn("router", python_cmd("camon.tools.benchpeer", "--router", "--connect", endpoint, "--team", team,
                                         "--seconds", "600"))
        group.spawn("raw", python_cmd("camon.tools.benchpeer", "--raw", "--connect", endpoint, "--team", team,
                                      "--seconds", "600"))
        hot = _raw_get_ms(endpoint, team, 300)
        # Half the paced raw gets before the asks and half after, so that a
        # quiet or a busy spell of this shared machine weighs on both sides.
        raw = _raw_get_ms(endpoint, team, 150, gap_s=ASK_GAP_S)
        procs = [group.spawn(f"robot{i}", python_cmd("camon.tools.benchpeer", "--robot", str(i), "--connect", endpoint,
                                                     "--team", team, "--agents", "2", "--asks", str(asks)),
                             capture=True) for i in range(2)]
        rtts: list[float] = []
        for p in procs:
            stdout, _ = p.communicate(timeout=120)
            try:
                rtts += json.loads(stdout.strip().splitlines()[-1])["rtt_ms"]
            except (IndexError, json.JSONDecodeError, KeyError) as e:
                raise RuntimeError(f"a bench robot gave no report: {stdout[-500:]!r}") from e
        raw += _raw_get_ms(endpoint, team, 150, gap_s=ASK_GAP_S)
    if not rtts:
        raise RuntimeError("no leader ask completed")
    for stat, q in (("p50", 50), ("p99", 99)):
        rows.append(row("ask_rtt_ms", float(np.percentile(rtts, q)), "ms", float(np.percentile(raw, q)),
                        {"stat": stat, "samples": len(rtts), "planner": "commonsense", "gap_ms": ASK_GAP_S * 1000,
                         "limit_is": f"raw Zenoh get of 2 KB between two processes, one every {ASK_GAP_S * 1000:g} ms "
                                     "like the asks", "target_ratio": 2.0}))
        rows.append(row("raw_get_back_to_back_ms", float(np.percentile(hot, q)), "ms", None,
                        {"stat": stat, "samples": len(hot), "note": "the same get with no gap, for reference"}))
    per: dict[tuple[str, int], float] = {}
    for org in organizations:
        for n in robot_counts:
            if n > EPISODE_MAX_ROBOTS:
                print(f"bench comm: no counting episode of {n} full robots (at most {EPISODE_MAX_ROBOTS}); "
                      "the team at size measures it", file=out, flush=True)
                continue
            print(f"bench comm: {org}, {n} robots, {max_steps} steps ...", file=out, flush=True)
            # The workload of the first rounds (a small house, 5 goals), so figures compare across versions.
            # A camon member asks only when the leader has a choice to make, and in the small house two
            # robots rarely give it one: on seed 1 they do twice in 90 steps (4 robots 7 times, 8 robots 12).
            res = run_episode(RunConfig(agents=n, seed=COMM_SEED, goals=5, max_steps=max_steps, organization=org,
                                        house="small", team=f"bc{org[:3]}{n}"), progress=False)
            c = res["comm"]
            per[(org, n)] = c["messages_per_consultation"] or 0.0
            params = {"organization": org, "robots": n, "consultations": c["consultations"],
                      "messages": c["messages"], "max_steps": max_steps}
            rows.append(row("messages_per_consultation", per[(org, n)], "messages", None, params))
            rows.append(row("interrupts_per_consultation", c["interrupts_per_consultation"] or 0.0, "messages",
                            None, dict(params)))
            rows.append(row("messages_per_remote_consultation", c["messages_per_remote_consultation"] or 0.0,
                            "messages", None, {**params, "remote_consultations": c["remote_consultations"]}))
    for r in rows:
        p = r["params"]
        if r["figure"] in ("messages_per_consultation", "messages_per_remote_consultation") \
                and p["organization"] != "broadcast":
            ref = per.get(("broadcast", p["robots"]))
            if ref:
                r["limit"], r["ratio"] = round(ref, 3), round(r["value"] / ref, 3)
                p["limit_is"] = "broadcast at the same team size"
    return rows


def print_comm_rows(rows: list[dict], as_json: bool) -> None:
    if as_json:
        print(json.dumps(rows))
        return
    from camon.tools.benchteam import print_team_rows

    team = [r for r in rows if r["figure"].startswith("team_")]
    rows = [r for r in rows if not r["figure"].startswith("team_")]
    if team:
        print_team_rows(team)
    if not rows:
        return
    for r in rows:
        p = r["params"]
        if r["figure"] == "ask_rtt_ms":
            ok = "ok" if r["ratio"] is not None and r["ratio"] <= 2.0 else "ABOVE the 2x target"
            print(f"ask_rtt_ms {p['stat']}: {r['value']:.3f} ms, raw get at the same pace {r['limit']:.3f} ms, "
                  f"ratio {r['ratio']:.2f} (target <= 2.0: {ok})")
        elif r["figure"] == "raw_get_back_to_back_ms":
            print(f"  (raw get back to back {p['stat']}: {r['value']:.3f} ms)")
    intr = {(r["params"]["organization"], r["params"]["robots"]): r["value"] for r in rows
            if r["figure"] == "interrupts_per_consultation"}
    rem = {(r["params"]["organization"], r["params"]["robots"]): r for r in rows
           if r["figure"] == "messages_per_remote_consultation"}
    print(f"\n{'organization':<14}{'robots':>7}{'msgs/consultation':>19}{'interrupts/cons.':>18}"
          f"{'consultations':>15}{'msgs/remote cons.':>19}{'remote':>8}")
    for r in rows:
        p = r["params"]
        if r["figure"] == "messages_per_consultation":
            rr = rem.get((p["organization"], p["robots"]))
            print(f"{p['organization']:<14}{p['robots']:>7}{r['value']:>19.2f}"
                  f"{intr.get((p['organization'], p['robots']), 0):>18.2f}{p['consultations']:>15}"
                  f"{(rr['value'] if rr else 0):>19.2f}{(rr['params']['remote_consultations'] if rr else 0):>8}")
    print("a consultation's messages: the request, the replies and the handoff's claim (the one-time bootstrap "
          "left out); interrupts are the leader's directives to other robots; a remote consultation is one that "
          "went to another robot (a leader deciding for itself sends nothing)")
