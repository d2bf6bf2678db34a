"""`camon`: the umbrella command (run, bench, llm-check)."""

from __future__ import annotations

import argparse
import sys

from camon import __version__


def _int_list(text: str) -> list[int]:
    try:
        values = [int(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a comma-separated list of integers, got {text!r}") from None
    if not values or any(v < 1 for v in values):
        raise argparse.ArgumentTypeError(f"expected positive integers, got {text!r}")
    return values


def _int_list0(text: str) -> list[int]:
    try:
        values = [int(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a comma-separated list of integers, got {text!r}") from None
    if not values or any(v < 0 for v in values):
        raise argparse.ArgumentTypeError(f"expected non-negative integers, got {text!r}")
    return values


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="camon", description="CAMON runtime: cooperative multi-robot object navigation.")
    p.add_argument("--version", action="version", version=f"camon {__version__}")
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")

    run = sub.add_parser("run", help="run one episode: the simulator and one process per robot on this machine")
    run.add_argument("--agents", type=int, default=3, help="number of robots (default 3)")
    run.add_argument("--seed", type=int, default=1, help="episode seed: house, goals, start poses (default 1)")
    run.add_argument("--goals", type=int, default=3, help="number of goal categories (default 3)")
    run.add_argument("--max-steps", type=int, default=500, help="step budget of each robot (default 500)")
    run.add_argument("--clock", default="lockstep", choices=("lockstep", "realtime"))
    run.add_argument("--team", default="default", help="team name: keys live under camon/<team>/")
    run.add_argument("--policy", default="random-walk", choices=("random-walk", "scripted"),
                     help="robot policy (default random-walk)")
    run.add_argument("--out", metavar="FILE", help="write the result as JSON")
    run.add_argument("--log-dir", metavar="DIR", help="where the processes' logs go (default: a new temp dir)")
    run.add_argument("--timeout", type=float, help="give up after this many seconds")
    run.add_argument("--quiet", action="store_true", help="no progress line")

    bench = sub.add_parser("bench", help="measure figures against their limits, in the same run")
    bsub = bench.add_subparsers(dest="bench", required=True, metavar="BENCH")
    sim = bsub.add_parser("sim", help="robot-steps/s served over Zenoh vs the raw in-process render loop")
    sim.add_argument("--robots", type=_int_list, default=[1, 3, 8], help="robot counts (default 1,3,8)")
    sim.add_argument("--rounds", type=int, default=150, help="lockstep rounds measured per count (default 150)")
    sim.add_argument("--seed", type=int, default=1)
    sim.add_argument("--width", type=int, default=320)
    sim.add_argument("--height", type=int, default=240)
    sim.add_argument("--json", action="store_true", help="print one JSON list of rows")
    perc = bsub.add_parser("perception", help="map, waypoint-graph and room-segmentation times per update")
    perc.add_argument("--seeds", type=_int_list0, default=[0, 1, 2], help="tour seeds (default 0,1,2)")
    perc.add_argument("--json", action="store_true", help="print one JSON list of rows")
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
    return 2


def _llm_check(args) -> int:
    from camon.chat import ChatClient
    from camon.llmcheck import llm_check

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
    from camon.launcher import RunConfig, RunError, format_table, run_episode, write_json
    from camon.proc import stop_on_signals

    cfg = RunConfig(agents=args.agents, seed=args.seed, goals=args.goals, max_steps=args.max_steps,
                    clock=args.clock, team=args.team, policy=args.policy, log_dir=args.log_dir,
                    timeout_s=args.timeout)
    try:
        cfg.validate()
    except ValueError as e:
        print(f"camon run: {e}", file=sys.stderr)
        return 2
    stop = stop_on_signals()
    try:
        result = run_episode(cfg, progress=not args.quiet, stop=stop)
    except RunError as e:
        print(f"camon run: {e}", file=sys.stderr)
        return 130 if stop.is_set() else 1
    print(format_table(result))
    if args.out:
        write_json(result, args.out)
        print(f"\nwrote {args.out}")
    return 0


def _bench(args) -> int:
    from camon import bench

    if args.bench == "sim":
        if args.rounds < 10:
            print("camon bench sim: --rounds must be at least 10", file=sys.stderr)
            return 2
        rows = bench.bench_sim(args.robots, args.seed, args.rounds, args.width, args.height)
        bench.print_rows(rows, args.json, targets={("sim_steps_per_s", 3): 0.8})
        return 0
    if args.bench == "perception":
        rows = bench.bench_perception(args.seeds)
        bench.print_ms_rows(rows, args.json, targets={("map_update_ms", "p50"): 10.0})
        return 0
    return 2


if __name__ == "__main__":
    sys.exit(main())
