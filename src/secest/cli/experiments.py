"""``secest run``, ``secest reproduce`` and ``secest sweep``: scenario runs, the paper's figures
and Monte-Carlo sweeps, each written to an output folder."""

from __future__ import annotations

import argparse
import json
import os

from ..progress import Progress
from ._common import UsageError, check_out, check_seed, check_workers


def add_commands(sub) -> None:
    """Register ``sweep``, ``run`` and ``reproduce``."""
    p = sub.add_parser("sweep", help="Monte-Carlo sweep of decoders over a grid (TOML config)")
    p.add_argument("config", help="sweep config (TOML: [sweep], [grid], [system], [decoders.*])")
    p.add_argument("--out", required=True, help="output folder (resumes a sweep found there)")
    p.add_argument("--workers", type=int, default=os.cpu_count() or 1,
                   help="worker processes (default: the CPU count; 0: run in this process)")
    p.add_argument("--engine", choices=("process", "dask"), default="process",
                   help="process pool (default) or a Dask LocalCluster")
    p.add_argument("--scheduler", default=None,
                   help="address of a running Dask scheduler (implies --engine dask)")
    p.add_argument("--no-plot", action="store_true", help="do not draw phase.png")
    p.set_defaults(func=cmd_sweep)

    p = sub.add_parser("run",
                       help="run one scenario (TOML file or shipped name); --list lists them")
    p.add_argument("scenario", nargs="?", help="scenario file, or the name of a shipped one")
    p.add_argument("--out", help="output folder (config, metrics.json, trajectories.npz, PNGs)")
    p.add_argument("--seed", type=int, default=None, help="override the scenario's seed")
    p.add_argument("--list", action="store_true", help="list the shipped scenarios")
    p.set_defaults(func=cmd_run)

    p = sub.add_parser("reproduce",
                       help="the paper's two scenarios: four figures and a results table")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--quick", action="store_true", help="short runs with the same structure (CI)")
    p.add_argument("--seed", type=int, default=None, help="override the scenarios' seed")
    p.add_argument("--workers", type=int, default=2,
                   help="worker processes for the runs (default 2; 0 or 1: this process)")
    p.set_defaults(func=cmd_reproduce)


def cmd_sweep(args: argparse.Namespace) -> int:
    from ..experiments.sweep import (
        format_phase_table,
        load_sweep_config,
        make_executor,
        run_sweep,
    )

    check_workers(args.workers)
    check_out(args.out)
    cfg = load_sweep_config(args.config)
    executor, close = make_executor(args.workers, engine=args.engine, scheduler=args.scheduler)
    try:
        result = run_sweep(cfg, args.out, executor=executor, plot=not args.no_plot)
    finally:
        close()
    print(format_phase_table(result.rows))
    print(f"\n{len(result.rows)} cells ({result.computed} computed, {result.reused} reused) in "
          f"{result.elapsed:.1f} s; results in {result.results_csv}")
    return 0


def cmd_run(args: argparse.Namespace) -> int:
    from ..experiments.scenario import run_scenario, write_run
    from ..scenarios import list_scenarios, load_scenario

    if args.list:
        for name in list_scenarios():
            print(f"{name:14s} {load_scenario(name).description}")
        return 0
    if args.scenario is None:
        raise UsageError("secest run: give a SCENARIO file or name, or --list")
    if args.out is None:
        raise UsageError("secest run: the following arguments are required: --out")
    check_seed(args.seed)
    check_out(args.out)
    scenario = load_scenario(args.scenario)
    if args.seed is not None:
        scenario = scenario.replace(seed=args.seed)
    run = run_scenario(scenario, Progress())
    paths = write_run(run, args.out)
    print(json.dumps(run.metrics, indent=2))
    print(f"wrote {len(paths)} files to {args.out}")
    return 0


def cmd_reproduce(args: argparse.Namespace) -> int:
    from ..experiments.reproduce import format_results, reproduce

    check_seed(args.seed)
    check_workers(args.workers)
    check_out(args.out)
    results = reproduce(args.out, quick=args.quick, seed=args.seed, workers=args.workers,
                        progress=Progress())
    print(format_results(results))
    print(f"wrote figures, results.json and results.md to {args.out}")
    return 0
