"""``secest estimate`` and ``secest replay``: secure estimation over your own measurements
(a CSV stream) and over a PX4 flight log with injected spoofing."""

from __future__ import annotations

import argparse
import json
import sys

from .._validation import InputError
from ._common import NO_MATPLOTLIB, check_out


def add_commands(sub) -> None:
    """Register ``estimate`` and ``replay``."""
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
    p.set_defaults(func=cmd_estimate)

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
    p.set_defaults(func=cmd_replay)


def cmd_estimate(args: argparse.Namespace) -> int:
    from ..telemetry.estimate import estimate_file, load_estimation_model

    check_out(args.out)
    model = load_estimation_model(args.model, noise_std=args.noise_std,
                                  process_std=args.process_std)
    summary = estimate_file(model, args.data, args.out, q=args.q, horizon=args.horizon,
                            method=args.method, plot=not args.no_plot)
    print(json.dumps(summary.to_dict(), indent=2))
    if not args.no_plot and "estimates.png" not in summary.files:
        print(NO_MATPLOTLIB, file=sys.stderr)
    print(f"wrote {', '.join(summary.files)} to {args.out}")
    return 0


def cmd_replay(args: argparse.Namespace) -> int:
    from ..telemetry.replay import ReplayConfig, load_attack, replay_log
    from ..telemetry.replay_output import format_metrics, write_replay
    from ..telemetry.ulog import read_ulog

    check_out(args.out)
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
        print(NO_MATPLOTLIB, file=sys.stderr)
    print(f"wrote {', '.join(files)} to {args.out}")
    return 0
