"""``secest reproduce``: both of the paper's scenarios, its four figures and a results table.

Runs the shipped ``mitm`` scenario on the seed's draw of the two extra measured states (the
figures) and on every other pair of them (the paper draws the pair at random, so its claims are
judged on the distribution over all 21), and ``gps_spoofing`` on its 3/5/8 sets twice (with the
paper's closed-loop estimator model and with the exact open-loop model). It writes into one
folder ``supports.png``, ``attack_heatmaps.png``, ``mitm_trajectories.png``, ``gps_spoofing.png``
(and ``gps_spoofing_open_loop.png``), ``results.json``, ``results.md`` and each run's config and
arrays. Runs go to a process pool (``workers``); every run is a function of its scenario and
draw alone, so the results do not depend on the pool.
"""

from __future__ import annotations

import itertools
import time
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

from ..io import as_folder, save_npz_atomic, staged_folder, write_json_atomic, write_text_atomic
from ..models import quadrotor
from ..scenarios import Scenario, load_scenario
from .scenario import extra_states, figures, run_gps, run_mitm, scenario_toml

__all__ = ["reproduce", "quick_variant", "format_results", "mitm_draws"]

#: ``--quick``: the same structure, shorter runs (seconds of flight)
QUICK_DURATION = {"mitm": 3.0, "gps_spoofing": 4.0}
#: ``--quick``: this many MITM draws (the seed's first, then the pairs in order)
QUICK_DRAWS = 2
#: per-draw metrics kept in results.json (the seed's draw keeps every metric)
DRAW_KEYS = ("position_rmse", "final_position_error", "decode_ms_median", "unanswered_windows")


def mitm_draws(s: Scenario) -> list[tuple[str, ...]]:
    """Every pair of extra states the MITM scenario could draw, the seed's draw first."""
    quad = quadrotor()
    others = [n for n in quad.state_names if n not in s.model.measure]
    seed_draw = extra_states(s)
    pairs = [tuple(c) for c in itertools.combinations(others, s.model.random_extra)]
    return [seed_draw] + [c for c in pairs if c != seed_draw]


def _run_draw(s: Scenario, extra: tuple[str, ...]) -> dict:
    t0 = time.perf_counter()
    run = run_mitm(s, extra=extra, lqr_loop=False)
    return {"metrics": {name: {k: row[k] for k in DRAW_KEYS} for name, row in run.metrics.items()},
            "seconds": round(time.perf_counter() - t0, 2)}


def _run_gps(s: Scenario, model: str | None):
    return run_gps(s, model=model)


def _summary(draws: dict) -> dict:
    """Per estimator: median and worst position RMSE over the draws, and the worst draw."""
    names = list(next(iter(draws.values()))["metrics"])
    out = {}
    for name in names:
        vals = {d: r["metrics"][name]["position_rmse"] for d, r in draws.items()}
        none = [d for d, v in vals.items() if v is None]  # draws where it never answered
        vals = {d: v for d, v in vals.items() if v is not None}
        worst = max(vals, key=lambda d: vals[d]) if vals else None
        out[name] = {"median": float(np.median(list(vals.values()))) if vals else None,
                     "worst": None if worst is None else vals[worst], "worst_draw": worst,
                     "draws": len(vals), "no_estimate": none}
    return out


def quick_variant(s: Scenario) -> Scenario:
    """The scenario shortened for ``--quick`` (CI): same parameters, a shorter flight."""
    return s.replace(duration=min(s.duration, QUICK_DURATION.get(s.kind, s.duration)))


def _fmt(v) -> str:
    if v is None:
        return "–"
    if isinstance(v, float):
        return f"{v:.3g}" if abs(v) < 1e4 else f"{v:.3e}"
    return str(v)


