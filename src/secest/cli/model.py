"""``secest analyze`` and ``secest design``: a model's eigenvector test, and the secure gain
against LQR, printed as tables (or JSON) with the robustness figures."""

from __future__ import annotations

import argparse
import json
import time
from collections.abc import Sequence

import numpy as np

from .._validation import InputError, as_int
from ..analysis import CorrectabilityReport, analyze, certified_budget
from ..io import load_model
from ..systems import LTISystem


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


def add_commands(sub) -> None:
    """Register ``analyze`` and ``design``."""
    p = sub.add_parser("analyze", help="eigenvector test: supports, correctable q, horizon")
    p.add_argument("model", help="model file (TOML with A, C, optional B, dt, sensors)")
    p.add_argument("--q", type=int, default=None, help="attacked sensors per step for the horizon")
    p.add_argument("--horizon", type=int, default=None,
                   help="window length for the robustness figures (default: Theorem 1's)")
    p.add_argument("--noise-std", type=float, default=0.01,
                   help="sensor noise std the robustness figures are for (default 0.01)")
    p.add_argument("--json", action="store_true", help="print JSON instead of a table")
    p.set_defaults(func=cmd_analyze)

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
    p.set_defaults(func=cmd_design)


def cmd_analyze(args: argparse.Namespace) -> int:
    # a horizon of 0 is an error, not "Theorem 1's" (the default is None)
    horizon = None if args.horizon is None else as_int("--horizon", args.horizon, low=1)
    from ..conditioning import MAX_WINDOW_ROWS

    system = load_model(args.model)
    longest = MAX_WINDOW_ROWS // system.n_sensors
    if horizon is not None and horizon > longest:
        raise InputError(
            f"--horizon must be at most {longest} for the robustness figures (a window of at "
            f"most MAX_WINDOW_ROWS={MAX_WINDOW_ROWS} rows on {system.n_sensors} sensors); "
            f"got {horizon}"
        )
    report = analyze(system, q=args.q)
    T = report.horizon if horizon is None else horizon
    rob, why = _robustness(system, report.q, T, args.noise_std)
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
    from ..design._plant import weight
    from ..io import ModelFileError, load_toml, read_matrix, system_from_mapping

    if (args.model is None) == (not args.quadrotor):
        raise InputError("design needs a MODEL file or --quadrotor (exactly one of them)")
    measure = None if args.measure is None else [s.strip() for s in args.measure.split(",")]
    if args.quadrotor:
        from ..models import quadrotor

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
    sizes = {"Q": (system.n_states, "n_states"), "R": (system.n_inputs, "n_inputs")}
    for key, (size, label) in sizes.items():
        if weights[key] is None:
            continue
        W = read_matrix(weights[key], key, str(args.model))
        try:  # checked here, where the file can be named (the design checks it again)
            weights[key] = weight(key, W, size, f"{label}={size}", definite=key == "R")
        except InputError as err:
            raise ModelFileError(f"{args.model}: {err}") from err
    return system.A, system.B, system.C, weights["Q"], weights["R"], system.sensor_names


def cmd_design(args: argparse.Namespace) -> int:
    from ..design import design_secure_gain
    from ..io import write_json_atomic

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


def _robustness(system, q: int | None, horizon: int | None, noise_std: float):
    """The robustness report at ``(q, horizon)``, or None (with the reason) without a horizon."""
    from ..conditioning import MAX_WINDOW_ROWS, robustness

    if noise_std <= 0:
        raise InputError(f"--noise-std must be > 0; got {noise_std}")
    if horizon is None or q is None:
        return None, "robustness: no horizon (Theorem 1 gives none here; pass --horizon)"
    if horizon * system.n_sensors > MAX_WINDOW_ROWS:
        return None, (f"robustness: not computed, the window T={horizon} is longer than "
                      f"{MAX_WINDOW_ROWS // system.n_sensors} steps (MAX_WINDOW_ROWS="
                      f"{MAX_WINDOW_ROWS} rows); pass a shorter --horizon")
    return robustness(system, horizon, q, noise_std=noise_std), None
