"""`camon bench`: figures printed beside the limit they are compared against,
measured in the same run (DESIGN section 6). `--json` prints one list of rows
{"figure", "value", "unit", "limit", "ratio", "params"}."""

from __future__ import annotations

import json
import queue
import sys
import time

import zenoh

from camon.benchpeer import ASK_GAP_S
from camon.procgroup import ProcessGroup, python_cmd
from camon.protocol import Keys, MalformedMessage, Score, decode
from camon.simclient import SimClient
from camon.zconf import free_port, make_config, open_session


def row(figure: str, value: float, unit: str, limit: float | None, params: dict) -> dict:
    return {"figure": figure, "value": round(value, 3), "unit": unit,
            "limit": None if limit is None else round(limit, 3),
            "ratio": None if not limit else round(value / limit, 3), "params": params}


def raw_render_rate(robots: int, seed: int, rounds: int, width: int, height: int) -> float:
    """Robot-steps per second of the bare in-process render loop of the same
    scene: each round renders every robot's camera, nothing else."""
    from sim_server.world import World, WorldConfig

    with World(WorldConfig(num_robots=robots, width=width, height=height)) as world:
        world.reset(seed)
        for _ in range(3):
            for rid in range(robots):
                world.render(rid)
        t0 = time.perf_counter()
        for _ in range(rounds):
            for rid in range(robots):
                world.render(rid)
        return robots * rounds / (time.perf_counter() - t0)