def format_results(results: dict) -> str:
    """The results as Markdown tables."""
    lines = ["# Results", ""]
    mitm = results["mitm"]
    cols = ["position_rmse", "final_position_error", "attack_estimate_rmse",
            "exact_window_fraction", "support_fraction", "decode_ms_median"]
    info = results["info"]["mitm"]
    lines += [
        f"## MITM (sensors {', '.join(info['sensors'])}; T = {info['horizon']}, q = {info['q']}, "
        f"{info['steps']} steps, decoder `{info['method']}`)",
        "",
        "| method | " + " | ".join(cols) + " |",
        "|---|" + "---|" * len(cols),
    ]
    for name, row in mitm.items():
        lines.append(f"| {name} | " + " | ".join(_fmt(row[c]) for c in cols) + " |")
    lines.append("")
    lines.append(
        f"Windows decoded exactly by the SE on the LQR loop (same attack, same T): "
        f"{_fmt(info.get('exact_window_fraction_lqr_loop'))}."
    )
    if "mitm_draws" in results:
        lines += _format_draws(results["mitm_draws"], results["mitm_summary"])
    loss = info["sensor_loss_sigma_min"]
    lines.append("")
    lines.append(
        "How well the window determines x0 when the attacker holds the same sensors all window "
        "long (min over sensor sets of σ_min of Φ without them; x0 is known to ≈ noise / σ_min): "
        + "; ".join(
            f"{design}: " + ", ".join(
                f"{k} lost {_fmt(v['sigma_min'])} ({'+'.join(v['worst_sensors'])})"
                for k, v in row.items()
            )
            for design, row in loss.items()
        )
        + "."
    )
    for key, title in (("gps_spoofing", "closed-loop estimator model (the paper's)"),
                       ("gps_spoofing_open_loop", "open-loop estimator model (exact, known u)")):
        if key not in results:
            continue
        block = results[key]
        methods = list(next(iter(block.values())))
        lines += ["", f"## GPS spoofing, {title}", "",
                  "path_error / max_deviation in m (RMS and max distance of the actual path "
                  "from the desired one)", "",
                  "| measurements | q | T | " + " | ".join(methods) + " |",
                  "|---|---|---|" + "---|" * len(methods)]
        sets = results["info"][key]["sets"]
        for label, row in block.items():
            cells = [f"{_fmt(row[m]['path_error'])} / {_fmt(row[m]['max_deviation'])}"
                     for m in methods]
            lines.append(f"| {label} | {sets[label]['q']} | {sets[label]['horizon']} | "
                         + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def _format_draws(draws: dict, summary: dict) -> list[str]:
    names = list(summary)
    lines = [
        "",
        f"## MITM over every draw of the two extra states ({len(draws)} draws; the seed's first)",
        "",
        "position_rmse in m per draw; the design, T and q are each draw's own",
        "",
        "| estimator | median | worst | worst draw | draws without an estimate |",
        "|---|---|---|---|---|",
    ]
    for name in names:
        row = summary[name]
        lines.append(f"| {name} | {_fmt(row['median'])} | {_fmt(row['worst'])} | "
                     f"{row['worst_draw']} | {', '.join(row['no_estimate']) or '–'} |")
    lines += ["", "| extra states | " + " | ".join(names) + " | s |",
              "|---|" + "---|" * (len(names) + 1)]
    for draw, r in draws.items():
        cells = [_fmt(r["metrics"][n]["position_rmse"]) for n in names]
        lines.append(f"| {draw} | " + " | ".join(cells) + f" | {_fmt(r['seconds'])} |")
    unanswered = {d: r["metrics"]["SE (l0)"]["unanswered_windows"] for d, r in draws.items()
                  if "SE (l0)" in r["metrics"] and r["metrics"]["SE (l0)"]["unanswered_windows"]}
    if unanswered:
        lines += ["", "Windows l0 could not answer (skipped; the last answer carried on): "
                  + ", ".join(f"{d}: {v}" for d, v in unanswered.items()) + "."]
    return lines


def reproduce(
    out: str | Path,
    *,
    quick: bool = False,
    seed: int | None = None,
    workers: int = 2,
    draws: int | None = None,
    progress: Callable[[str], None] = lambda message: None,
) -> dict:
    """Run both scenarios and write the paper's figures and the results table into ``out``.

    ``workers`` processes share the runs (0 or 1: all in this process). ``draws`` limits the
    MITM draws to the seed's and the next ``draws − 1`` pairs (default: all 21; ``quick``:
    ``QUICK_DRAWS``). Returns the results mapping written to ``results.json``. The files are
    staged (:func:`secest.io.staged_folder`): a run stopped while writing leaves ``out`` as it
    was; an ``out`` that is a file is refused (``InputError``) before the runs.
    """
    out = as_folder(out)  # a file there is refused before the runs, not after
    t0 = time.perf_counter()
    scenarios = {name: load_scenario(name) for name in ("mitm", "gps_spoofing")}
    if quick:
        scenarios = {k: quick_variant(s) for k, s in scenarios.items()}
    if seed is not None:
        scenarios = {k: s.replace(seed=seed) for k, s in scenarios.items()}
    s_mitm, s_gps = scenarios["mitm"], scenarios["gps_spoofing"]
    other = "open-loop" if s_gps.estimator.model == "closed-loop" else "closed-loop"
    key_other = "gps_spoofing_open_loop" if other == "open-loop" else "gps_spoofing_closed_loop"
    if draws is None and quick:
        draws = QUICK_DRAWS
    pairs = mitm_draws(s_mitm)[1:]  # the seed's draw is the full run
    if draws is not None:
        pairs = pairs[: max(draws - 1, 0)]

    pool = ProcessPoolExecutor(workers) if workers > 1 else None
    try:
        if pool is not None:  # the long runs first, the seed's full run here meanwhile
            gps_jobs = [pool.submit(_run_gps, s_gps, m) for m in (None, other)]
            draw_jobs = [pool.submit(_run_draw, s_mitm, d) for d in pairs]
        progress(f"MITM on the seed's draw, then {len(pairs)} other draws; GPS spoofing")
        t_seed = time.perf_counter()
        mitm = run_mitm(s_mitm, progress)
        seed_seconds = round(time.perf_counter() - t_seed, 2)
        if pool is not None:
            gps, gps_other = (j.result() for j in gps_jobs)
            draw_results = [j.result() for j in draw_jobs]
        else:
            gps, gps_other = run_gps(s_gps, progress), run_gps(s_gps, progress, model=other)
            draw_results = [_run_draw(s_mitm, d) for d in pairs]
    finally:
        if pool is not None:
            pool.shutdown(cancel_futures=True)
    all_draws = {",".join(mitm.info["sensors"][len(s_mitm.model.measure):]): {
        "metrics": {n: {k: r[k] for k in DRAW_KEYS} for n, r in mitm.metrics.items()},
        "seconds": seed_seconds}}
    for d, r in zip(pairs, draw_results, strict=True):
        all_draws[",".join(d)] = r

    progress("writing figures and tables")
    # staged (secest.io.staged_folder): a failure or an interrupt while writing leaves out as it was
    with staged_folder(out) as tmp:
        for name, s in scenarios.items():
            write_text_atomic(tmp / "config" / f"{name}.toml", scenario_toml(s))
        save_npz_atomic(tmp / "mitm_trajectories.npz", **mitm.arrays)
        save_npz_atomic(tmp / "gps_spoofing_trajectories.npz", **gps.arrays)
        save_npz_atomic(tmp / f"{key_other}_trajectories.npz", **gps_other.arrays)
        for run in (mitm, gps, gps_other):
            figures(run, tmp)
        results = {
            "mitm": mitm.metrics,
            "mitm_draws": all_draws,
            "mitm_summary": _summary(all_draws),
            "gps_spoofing": gps.metrics,
            key_other: gps_other.metrics,
            "info": {"mitm": mitm.info, "gps_spoofing": gps.info, key_other: gps_other.info,
                     "quick": quick, "workers": workers,
                     "seconds": round(time.perf_counter() - t0, 2),
                     "slowest_draw_seconds": max(r["seconds"] for r in all_draws.values())},
        }
        write_json_atomic(tmp / "results.json", results)
        write_text_atomic(tmp / "results.md", format_results(results))
    progress(f"done in {time.perf_counter() - t0:.1f} s: {out}")
    return results
