"""`camon`: the umbrella command (run, dashboard, eval, bench, solo, llm-check)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from agent_process.config import add_team_args, positive_int
from camon import __version__
from camon.bus.zconf import add_zenoh_args, config_from_args
from camon.protocol import HOUSE_SIZES, Organization
from camon.tools.argtypes import int_list, nonneg_int, positive_number, seed_range


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="camon", description="CAMON runtime: cooperative multi-robot object navigation.")
    p.add_argument("--version", action="version", version=f"camon {__version__}")
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")

    run = sub.add_parser("run", help="run one episode: the simulator and one process per robot on this machine")
    run.add_argument("--agents", type=int, default=3, help="number of robots (default 3)")
    run.add_argument("--seed", type=int, default=1, help="episode seed: house, goals, start poses (default 1)")
    run.add_argument("--goals", type=int, default=4, help="number of goal categories (default 4)")
    run.add_argument("--house", default="medium", choices=HOUSE_SIZES,
                     help="house size: small (4-10 rooms), medium (10-16 rooms along a corridor, default), "
                          "large (16-24 rooms, two corridors)")
    run.add_argument("--max-steps", type=int, default=500, help="step budget of each robot (default 500)")
    run.add_argument("--clock", default="lockstep", choices=("lockstep", "realtime"))
    run.add_argument("--team", default="default", help="team name: keys live under camon/<team>/")
    run.add_argument("--policy", default="camon", choices=("camon", "random-walk", "scripted"),
                     help="robot: camon (the full robot, default) or a map-less test policy")
    add_team_args(run)
    run.add_argument("--chaos", action="append", default=[], metavar="SPEC",
                     help="kill-leader@ROUND, stop-leader@ROUND (SIGSTOP), kill-agent:ID@ROUND, "
                          "stop-agent:ID@ROUND, or another client's forged messages: forge-claim, forge-ask, "
                          "forge-obs, forge-reset, forge-alive, forge-garbage, forge-points, forge-big, "
                          "forge-finds[:ID], forge-epoch, forge-flood @ROUND (repeatable; docs/guide.md)")
    run.add_argument("--lease-ms", type=int, help="Zenoh link lease for every process: how soon a hung peer "
                                                  "is noticed (default Zenoh's 10000)")
    run.add_argument("--out", metavar="FILE", help="write the result as JSON")
    run.add_argument("--log-dir", metavar="DIR", help="where the processes' logs go (default: a new temp dir)")
    run.add_argument("--timeout", type=float, help="give up after this many seconds")
    run.add_argument("--quiet", action="store_true", help="no progress line")
    run.add_argument("--dashboard", nargs="?", type=int, const=8765, metavar="PORT",
                     help="serve the live dashboard on http://127.0.0.1:PORT/ while the episode runs (default 8765)")
    run.add_argument("--dashboard-linger", type=float, default=0.0, metavar="S",
                     help="keep the dashboard up this many seconds after the episode (default 0)")
    run.add_argument("--in-process", action="store_true",
                     help="the simulator and every robot as tasks of one process over an in-process bus, not "
                          "Zenoh: the same episode and result, on one core (no --chaos, no --dashboard)")
    run.add_argument("--record", metavar="FILE.mcap",
                     help="record every message of the episode to an MCAP file (`camon replay`, Foxglove)")
    run.add_argument("--starts", metavar="X,Y,YAW;...",
                     help="start poses, one per robot (metres, radians), in place of the seed's: a scenario, "
                          "e.g. two robots either side of a door")
    run.add_argument("--goto", metavar="X,Y;...",
                     help="a scenario: each robot walks to its point (metres) and holds there, in place of the "
                          "search (with --starts: robots crossing a doorway)")
    run.add_argument("--endpoint", metavar="ENDPOINT",
                     help="where the simulator listens, so other tools can connect (default: a free port on "
                          "127.0.0.1), e.g. tcp/127.0.0.1:7447")

    ev = sub.add_parser("eval", help="organizations x team sizes x seeds as real episodes: a table and plots "
                                     "(resumable)")
    ev.add_argument("--organizations", default=",".join(Organization.choices()),
                    help="comma-separated (default all four)")
    ev.add_argument("--agents", type=int_list, default=[2, 4, 8], help="team sizes, e.g. 2,4,8 (default)")
    ev.add_argument("--seeds", type=seed_range, default=list(range(20)), help="seeds, e.g. 0-19 (default)")
    ev.add_argument("--goals", type=int, default=4, help="goal categories per episode (default 4)")
    ev.add_argument("--house", default="medium", choices=HOUSE_SIZES, help="house size (default medium)")
    ev.add_argument("--max-steps", type=int, default=500, help="step budget of each robot (default 500)")
    ev.add_argument("--no-greedy", dest="greedy", action="store_false",
                    help="leave out the greedy-explorer baseline row")
    ev.add_argument("--baseline", metavar="ORG",
                    help="the row every other is compared with, seed by seed (default independent, when evaluated; "
                         "greedy is allowed)")
    ev.add_argument("--cluster", metavar="ADDRESS",
                    help="run the episodes as tasks on this Ray cluster (HOST:PORT of `ray start --head`; "
                         "pip install 'camon-runtime[cluster]'), each a whole team on one worker")
    ev.add_argument("--jobs", type=int, default=1,
                    help="episodes at once on this machine, each its own processes (default 1; more on bigger "
                         "machines)")
    ev.add_argument("--fresh-processes", action="store_true",
                    help="start a simulator and robots for every episode (default: a team's processes are kept "
                         "for up to 10 seeds, each episode a reset over Zenoh; with --in-process --jobs N, a "
                         "worker process is kept for each job; the same results, less start-up)")
    ev.add_argument("--in-process", action="store_true",
                    help="each team episode as one process over an in-process bus (`camon run --in-process`): "
                         "the same results as real runs, a little faster")
    ev.add_argument("--context-tokens", type=positive_int, metavar="N",
                    help="every robot's prompt budget, as for camon run (default: no limit)")
    ev.add_argument("--timeout", type=float, help="give up on an episode after this many seconds")
    ev.add_argument("--keep-logs", action="store_true",
                    help="keep every episode's logs in DIR/logs/<episode>/ (default: only those of failed ones)")
    ev.add_argument("--record", action="store_true",
                    help="record each episode to MCAP and keep DIR/recordings/<episode>.mcap of those that failed "
                         "or did not find every goal (each episode its own processes)")
    ev.add_argument("--out", required=True, metavar="DIR",
                    help="where episodes/, table.md, table.json and the PNG plots go; run again to resume")

    rt = sub.add_parser("router", help="a Zenoh router for a team's hosts (a Python session in router mode)")
    add_zenoh_args(rt, modes=("router",), default_mode="router", what="another router")

    dash = sub.add_parser("dashboard", help="a live web page of a team's messages, latencies, leader and score, "
                                            "with Prometheus /metrics")
    dash.add_argument("--team", default="default", help="the team to watch: keys camon/<team>/**")
    add_zenoh_args(dash, what="a router or the simulator (default tcp/127.0.0.1:7447)")
    dash.add_argument("--host", default="127.0.0.1", help="address the web server listens on (default 127.0.0.1)")
    dash.add_argument("--port", type=int, default=8765, help="web server port (default 8765)")

    from camon.tools.recorder import add_record_args
    from camon.tools.replay import add_replay_args

    add_record_args(sub.add_parser("record", help="record a team's messages to an MCAP file (Foxglove opens it)"))
    add_replay_args(sub.add_parser("replay", help="the dashboard, or a summary, from an MCAP recording"))

    bench = sub.add_parser("bench", help="measure figures against their limits, in the same run")
    bsub = bench.add_subparsers(dest="bench", required=True, metavar="BENCH")
    sim = bsub.add_parser("sim", help="robot-steps/s served over Zenoh vs the raw in-process render loop")
    sim.add_argument("--robots", type=int_list, default=[1, 3, 8], help="robot counts (default 1,3,8)")
    sim.add_argument("--rounds", type=int, default=150, help="lockstep rounds measured per count (default 150)")
    sim.add_argument("--seed", type=int, default=1)
    sim.add_argument("--width", type=int, default=320)
    sim.add_argument("--height", type=int, default=240)
    sim.add_argument("--json", action="store_true", help="print one JSON list of rows")
    sim.add_argument("--record", action="store_true",
                     help="also serve each count with `camon record` listening: served steps/s with the recorder "
                          "vs without it, in the same run")
    mot = bsub.add_parser("motion", help="milliseconds per planning step of a robot on real episodes")
    mot.add_argument("--seeds", type=seed_range, default=[0, 1, 2], help="seeds, e.g. 0-2 or 1,4 (default 0,1,2)")
    mot.add_argument("--max-steps", type=int, default=400, help="steps per episode (default 400)")
    mot.add_argument("--json", action="store_true", help="print one JSON list of rows")
    comm = bsub.add_parser("comm", help="leader ask round trip vs a raw Zenoh get; messages per consultation "
                                        "by organization and team size")
    comm.add_argument("--robots", type=int_list, default=[2, 4, 8], help="team sizes (default 2,4,8)")
    comm.add_argument("--organizations", default="camon,broadcast",
                      help="comma-separated (default camon,broadcast)")
    comm.add_argument("--asks", type=int, default=150, help="leader asks per robot for the round trip")
    comm.add_argument("--max-steps", type=int, default=120, help="steps of each counting episode (default 120)")
    comm.add_argument("--team-asks", type=nonneg_int, default=10,
                      help="asks per robot of the team at size: N robot processes asking their migrating leader, "
                           "for each --robots size (default 10; 0: none)")
    comm.add_argument("--team-rate", type=positive_number,
                      help="the team at size's asks a second, in all (default 4: four times an episode's here)")
    comm.add_argument("--team-only", action="store_true", help="only the team at size")
    comm.add_argument("--json", action="store_true", help="print one JSON list of rows")
    fo = bsub.add_parser("failover", help="SIGKILL the leader at random moments: time to the next served decision "
                                          "vs the liveliness delete time")
    fo.add_argument("--kills", type=int, default=20, help="leaders killed (default 20)")
    fo.add_argument("--robots", type=int, default=4, help="team size (default 4)")
    fo.add_argument("--seed", type=int, default=0, help="seed of the kill moments (default 0)")
    fo.add_argument("--json", action="store_true", help="print one JSON list of rows")
    perc = bsub.add_parser("perception", help="map, waypoint-graph and room-segmentation times per update")
    perc.add_argument("--seeds", type=seed_range, default=[0, 1, 2], help="seeds, e.g. 0-2 or 1,4 (default 0,1,2)")
    perc.add_argument("--json", action="store_true", help="print one JSON list of rows")
    pr = bsub.add_parser("prompt", help="language-model tokens per decision and per episode by organization and "
                                        "team size, against camon's member prompt at the smallest size")
    pr.add_argument("--robots", type=int_list, default=[2, 4, 8, 16], help="team sizes (default 2,4,8,16)")
    pr.add_argument("--organizations", default="camon,broadcast,fixed-leader",
                    help="comma-separated (default camon,broadcast,fixed-leader)")
    pr.add_argument("--seeds", type=seed_range, default=[1], help="episode seeds per row (default 1)")
    pr.add_argument("--max-steps", type=positive_int, default=150, help="steps of each episode (default 150)")
    pr.add_argument("--house", default="medium", choices=HOUSE_SIZES, help="house size (default medium)")
    pr.add_argument("--plot", metavar="PNG", help="also draw tokens per decision and per episode by team size")
    pr.add_argument("--json", action="store_true", help="print one JSON list of rows")
    hou = bsub.add_parser("houses", help="milliseconds to generate one house, per size, vs the 1 s bound")
    hou.add_argument("--seeds", type=seed_range, default=list(range(20)), help="seeds (default 0-19)")
    hou.add_argument("--json", action="store_true", help="print one JSON list of rows")
    solo = sub.add_parser("solo", help="in-process episodes of one team without communication (independent "
                                       "robots, or the greedy frontier explorer), as a table")
    solo.add_argument("--seeds", type=seed_range, default=list(range(20)), help="seeds, e.g. 0-19 or 1,4,7")
    solo.add_argument("--agents", type=int, default=1, help="robots (default 1)")
    solo.add_argument("--goals", type=int, default=4, help="goal categories (default 4)")
    solo.add_argument("--house", default="medium", choices=HOUSE_SIZES, help="house size (default medium)")
    solo.add_argument("--max-steps", type=int, default=1000, help="step budget (default 1000)")
    solo.add_argument("--explorers", default="camon,greedy",
                      help="comma-separated: camon (rooms + planner), greedy (nearest frontier)")
    solo.add_argument("--json", metavar="FILE", help="also write every episode's result as JSON")
    check = sub.add_parser("llm-check", help="send one member and one leader prompt to a model endpoint and "
                                              "say whether its answers are valid and how long they took")
    check.add_argument("--base-url", required=True,
                       help="OpenAI-compatible API root, e.g. http://127.0.0.1:8000/v1")
    check.add_argument("--model", required=True, help="model name the endpoint knows")
    check.add_argument("--api-key-env", default="OPENAI_API_KEY",
                       help="environment variable holding the API key (default OPENAI_API_KEY; unset: no key)")
    check.add_argument("--timeout", type=float, default=60.0, help="seconds per request (default 60)")
    check.add_argument("--retries", type=int, default=2, help="retries on 429, 5xx and timeouts (default 2)")
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if args.command == "run":
        return _run(args)
    if args.command == "bench":
        return _bench(args)
    if args.command == "llm-check":
        return _llm_check(args)
    if args.command == "solo":
        return _solo(args)
    if args.command == "dashboard":
        return _dashboard(args)
    if args.command == "eval":
        return _eval(args)
    if args.command == "router":
        return _router(args)
    if args.command == "record":
        from camon.tools.recorder import run_record

        return run_record(args)
    if args.command == "replay":
        from camon.tools.replay import run_replay

        return run_replay(args)
    return 2


def _router(args) -> int:
    from camon.bus.process import stop_on_signals
    from camon.bus.zconf import ConfigError
    from camon.tools.router import run_router

    if not args.listen and not args.config:
        print("camon router: give --listen ENDPOINT or a --config file with listen endpoints", file=sys.stderr)
        return 2
    stop = stop_on_signals()
    try:
        return run_router(config_from_args(args), stop, ", ".join(args.listen) or "the endpoints of "
                          + (args.config or "the defaults"))
    except ConfigError as e:
        print(f"camon router: {e}", file=sys.stderr)
        return 2


def _eval(args) -> int:
    from camon.bus.process import stop_on_signals
    from camon.tools.evaluate import EvalConfig, run_eval

    cfg = EvalConfig(organizations=[o.strip() for o in args.organizations.split(",") if o.strip()],
                     agents=args.agents, seeds=args.seeds, out=args.out, goals=args.goals, max_steps=args.max_steps,
                     house=args.house, greedy=args.greedy, timeout_s=args.timeout, baseline=args.baseline,
                     cluster=args.cluster, jobs=args.jobs, keep_processes=not args.fresh_processes,
                     in_process=args.in_process, keep_logs=args.keep_logs, record=args.record,
                     extra={"context_tokens": args.context_tokens} if args.context_tokens else {})
    try:
        cfg.validate()
    except ValueError as e:
        print(f"camon eval: {e}", file=sys.stderr)
        return 2
    from camon.tools.cluster import ClusterError

    stop = stop_on_signals()
    try:
        table = run_eval(cfg, stop=stop)
    except ClusterError as e:
        print(f"camon eval: {e}", file=sys.stderr)
        return 1
    print((Path(args.out) / "table.md").read_text())
    print(f"wrote {args.out}/table.md, table.json and {', '.join(Path(p).name for p in table['plots'])}")
    if stop.is_set():
        return 130
    return 1 if table["missing"] else 0


def _dashboard(args) -> int:
    from camon.bus.zconf import ConfigError
    from camon.protocol import Keys
    from camon.tools.dashboard.app import serve

    try:
        Keys(args.team)
        conf = config_from_args(args, connect_default=[] if args.config else ["tcp/127.0.0.1:7447"])
        if not 1 <= args.port <= 65535:
            raise ValueError(f"--port must be 1..65535, got {args.port}")
    except (ValueError, ConfigError) as e:
        print(f"camon dashboard: {e}", file=sys.stderr)
        return 2
    try:
        return serve(args.team, conf, args.host, args.port)
    except ConfigError as e:
        print(f"camon dashboard: {e}", file=sys.stderr)
        return 2
    except OSError as e:
        print(f"camon dashboard: cannot serve on {args.host}:{args.port}: {e}", file=sys.stderr)
        return 1


def _solo(args) -> int:
    from camon.tools.solo import solo_command

    return solo_command(args)


def _llm_check(args) -> int:
    from camon.planning.chat import ChatClient
    from camon.tools.llmcheck import llm_check

    try:
        chat = ChatClient(args.base_url, args.model, api_key_env=args.api_key_env, timeout_s=args.timeout,
                          max_retries=args.retries)
    except ValueError as e:
        print(f"camon llm-check: {e}", file=sys.stderr)
        return 2
    ok = llm_check(chat, sys.stdout)
    print("model OK: both answers valid" if ok else "model NOT usable as is: the robots would fall back to the "
          "commonsense planner", file=sys.stdout)
    return 0 if ok else 1


def _run(args) -> int:
    from camon.bus.process import stop_on_signals
    from camon.tools.launcher import RunConfig, RunError, in_process_check, run_episode, run_in_process
    from camon.tools.report import format_table, write_json

    cfg = RunConfig(agents=args.agents, seed=args.seed, goals=args.goals, max_steps=args.max_steps, house=args.house,
                    clock=args.clock, team=args.team, policy=args.policy, organization=args.organization,
                    planner=args.planner, describer=args.describer, chaos=args.chaos, lease_ms=args.lease_ms,
                    llm_base_url=args.llm_base_url, llm_model=args.llm_model, context_tokens=args.context_tokens,
                    log_dir=args.log_dir, record=args.record, endpoint=args.endpoint, starts=args.starts,
                    goto=args.goto,
                    timeout_s=args.timeout, dashboard_port=args.dashboard, dashboard_linger_s=args.dashboard_linger)
    try:
        cfg.validate()
        if args.in_process:
            in_process_check(cfg)
    except ValueError as e:
        print(f"camon run: {e}", file=sys.stderr)
        return 2
    stop = stop_on_signals()
    try:
        result = (run_in_process if args.in_process else run_episode)(cfg, progress=not args.quiet, stop=stop)
    except RunError as e:
        print(f"camon run: {e}", file=sys.stderr)
        return 130 if stop.is_set() else 1
    print(format_table(result))
    if args.out:
        write_json(result, args.out)
        print(f"\nwrote {args.out}")
    return 0


def _bench(args) -> int:
    from camon.tools import bench, benchworld

    if args.bench == "sim":
        if args.rounds < 10:
            print("camon bench sim: --rounds must be at least 10", file=sys.stderr)
            return 2
        rows = bench.bench_sim(args.robots, args.seed, args.rounds, args.width, args.height, record=args.record)
        bench.print_rows(rows, args.json, targets={("sim_steps_per_s", 3): 0.8,
                                                   **{("recorded_steps_per_s", n): 0.95 for n in args.robots}})
        return 0
    if args.bench == "failover":
        from camon.tools.benchfailover import bench_failover

        if args.kills < 1 or not 2 <= args.robots <= 16:
            print("camon bench failover: --kills must be positive and --robots 2..16", file=sys.stderr)
            return 2
        rows = bench_failover(args.kills, args.robots, args.seed)
        if args.json:
            print(__import__("json").dumps(rows))
        else:
            print(f"{'figure':<14}{'stat':<6}{'value ms':>10}{'limit ms':>10}{'ratio':>8}  target p50 <= 50 ms")
            for r in rows:
                print(f"{r['figure']:<14}{r['params']['stat']:<6}{r['value']:>10.1f}{r['limit']:>10.1f}"
                      f"{r['ratio']:>8.2f}")
            print(f"limit: {rows[0]['params']['limit_is']}; {rows[0]['params']['kills']} kills, "
                  f"{len(rows[0]['params']['skipped'])} without a served decision or a delete within 10 s")
        return 0
    if args.bench == "comm":
        orgs = [o.strip() for o in args.organizations.split(",") if o.strip()]
        bad = [o for o in orgs if o not in Organization.choices()]
        if bad or not orgs:
            print(f"camon bench comm: unknown organization(s) {bad or orgs}", file=sys.stderr)
            return 2
        if args.team_only and not args.team_asks:
            print("camon bench comm: --team-only needs --team-asks above 0", file=sys.stderr)
            return 2
        if any(n < 2 for n in args.robots):
            print(f"camon bench comm: team sizes must be at least 2, got {args.robots}", file=sys.stderr)
            return 2
        rows = bench.bench_comm(args.robots, orgs, args.asks, args.max_steps, team_asks=args.team_asks,
                                team_rate=args.team_rate, team_only=args.team_only)
        bench.print_comm_rows(rows, args.json)
        return 0
    if args.bench == "prompt":
        from camon.tools import benchprompt

        orgs = [o.strip() for o in args.organizations.split(",") if o.strip()]
        bad = [o for o in orgs if o not in Organization.choices() or o == "independent"]
        if bad or not orgs or any(not 1 <= n <= 64 for n in args.robots):
            print(f"camon bench prompt: organizations must be among camon, broadcast, fixed-leader (got "
                  f"{bad or orgs}) and team sizes 1..64 (got {args.robots})", file=sys.stderr)
            return 2
        rows = benchprompt.bench_prompt(args.robots, orgs, args.seeds, args.max_steps, args.house)
        benchprompt.print_rows(rows, args.json)
        if args.plot:
            print(f"wrote {benchprompt.plot(rows, args.plot)}", file=sys.stderr)
        return 0
    if args.bench == "motion":
        rows = benchworld.bench_motion(args.seeds, args.max_steps)
        bench.print_ms_rows(rows, args.json, targets={("motion_step_ms", "p50"): 15.0})
        return 0
    if args.bench == "houses":
        rows = benchworld.bench_houses(args.seeds)
        bench.print_ms_rows(rows, args.json)
        return 0
    if args.bench == "perception":
        rows = benchworld.bench_perception(args.seeds)
        bench.print_ms_rows(rows, args.json, targets={("map_update_ms", "p50"): 10.0})
        return 0
    return 2


if __name__ == "__main__":
    sys.exit(main())
