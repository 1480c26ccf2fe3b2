"""The ``secest`` command line: parse, call the library, write results, print.

Every subcommand is a function ``_cmd_<name>(args) -> int`` registered in ``_build_parser``.
Errors a user can cause (bad values: ``InputError``; files that cannot be read or written:
``OSError``) print one line ``secest: error: …`` and exit 2. Anything else is a bug of secest:
one line ``secest: internal error: <type>: <message> (run with --debug for the traceback)``
and exit 3. ``--debug`` (before or after the command) lets every exception propagate, with its
traceback.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
import tomllib
from collections.abc import Sequence

import numpy as np

from . import __version__
from ._validation import InputError
from .analysis import CorrectabilityReport, analyze, certified_budget
from .io import load_model
from .systems import LTISystem

#: Exit codes: 0 success, 1 a command's own "did not succeed" (e.g. a failed design), 2 a user
#: error (bad arguments, values or files), 3 an internal error (a bug: please report it), 130
#: interrupted.
EXIT_USAGE = 2
EXIT_INTERNAL = 3
EXIT_INTERRUPTED = 130

_DEBUG_HELP = "on any error, show the full traceback instead of one line"


class _Parser(argparse.ArgumentParser):
    """argparse that reports errors on one line."""

    def error(self, message: str):  # type: ignore[override]
        raise _UsageError(f"{self.prog}: {message}")


class _CommandParser(_Parser):
    """The parser of a subcommand: also takes the global ``--debug`` after the command name.

    SUPPRESS keeps a subcommand from resetting a ``--debug`` given before the command.
    """

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.add_argument("--debug", action="store_true", default=argparse.SUPPRESS,
                          help=_DEBUG_HELP)


class _UsageError(Exception):
    pass


def format_report(report: CorrectabilityReport, names: Sequence[str] | None = None) -> str:
    """A readable table of an analysis report."""
    lines = [f"{'#':>3}  {'eigenvalue':>22}  {'support':>7}  {'margin':>8}"]
    for i, (lam, s, m) in enumerate(
        zip(report.eigenvalues, report.supports, report.margins, strict=True)
    ):
        ev = f"{lam.real:.6g}" if abs(lam.imag) < 1e-12 else f"{lam.real:.5g}{lam.imag:+.5g}j"
        lines.append(f"{i:>3}  {ev:>22}  {s:>4}/{report.n_sensors:<2}  {m:>8.4f}")
    q = report.max_correctable
    lines.append("")
    lines.append(
        f"sensors (p):              {report.n_sensors}"
        + (f"  {', '.join(names)}" if names else "")
    )
    lines.append(f"theorem 1 applies:        {'yes' if report.theorem_applies else 'no'}")
    lines.append(
        "max correctable q:        "
        + (str(q) if q is not None else f"unknown (eigenvector bound {report.upper_bound})")
    )
    lines.append(f"smallest margin:          {float(np.min(report.margins)):.4f}")
    lines.append(
        f"horizon T for q={report.q}:"
        + " " * max(1, 9 - len(str(report.q)))
        + (str(report.horizon) if report.horizon is not None else "none")
    )
    for reason in report.reasons:
        lines.append(f"note: {reason}")
    return "\n".join(lines)


def _robustness(system, q: int | None, horizon: int | None, noise_std: float):
    """The robustness report at ``(q, horizon)``, or None (with the reason) without a horizon."""
    from .conditioning import robustness

    if noise_std <= 0:
        raise InputError(f"--noise-std must be > 0; got {noise_std}")
    if horizon is None or q is None:
        return None, "robustness: no horizon (Theorem 1 gives none here; pass --horizon)"
    return robustness(system, horizon, q, noise_std=noise_std), None


def _cmd_analyze(args: argparse.Namespace) -> int:
    system = load_model(args.model)
    report = analyze(system, q=args.q)
    rob, why = _robustness(system, report.q, args.horizon or report.horizon, args.noise_std)
    T = args.horizon or report.horizon
    budget = None if T is None else certified_budget(system, T)
    if args.json:
        print(json.dumps({**report.to_dict(),
                          "robustness": None if rob is None else rob.to_dict(),
                          "budget": None if budget is None else
                          {"horizon": T, "q": budget[0], "K": budget[1]}}, indent=2))
    else:
        print(format_report(report, system.sensor_names))
        print("window budget:  " + ("none certified (Theorem 1 gives no horizon)" if T is None
              else f"none certified at T={T}" if budget is None else
              f"any K = q*T = {budget[1]} attacked entries in T={T} steps, spread as they like "
              f"(q={budget[0]}; l0 budget={budget[1]})"))
        print(why if rob is None else rob.summary())
    return 0


DEFAULT_QUADROTOR_SENSORS = "p_x,p_y,p_z,theta_x,theta_y"


def _design_inputs(args: argparse.Namespace):
    """(A0, B, C, Q, R, sensor names) from ``--quadrotor`` or a model file."""
    from .io import ModelFileError, _matrix, load_toml, system_from_mapping

    if (args.model is None) == (not args.quadrotor):
        raise InputError("design needs a MODEL file or --quadrotor (exactly one of them)")
    measure = None if args.measure is None else [s.strip() for s in args.measure.split(",")]
    if args.quadrotor:
        from .models import quadrotor

        quad = quadrotor()
        names = tuple(measure or DEFAULT_QUADROTOR_SENSORS.split(","))
        return quad.A0, quad.B, quad.measure(*names), quad.Q, quad.R, names
    data = dict(load_toml(args.model))
    weights = {key: data.pop(key, None) for key in ("Q", "R")}
    system = system_from_mapping(data, source=str(args.model))
    if system.B is None:
        raise ModelFileError(f"{args.model}: missing key 'B' (design needs the input matrix)")
    if measure is not None:
        system = system.with_sensors(measure)
    Q, R = (None if weights[k] is None else _matrix(weights[k], k, str(args.model)) for k in "QR")
    return system.A, system.B, system.C, Q, R, system.sensor_names


def format_design(design, names: Sequence[str]) -> str:
    """Side-by-side table of the LQR reference and the secure design."""
    lq, se = design.lqr_report, design.report
    rows = [
        ("theorem 1 applies", "yes" if lq.theorem_applies else "no",
         "yes" if se.theorem_applies else "no"),
        ("supports", " ".join(map(str, lq.supports)), " ".join(map(str, se.supports))),
        ("smallest margin", f"{np.min(lq.margins):.4f}", f"{design.margin:.4f}"),
        ("max correctable q",
         str(lq.max_correctable) if lq.max_correctable is not None
         else f"unknown (bound {lq.upper_bound})",
         str(se.max_correctable) if se.max_correctable is not None
         else f"unknown (bound {se.upper_bound})"),
        ("horizon T", str(lq.horizon) if lq.horizon is not None else "none",
         str(se.horizon) if se.horizon is not None else "none"),
        ("cost trace(X)", f"{design.lqr.cost:.6g}", f"{design.cost:.6g}"),
        ("cost ratio", "1.000", f"{design.cost_ratio:.3f}"),
        ("gain norm |G|_2", f"{design.lqr.gain_norm:.4g}", f"{design.gain_norm:.4g}"),
        ("gain ratio", "1.000", f"{design.gain_ratio:.3f}"),
        (f"sigma_min, {design.sigma_q} lost",
         f"{design.lqr_sigma_min:.3g}", f"{design.sigma_min:.3g}"),
    ]
    width = max(len(r[1]) for r in rows) + 2
    lines = [f"sensors (p={len(names)}): {', '.join(names)}", "",
             f"{'':<20}{'LQR':<{width}}secure"]
    lines += [f"{label:<20}{a:<{width}}{b}" for label, a, b in rows]
    lines.append("")
    lines.append("LQR poles:    " + ", ".join(
        f"{z.real:.4f}" if abs(z.imag) < 1e-12 else f"{z.real:.4f}{z.imag:+.4f}j"
        for z in design.lqr.poles))
    lines.append("secure poles: " + ", ".join(f"{z:.4f}" for z in design.poles))
    lines.append(("ok: " if design.success else "FAILED: ") + design.message)
    return "\n".join(lines)


def _cmd_design(args: argparse.Namespace) -> int:
    from .design import design_secure_gain
    from .io import write_json_atomic

    A0, B, C, Q, R, names = _design_inputs(args)
    wall, cpu = time.perf_counter(), time.process_time()
    design = design_secure_gain(
        A0, B, C, Q, R,
        cost_budget=args.cost_budget,
        gain_budget=None if args.gain_budget is not None and args.gain_budget <= 0
        else args.gain_budget,
        max_shift=args.max_shift,
        objective=args.objective,
        margin_floor=args.margin_floor,
        n_starts=args.starts,
        maxiter=args.maxiter,
        rng=args.seed,
    )
    wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
    closed = LTISystem(design.A_closed, C, sensor_names=names)
    rob, why = _robustness(closed, design.report.q, design.horizon, args.noise_std)
    summary = {"sensors": list(names), **design.to_dict()}
    summary["secure"]["robustness"] = None if rob is None else rob.to_dict()
    if args.output:
        write_json_atomic(args.output, summary)
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        print(format_design(design, names))
        print(f"design time: {cpu:.2f} s CPU ({wall:.2f} s wall), objective {design.objective}")
        print(why if rob is None else rob.summary())
    return 0 if design.success else 1


def _cmd_sweep(args: argparse.Namespace) -> int:
    from .experiments.sweep import format_phase_table, load_sweep_config, make_executor, run_sweep

    if args.workers < 0:
        raise InputError(f"--workers must be >= 0; got {args.workers}")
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


def _check_seed(seed: int | None) -> None:
    if seed is not None and seed < 0:
        raise InputError(f"--seed must be >= 0; got {seed}")


def _cmd_run(args: argparse.Namespace) -> int:
    from .experiments.scenario import Progress, run_scenario, write_run
    from .scenarios import list_scenarios, load_scenario

    if args.list:
        for name in list_scenarios():
            print(f"{name:14s} {load_scenario(name).description}")
        return 0
    if args.scenario is None:
        raise _UsageError("secest run: give a SCENARIO file or name, or --list")
    if args.out is None:
        raise _UsageError("secest run: the following arguments are required: --out")
    _check_seed(args.seed)
    scenario = load_scenario(args.scenario)
    if args.seed is not None:
        scenario = scenario.replace(seed=args.seed)
    run = run_scenario(scenario, Progress())
    paths = write_run(run, args.out)
    print(json.dumps(run.metrics, indent=2))
    print(f"wrote {len(paths)} files to {args.out}")
    return 0


def _cmd_reproduce(args: argparse.Namespace) -> int:
    from .experiments.reproduce import format_results, reproduce
    from .experiments.scenario import Progress

    _check_seed(args.seed)
    if args.workers < 0:
        raise InputError(f"--workers must be >= 0; got {args.workers}")
    results = reproduce(args.out, quick=args.quick, seed=args.seed, workers=args.workers,
                        progress=Progress())
    print(format_results(results))
    print(f"wrote figures, results.json and results.md to {args.out}")
    return 0


_NO_MATPLOTLIB = ("secest: note: matplotlib is not installed (pip install 'secest[plots]'); "
                  "no PNG written")


def _cmd_estimate(args: argparse.Namespace) -> int:
    from .telemetry.estimate import estimate_file, load_estimation_model

    model = load_estimation_model(args.model, noise_std=args.noise_std,
                                  process_std=args.process_std)
    summary = estimate_file(model, args.data, args.out, q=args.q, horizon=args.horizon,
                            method=args.method, plot=not args.no_plot)
    print(json.dumps(summary.to_dict(), indent=2))
    if not args.no_plot and "estimates.png" not in summary.files:
        print(_NO_MATPLOTLIB, file=sys.stderr)
    print(f"wrote {', '.join(summary.files)} to {args.out}")
    return 0


def _cmd_replay(args: argparse.Namespace) -> int:
    from .telemetry.replay import (
        ReplayConfig,
        format_metrics,
        load_attack,
        replay_log,
        write_replay,
    )
    from .telemetry.ulog import read_ulog

    config = ReplayConfig(
        axes=("n", "e", "d") if args.axis == "all" else (args.axis,),
        rate=args.rate, horizon=args.horizon, q=args.q, bias=not args.no_bias,
        sim_receivers=args.sim_receivers, t0=args.t0, t1=args.t1,
        attack=None if args.attack is None else load_attack(args.attack),
        seed=args.seed, method=args.method,
    )
    try:
        log = read_ulog(args.log)
    except ImportError as err:
        raise InputError(str(err)) from err
    def report(line: str) -> None:
        if line.startswith("warning: "):
            print(f"secest: {line}", file=sys.stderr, flush=True)
        else:
            print(line, flush=True)

    result = replay_log(log, config, report=report)
    files = write_replay(result, args.out, plot=not args.no_plot)
    print(format_metrics(result))
    if result.config.sim_receivers:
        print(f"simulated receivers: {', '.join(result.metrics()['simulated'])} (real GPS error "
              "series shifted in time)")
    print(f"replayed {result.t[-1] - result.t[0]:.1f} s in {result.elapsed_s:.2f} s")
    if not args.no_plot and not any(f.endswith(".png") for f in files):
        print(_NO_MATPLOTLIB, file=sys.stderr)
    print(f"wrote {', '.join(files)} to {args.out}")
    return 0


def _build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="secest",
                     description="Secure state estimation under sparse sensor attacks.")
    parser.add_argument("--version", action="version", version=f"secest {__version__}")
    parser.add_argument("--debug", action="store_true", help=_DEBUG_HELP)
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_CommandParser)

    p = sub.add_parser("analyze", help="eigenvector test: supports, correctable q, horizon")
    p.add_argument("model", help="model file (TOML with A, C, optional B, dt, sensors)")
    p.add_argument("--q", type=int, default=None, help="attacked sensors per step for the horizon")
    p.add_argument("--horizon", type=int, default=None,
                   help="window length for the robustness figures (default: Theorem 1's)")
    p.add_argument("--noise-std", type=float, default=0.01,
                   help="sensor noise std the robustness figures are for (default 0.01)")
    p.add_argument("--json", action="store_true", help="print JSON instead of a table")
    p.set_defaults(func=_cmd_analyze)

    p = sub.add_parser("design", help="secure feedback gain vs LQR: supports, margin, q, cost")
    p.add_argument("model", nargs="?", default=None,
                   help="model file (TOML with A0 as A, B, C; optional Q, R, default identity)")
    p.add_argument("--quadrotor", action="store_true", help="use the built-in quadrotor model")
    p.add_argument("--measure", default=None,
                   help="comma-separated sensors: state names for --quadrotor (default "
                   f"{DEFAULT_QUADROTOR_SENSORS}), sensor names of a model file (default all)")
    p.add_argument("--cost-budget", type=float, default=2.0, help="largest cost ratio vs LQR")
    p.add_argument("--gain-budget", type=float, default=2.0,
                   help="largest gain-norm ratio vs LQR (0: no limit)")
    p.add_argument("--max-shift", type=float, default=0.02, help="largest shift of each pole")
    p.add_argument("--objective", choices=("conditioning", "margin"), default="conditioning",
                   help="maximise the worst sensor-loss sigma_min (default) or the support margin")
    p.add_argument("--margin-floor", type=float, default=0.01,
                   help="smallest support margin the conditioning objective accepts")
    p.add_argument("--starts", type=int, default=None,
                   help="optimiser starts (default 6 for conditioning, 3 for margin)")
    p.add_argument("--maxiter", type=int, default=300,
                   help="optimiser iterations per start (margin) or of the refinement")
    p.add_argument("--seed", type=int, default=0, help="seed of the optimiser starts")
    p.add_argument("--noise-std", type=float, default=0.01,
                   help="sensor noise std the robustness figures are for (default 0.01)")
    p.add_argument("--output", default=None, help="also write the JSON summary to this file")
    p.add_argument("--json", action="store_true", help="print JSON instead of a table")
    p.set_defaults(func=_cmd_design)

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
    p.set_defaults(func=_cmd_sweep)

    p = sub.add_parser("run",
                       help="run one scenario (TOML file or shipped name); --list lists them")
    p.add_argument("scenario", nargs="?", help="scenario file, or the name of a shipped one")
    p.add_argument("--out", help="output folder (config, metrics.json, trajectories.npz, PNGs)")
    p.add_argument("--seed", type=int, default=None, help="override the scenario's seed")
    p.add_argument("--list", action="store_true", help="list the shipped scenarios")
    p.set_defaults(func=_cmd_run)

    p = sub.add_parser("reproduce",
                       help="the paper's two scenarios: four figures and a results table")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--quick", action="store_true", help="short runs with the same structure (CI)")
    p.add_argument("--seed", type=int, default=None, help="override the scenarios' seed")
    p.add_argument("--workers", type=int, default=2,
                   help="worker processes for the runs (default 2; 0 or 1: this process)")
    p.set_defaults(func=_cmd_reproduce)

    p = sub.add_parser("estimate",
                       help="secure estimation over your own measurements (model TOML + CSV)")
    p.add_argument("model", help="model file (TOML: A, C, optional B, dt, sensors, states, "
                   "inputs, noise_std, process_std)")
    p.add_argument("data", help="CSV: time, one column per sensor and per input (header names)")
    p.add_argument("--out", required=True, help="output folder (estimates.csv, summary.json, PNG)")
    p.add_argument("--q", type=int, default=None,
                   help="attacked sensors per step the window is sized for (default: the most "
                   "correctable)")
    p.add_argument("--horizon", type=int, default=None,
                   help="window length T (default: Theorem 1's for q)")
    p.add_argument("--method", default=None, help="decoding method (default: the library's)")
    p.add_argument("--noise-std", type=float, default=None,
                   help="measurement-noise std of every sensor (overrides noise_std in the model)")
    p.add_argument("--process-std", type=float, default=None,
                   help="process-noise std per state and step (overrides process_std; "
                   "default 1e-3)")
    p.add_argument("--no-plot", action="store_true", help="do not draw estimates.png")
    p.set_defaults(func=_cmd_estimate)

    p = sub.add_parser("replay",
                       help="replay a PX4 flight log (ULog) with injected spoofing (secest[ulog])")
    p.add_argument("log", help="PX4 ULog file (.ulg)")
    p.add_argument("--out", required=True, help="output folder (metrics.json, replay.npz, PNGs)")
    p.add_argument("--attack", default=None,
                   help="TOML with an [attack] table as in the scenario files (target names a "
                   "replay sensor, e.g. gps0.pos; start in s after t0); default a 1 m/s ramp on "
                   "gps0.pos from 10 s plus noise on one other sensor per step")
    p.add_argument("--axis", choices=("n", "e", "d", "all"), default="all",
                   help="axis to replay (NED); default all")
    p.add_argument("--sim-receivers", type=int, default=0,
                   help="add N simulated GPS receivers (the real GPS error series shifted in time)")
    p.add_argument("--t0", type=float, default=None, help="start, s since the log's start")
    p.add_argument("--t1", type=float, default=None, help="end, s since the log's start")
    p.add_argument("--q", type=int, default=1, help="attacked sensors per step to warn about")
    p.add_argument("--horizon", type=int, default=11, help="window length T (steps)")
    p.add_argument("--rate", type=float, default=10.0, help="model rate in Hz")
    p.add_argument("--no-bias", action="store_true", help="no accelerometer-bias state")
    p.add_argument("--method", default=None, help="decoding method (default: the library's)")
    p.add_argument("--seed", type=int, default=0, help="seed of the attack's noise")
    p.add_argument("--no-plot", action="store_true", help="do not draw the PNGs")
    p.set_defaults(func=_cmd_replay)
    return parser


def _one_line(text: str) -> str:
    return " ".join(text.split())


def _file_error_text(err: OSError) -> str:
    """``<file>: <reason>`` for an OSError (its ``str`` carries ``[Errno n]`` and quotes)."""
    reason = err.strerror or str(err) or type(err).__name__
    return f"{err.filename}: {reason}" if err.filename is not None else reason


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``secest`` command; returns the exit code.

    Returns
    -------
    int
        ``EXIT_USAGE`` (2) for a user error (bad arguments, ``InputError``, a file that cannot
        be read or written), ``EXIT_INTERNAL`` (3) for anything else, which is a bug: one line
        names the exception; ``--debug`` re-raises it with its traceback instead.
    """
    parser = _build_parser()
    debug = False
    try:
        args = parser.parse_args(argv)
        debug = args.debug
        return args.func(args)
    except _UsageError as err:
        print(f"{err} (see 'secest --help')", file=sys.stderr)
        return EXIT_USAGE
    except BrokenPipeError:
        # the reader (e.g. `| head`) went away: not an error of ours; keep Python from complaining
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 0
    except KeyboardInterrupt:
        if debug:
            raise
        print("secest: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except (InputError, tomllib.TOMLDecodeError) as err:
        if debug:
            raise
        print(f"secest: error: {_one_line(str(err))}", file=sys.stderr)
        return EXIT_USAGE
    except OSError as err:
        if debug:
            raise
        print(f"secest: error: {_one_line(_file_error_text(err))}", file=sys.stderr)
        return EXIT_USAGE
    except Exception as err:
        if debug:
            raise
        print(
            f"secest: internal error: {type(err).__name__}: {_one_line(str(err))} "
            "(run with --debug for the traceback)",
            file=sys.stderr,
        )
        return EXIT_INTERNAL


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