def served_rate(robots: int, seed: int, rounds: int, width: int, height: int, warmup: int = 10) -> float:
    """Robot-steps per second that camon-sim delivers over Zenoh (lockstep) to
    `robots` client processes that answer each observation at once."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    team = f"bench{robots}"
    total = rounds + warmup
    with ProcessGroup() as group:
        group.spawn("sim", python_cmd("sim_server.cli", "--listen", endpoint, "--team", team, "--width", str(width),
                                      "--height", str(height), "--log-level", "warning"))
        for i in range(robots):
            group.spawn(f"agent{i}", python_cmd("agent_process.main", "--id", str(i), "--connect", endpoint,
                                                "--team", team, "--policy", "scripted", "--log-level", "warning"))
        keys = Keys(team)
        with open_session(make_config("client", connect=[endpoint]), wait_s=60.0) as session:
            sim = SimClient(session, keys)
            sim.wait_for_sim(60)
            # Every robot must be up before the reset, or the first rounds
            # would run with fewer robots than asked.
            deadline = time.monotonic() + 60
            while len([r for r in session.liveliness().get(keys.alive_agent(), timeout=1.0) if r.ok]) < robots:
                if time.monotonic() > deadline:
                    raise RuntimeError("benchmark robots did not come up")
                time.sleep(0.1)
            scores: queue.SimpleQueue = queue.SimpleQueue()
            sub = session.declare_subscriber(keys.score, zenoh.handlers.Callback(
                lambda s: scores.put((time.perf_counter(), s.payload.to_bytes())), None, indirect=False))
            info = sim.reset(seed, robots, 3, total)
            start: tuple[float, int] | None = None
            end: tuple[float, int] | None = None
            deadline = time.monotonic() + 30 + total * robots * 0.2
            while time.monotonic() < deadline:
                try:
                    t, payload = scores.get(timeout=1.0)
                    score = decode(payload, Score)
                except (queue.Empty, MalformedMessage):
                    continue
                if score.episode != info.episode:
                    continue
                steps = sum(r.steps for r in score.robots)
                if start is None and score.round >= warmup:
                    start = (t, steps)
                if start is not None:
                    end = (t, steps)
                if score.done:
                    break
            sub.undeclare()
    if start is None or end is None or end[0] <= start[0]:
        raise RuntimeError("the served episode produced no measurable rounds")
    return (end[1] - start[1]) / (end[0] - start[0])


def bench_sim(robot_counts: list[int], seed: int, rounds: int, width: int, height: int, out=sys.stderr) -> list[dict]:
    rows = []
    for n in robot_counts:
        print(f"bench sim: {n} robot(s), {rounds} rounds at {width}x{height} ...", file=out, flush=True)
        # The limit is the better of two raw runs, one either side of the
        # served run, so a busy moment cannot flatter the ratio.
        raw = raw_render_rate(n, seed, rounds, width, height)
        served = served_rate(n, seed, rounds, width, height)
        raw = max(raw, raw_render_rate(n, seed, rounds, width, height))
        rows.append(row("sim_steps_per_s", served, "robot-steps/s", raw,
                        {"robots": n, "width": width, "height": height, "rounds": rounds, "seed": seed,
                         "clock": "lockstep", "limit_is": "raw in-process render loop"}))
    return rows


def print_rows(rows: list[dict], as_json: bool, targets: dict[tuple[str, int], float] | None = None) -> None:
    if as_json:
        print(json.dumps(rows))
        return
    print(f"{'figure':<18}{'params':<24}{'value':>12}{'limit':>12}{'ratio':>8}  target")
    for r in rows:
        p = r["params"]
        desc = f"robots={p['robots']}" if "robots" in p else ""
        target = (targets or {}).get((r["figure"], p.get("robots")))
        t = f">= {target}" if target is not None else ""
        flag = "" if target is None or r["ratio"] is None else ("  ok" if r["ratio"] >= target else "  BELOW")
        print(f"{r['figure']:<18}{desc:<24}{r['value']:>12.1f}{(r['limit'] or 0):>12.1f}"
              f"{(r['ratio'] or 0):>8.3f}  {t}{flag}")
    print("value: robot-steps/s served over Zenoh; limit: the raw in-process render loop of the same scene")


def bench_perception(seeds: list[int], out=sys.stderr) -> list[dict]:
    """Map update, topology update and room segmentation times at the default
    resolution, on frames recorded from the simulator's scripted tours. The
    limit of each is the time the simulator takes to render one robot's
    observation of the same scenes, measured in the same run: perception
    that keeps under it keeps up with the world."""
    import numpy as np

    from camon.perception.mapping import SemanticMap
    from camon.perception.rooms import RoomSegmenter
    from camon.perception.topology import Topology
    from camon.perception.tour import record_tour
    from sim_server.world import World, WorldConfig

    map_ms: list[float] = []
    topo_ms: list[float] = []
    rooms_ms: list[float] = []
    render_ms: list[float] = []
    with World(WorldConfig(num_robots=1)) as world:
        for seed in seeds:
            print(f"bench perception: recording the tour of seed {seed} ...", file=out, flush=True)
            t0 = time.perf_counter()
            tour = record_tour(world, seed, keep_frames=False)
            render_ms.append((time.perf_counter() - t0) * 1000 / max(1, len(tour.frames)))
            smap, topo, seg = SemanticMap(), Topology(), RoomSegmenter()
            for i, f in enumerate(tour.frames):
                t = time.perf_counter()
                smap.update(f.depth, *f.pose, f.semantic, f.instance)
                map_ms.append((time.perf_counter() - t) * 1000)
                if i % 12 == 11:  # after each panorama, as a robot does
                    t = time.perf_counter()
                    topo.update(smap, force=True)
                    topo_ms.append((time.perf_counter() - t) * 1000)
                    t = time.perf_counter()
                    seg.update(smap)
                    rooms_ms.append((time.perf_counter() - t) * 1000)
    limit = float(np.median(render_ms))
    params = {"seeds": seeds, "width": 320, "height": 240, "resolution_m": 0.05,
              "limit_is": "simulator render time of one observation"}
    rows = []
    for name, values in (("map_update_ms", map_ms), ("topology_update_ms", topo_ms),
                         ("room_segmentation_ms", rooms_ms)):
        for stat, q in (("p50", 50), ("p95", 95)):
            rows.append(row(name, float(np.percentile(values, q)), "ms", limit,
                            {**params, "stat": stat, "samples": len(values)}))
    return rows


def print_ms_rows(rows: list[dict], as_json: bool, targets: dict[tuple[str, str], float] | None = None) -> None:
    if as_json:
        print(json.dumps(rows))
        return
    print(f"{'figure':<24}{'stat':<6}{'value ms':>10}{'limit ms':>10}{'ratio':>8}  target")
    for r in rows:
        stat = r["params"].get("stat", "")
        target = (targets or {}).get((r["figure"], stat))
        t = "" if target is None else f"< {target} ms " + ("ok" if r["value"] < target else "ABOVE")
        print(f"{r['figure']:<24}{stat:<6}{r['value']:>10.2f}{(r['limit'] or 0):>10.2f}{(r['ratio'] or 0):>9.3f}  {t}")
    if rows:
        print(f"limit: {rows[0]['params']['limit_is']}, measured in the same run")


def bench_motion(seeds: list[int], max_steps: int = 400, out=sys.stderr) -> list[dict]:
    """Milliseconds per planning step of the robot (goal, room and frontier
    planning with FMM, not perception) on real in-process episodes. The limit
    is the simulator's time to serve one robot step (render and physics) in
    the same episodes: planning under it keeps up with the world."""
    import numpy as np

    from camon.solo import run_solo
    from sim_server.world import World, WorldConfig

    motion: list[float] = []
    step_ms: list[float] = []
    with World(WorldConfig(num_robots=1, max_steps=max_steps)) as world:
        for seed in seeds:
            print(f"bench motion: episode of seed {seed} ...", file=out, flush=True)
            r = run_solo(seed, max_steps=max_steps, world=world)
            motion += r.motion_ms
            world.reset(seed=seed, max_steps=max_steps)
            t0 = time.perf_counter()
            for _ in range(20):
                world.step({0: "left"})
            step_ms.append((time.perf_counter() - t0) * 1000 / 20)
    limit = float(np.median(step_ms))
    params = {"seeds": seeds, "max_steps": max_steps, "samples": len(motion),
              "limit_is": "simulator time for one robot step"}
    return [row("motion_step_ms", float(np.percentile(motion, q)), "ms", limit, {**params, "stat": stat})
            for stat, q in (("p50", 50), ("p95", 95))]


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
               out=sys.stderr) -> list[dict]:
    """The leader ask's round trip next to a raw Zenoh get between two
    processes, measured in the same run; and messages per consultation from
    real episodes for each organization and team size."""
    import numpy as np

    from camon.launcher import RunConfig, run_episode

    rows = []
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    team = "benchcomm"
    print("bench comm: raw get and leader ask round trips between two processes ...", file=out, flush=True)
    with ProcessGroup() as group:
        group.spawn("router", python_cmd("camon.benchpeer", "--router", "--connect", endpoint, "--team", team,
                                         "--seconds", "600"))
        group.spawn("raw", python_cmd("camon.benchpeer", "--raw", "--connect", endpoint, "--team", team,
                                      "--seconds", "600"))
        hot = _raw_get_ms(endpoint, team, 300)
        # Half the paced raw gets before the asks and half after, so that a
        # quiet or a busy spell of this shared machine weighs on both sides.
        raw = _raw_get_ms(endpoint, team, 150, gap_s=ASK_GAP_S)
        procs = [group.spawn(f"robot{i}", python_cmd("camon.benchpeer", "--robot", str(i), "--connect", endpoint,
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
            print(f"bench comm: {org}, {n} robots, {max_steps} steps ...", file=out, flush=True)
            # The workload of the first rounds (a small house, 5 goals), so figures compare across versions.
            res = run_episode(RunConfig(agents=n, seed=4, goals=5, max_steps=max_steps, organization=org,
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
        if r["figure"] == "messages_per_consultation" and p["organization"] != "broadcast":
            ref = per.get(("broadcast", p["robots"]))
            if ref:
                r["limit"], r["ratio"] = round(ref, 3), round(r["value"] / ref, 3)
                p["limit_is"] = "broadcast at the same team size"
    return rows


def print_comm_rows(rows: list[dict], as_json: bool) -> None:
    if as_json:
        print(json.dumps(rows))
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
