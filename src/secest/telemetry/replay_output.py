"""What ``secest replay`` prints and writes: the estimators' table, ``metrics.json``,
``replay.npz`` and one figure per axis (staged: all files or none)."""

from __future__ import annotations

import os
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ..io import save_npz_atomic, staged_folder, write_json_atomic

if TYPE_CHECKING:
    from .replay import ReplayResult

__all__ = ["format_metrics", "write_replay"]


def format_metrics(result: ReplayResult) -> str:
    """The estimators' table (RMS and max distance to the EKF reference)."""
    est = result.metrics()["estimators"]
    lines = [f"{'estimator':<12} {'rmse_m':>8} {'max_m':>8} {'us/window':>10}"]
    for name, m in est.items():
        lines.append(f"{name:<12} {m['rmse_m']:>8.3f} {m['max_m']:>8.3f} "
                     f"{m['us_per_window']:>10.1f}")
    lines.append("distance to the log's vehicle_local_position (PX4's EKF estimate, not ground "
                 "truth)")
    return "\n".join(lines)


def write_replay(result: ReplayResult, out: str | os.PathLike, *, plot: bool = True) -> list[str]:
    """Write ``metrics.json``, ``replay.npz`` and ``replay_<axis>.png`` (with matplotlib) into
    ``out`` (staged: all or nothing). Returns the file names; no PNG without matplotlib."""
    files = []
    with staged_folder(out) as tmp:
        write_json_atomic(tmp / "metrics.json", result.metrics())
        files.append("metrics.json")
        arrays = {"t": result.t}
        for ax, a in result.axes.items():
            arrays[f"{ax}_sensors"] = np.array(a.model.system.sensor_names)
            arrays[f"{ax}_simulated"] = np.array(a.model.simulated, dtype=str)
            arrays[f"{ax}_Y_clean"] = a.Y_clean
            arrays[f"{ax}_Y"] = a.Y
            arrays[f"{ax}_U"] = a.U
            arrays[f"{ax}_reference"] = a.reference
            for name, x in a.estimates.items():
                arrays[f"{ax}_{_key(name)}"] = x
        save_npz_atomic(tmp / "replay.npz", **arrays)
        files.append("replay.npz")
        if plot:
            try:
                from .figures import plot_replay

                for ax, a in result.axes.items():
                    names = list(a.model.system.sensor_names)
                    measured = {}
                    for c, s in enumerate(names):
                        if s.endswith(".pos"):
                            label = s + (" (simulated)" if s in a.model.simulated else "")
                            if s == a.attack_target:
                                label += " — attacked"
                            measured[label] = a.Y[:, c]
                    rms = {k: v["rmse_m"] for k, v in a.metrics.items()}
                    title = (f"{Path(result.log).name}, axis {ax}: attack on {a.attack_target}; "
                             + ", ".join(f"{k} {v:.2f} m" for k, v in rms.items()) + " RMS")
                    plot_replay(tmp / f"replay_{ax}.png", result.t - result.t[0], a.reference,
                                measured, a.estimates, axis=ax, title=title)
                    files.append(f"replay_{ax}.png")
            except ImportError:
                pass
    return files


def _key(name: str) -> str:
    """Array-key form of an estimator name: "KF (gated)" -> "KF_gated", "KF+SE" -> "KFSE"."""
    return name.replace("+", "").replace(" (", "_").replace(")", "").replace(" ", "_")
