"""``secest reproduce``: both of the paper's scenarios, its four figures and a results table.

Runs the shipped ``mitm`` and ``gps_spoofing`` scenarios (GPS spoofing twice: with the paper's
closed-loop estimator model and with the exact open-loop model), then writes into one folder
``supports.png``, ``attack_heatmaps.png``, ``mitm_trajectories.png``, ``gps_spoofing.png`` (and
``gps_spoofing_open_loop.png``), ``results.json``, ``results.md`` and each run's config and arrays.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path

from ..io import save_npz_atomic, write_json_atomic, write_text_atomic
from ..scenarios import Scenario, load_scenario
from .scenario import figures, run_gps, run_mitm, scenario_toml

__all__ = ["reproduce", "quick_variant", "format_results"]

#: ``--quick``: the same structure, shorter runs (seconds of flight)
QUICK_DURATION = {"mitm": 3.0, "gps_spoofing": 4.0}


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
        f"{_fmt(info['exact_window_fraction_lqr_loop'])}."
    )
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


def reproduce(
    out: str | Path,
    *,
    quick: bool = False,
    seed: int | None = None,
    progress: Callable[[str], None] = lambda message: None,
) -> dict:
    """Run both scenarios and write the paper's figures and the results table into ``out``.

    Returns the results mapping written to ``results.json``.
    """
    out = Path(out)
    t0 = time.perf_counter()
    scenarios = {name: load_scenario(name) for name in ("mitm", "gps_spoofing")}
    if quick:
        scenarios = {k: quick_variant(s) for k, s in scenarios.items()}
    if seed is not None:
        scenarios = {k: s.replace(seed=seed) for k, s in scenarios.items()}

    mitm = run_mitm(scenarios["mitm"], progress)
    gps = run_gps(scenarios["gps_spoofing"], progress)
    other = ("open-loop" if scenarios["gps_spoofing"].estimator.model == "closed-loop"
             else "closed-loop")
    gps_other = run_gps(scenarios["gps_spoofing"], progress, model=other)
    key_other = "gps_spoofing_open_loop" if other == "open-loop" else "gps_spoofing_closed_loop"

    progress("writing figures and tables")
    for name, s in scenarios.items():
        write_text_atomic(out / "config" / f"{name}.toml", scenario_toml(s))
    save_npz_atomic(out / "mitm_trajectories.npz", **mitm.arrays)
    save_npz_atomic(out / "gps_spoofing_trajectories.npz", **gps.arrays)
    save_npz_atomic(out / f"{key_other}_trajectories.npz", **gps_other.arrays)
    for run in (mitm, gps, gps_other):
        figures(run, out)
    results = {
        "mitm": mitm.metrics,
        "gps_spoofing": gps.metrics,
        key_other: gps_other.metrics,
        "info": {"mitm": mitm.info, "gps_spoofing": gps.info, key_other: gps_other.info,
                 "quick": quick, "seconds": round(time.perf_counter() - t0, 2)},
    }
    write_json_atomic(out / "results.json", results)
    write_text_atomic(out / "results.md", format_results(results))
    progress(f"done in {time.perf_counter() - t0:.1f} s: {out}")
    return results
