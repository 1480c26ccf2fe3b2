"""Sweep results: per-cell summaries, ``results.csv``/``timing.csv``, phase tables and figures."""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from ...io import write_text_atomic
from .config import GRID_KEYS, RESULT_COLUMNS, SweepConfig

__all__ = ["summarise", "cell_id", "write_tables", "plot_phases", "format_phase_table"]


def summarise(cfg: SweepConfig, cell: dict, parts: list[dict]) -> dict:
    parts = sorted(parts, key=lambda d: (d["system_index"], d["batch_index"]))
    truth = np.concatenate([d["truth"] for d in parts])
    est = np.concatenate([d["estimate"] for d in parts])
    oracle = np.concatenate([d["oracle"] for d in parts])
    status = [s for d in parts for s in d["status"]]
    times = np.concatenate([d["times"] for d in parts])
    scale = np.linalg.norm(truth, axis=1)
    err = np.linalg.norm(est - truth, axis=1)
    err = np.where(np.isfinite(err), err, np.inf)
    oracle_err = np.linalg.norm(oracle - truth, axis=1)
    success = np.array([s == "success" for s in status])
    ok = success & (err <= cfg.recovery_rtol * scale + cfg.recovery_factor * oracle_err)
    rel = err / np.maximum(scale, np.finfo(float).tiny)
    counts = {s: status.count(s) for s in sorted(set(status))}
    return {
        "cell": cell_id(cell),
        "values": {k: cell[k] for k in GRID_KEYS},
        "windows": int(len(status)),
        "recovered": int(ok.sum()),
        "rate": float(ok.mean()),
        "success": int(success.sum()),
        "not_unique": int(counts.get("not_unique", 0)),
        "failed": int(len(status) - success.sum()),
        "median_error": float(np.median(rel)),
        "max_error": float(np.max(rel)),
        "statuses": counts,
        "time_median_ms": float(np.median(times) * 1e3),
        "time_mean_ms": float(np.mean(times) * 1e3),
    }


def cell_id(cell: dict) -> str:
    """The cell's file name (per-step cells keep the name they had before the pattern axis)."""
    sysname = "random" if cell["system"] == "random" else Path(cell["system"]).stem
    pattern = "" if cell["pattern"] == "per-step" else f"-{cell['pattern']}"
    return (f"{sysname}-m{cell['measured']}-T{cell['T']}-q{cell['q']}-s{cell['noise']:g}-"
            f"{cell['attack']}{pattern}-a{cell['magnitude']:g}-{cell['decoder']}")


def _fmt(x: float) -> str:
    if math.isinf(x):
        return "inf"
    return f"{x:.6e}"


def _results_csv(rows: list[dict]) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(RESULT_COLUMNS)
    for r in rows:
        v = r["values"]
        w.writerow([
            r["cell"], v["system"], v["measured"], v["T"], v["q"], f"{v['noise']:g}", v["attack"],
            v["pattern"], f"{v['magnitude']:g}", v["decoder"], r["windows"], r["recovered"],
            f"{r['rate']:.6f}",
            r["success"], r["not_unique"], r["failed"], _fmt(r["median_error"]),
            _fmt(r["max_error"]),
        ])
    return buf.getvalue()


def _timing_csv(rows: list[dict]) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["cell", "decoder", "T", "q", "time_median_ms", "time_mean_ms"])
    for r in rows:
        v = r["values"]
        w.writerow([r["cell"], v["decoder"], v["T"], v["q"], f"{r['time_median_ms']:.4f}",
                    f"{r['time_mean_ms']:.4f}"])
    return buf.getvalue()


def write_tables(out: Path, rows: list[dict]) -> None:
    """``results.csv`` and ``timing.csv`` of the finished cells (grid order), atomically."""
    write_text_atomic(out / "results.csv", _results_csv(rows))
    write_text_atomic(out / "timing.csv", _timing_csv(rows))


def _phase_groups(rows: Sequence[dict]) -> list[tuple[dict, dict]]:
    """The rows split by every axis other than T, q and decoder, in the grid's order (one phase
    diagram per combination of noise, attack, magnitude, ...): ``[(fixed values, cells)]`` with
    ``cells[(T, decoder, q)]`` the row of that cell."""
    groups: dict[tuple, tuple[dict, dict]] = {}
    for r in rows:
        v = r["values"]
        fixed = {k: x for k, x in v.items() if k not in ("T", "q", "decoder")}
        key = tuple(sorted((k, repr(x)) for k, x in fixed.items()))
        groups.setdefault(key, (fixed, {}))[1][(v["T"], v["decoder"], v["q"])] = r
    return list(groups.values())


def _phase_png_name(index: int) -> str:
    return "phase.png" if index == 0 else f"phase_{index + 1}.png"


def plot_phases(out: Path, cfg: SweepConfig, rows: Sequence[dict]) -> Path | None:
    """``phase.png`` for the first combination of the other axes, ``phase_2.png``, ... for the
    next ones (each titled with its values). Returns the path of ``phase.png``."""
    try:
        from ...plots import plot_phase
    except ImportError:  # pragma: no cover - plots module without plot_phase
        return None
    first = None
    for i, (fixed, cells) in enumerate(_phase_groups(rows)):
        rate = {key: r["rate"] for key, r in cells.items()}
        times = {key: r["time_median_ms"] for key, r in cells.items()}
        subtitle = ", ".join(f"{k}={v}" for k, v in fixed.items())
        try:
            path = plot_phase(out / _phase_png_name(i), rate, times,
                              title=f"{cfg.name}: {subtitle}")
        except ImportError:  # pragma: no cover - matplotlib missing
            return None
        first = first or path
    return first


def format_phase_table(rows: Sequence[dict]) -> str:
    """Text table: exact-recovery rate per decoder and q (one block per T), median ms/window;
    one such table per combination of the other axes (noise, attack, magnitude, ...)."""
    lines: list[str] = []
    for i, (fixed, cells) in enumerate(_phase_groups(rows)):
        Ts = sorted({T for T, _, _ in cells})
        qs = sorted({q for _, _, q in cells})
        decs = list(dict.fromkeys(d for _, d, _ in cells))
        if i:
            lines.append("")
        lines.append("fixed: " + ", ".join(f"{k}={v}" for k, v in fixed.items())
                     + f"  ({_phase_png_name(i)})")
        for T in Ts:
            head = f"T={T:<4} {'decoder':<10}" + "".join(f"{'q=' + str(q):>9}" for q in qs)
            lines += ["", head + f"{'ms/window':>11}"]
            for d in decs:
                row = [cells.get((T, d, q)) for q in qs]
                rates = "".join(f"{c['rate'] * 100:8.1f}%" if c else f"{'-':>9}" for c in row)
                ms = [c["time_median_ms"] for c in row if c]
                lines.append(f"{'':<7}{d:<10}{rates}{np.median(ms) if ms else float('nan'):>11.3f}")
    return "\n".join(lines)
