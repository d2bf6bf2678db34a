"""The tools and commands: `camon` (run, eval, bench, dashboard, router, solo),
the launcher, the chaos injector, the evaluation, the benchmarks."""
