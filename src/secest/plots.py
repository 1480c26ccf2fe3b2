"""Figures. The only module that imports matplotlib (an optional extra: ``secest[plots]``).

Every function takes plain arrays, draws one figure, writes it atomically to ``path`` as PNG and
returns the path. The backend is forced to Agg so figures render without a display.
"""

from __future__ import annotations

import io as _io
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from .io import write_bytes_atomic

__all__ = [
    "pyplot",
    "save_figure",
    "plot_supports",
    "plot_attack_heatmaps",
    "plot_mitm_trajectories",
    "plot_gps_grid",
    "plot_phase",
]

_DPI = 130


def pyplot():
    """matplotlib's ``pyplot`` on the Agg backend; an ImportError names the extra."""
    try:
        import matplotlib
    except ImportError as err:
        raise ImportError("plots need matplotlib: pip install 'secest[plots]'") from err
    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return plt


def save_figure(fig, path: str | Path) -> Path:
    """Write ``fig`` as PNG to ``path`` atomically, close it, and return the path."""
    plt = pyplot()
    buf = _io.BytesIO()
    fig.savefig(buf, format="png", dpi=_DPI, bbox_inches="tight")
    plt.close(fig)
    return write_bytes_atomic(path, buf.getvalue())


def plot_supports(
    path: str | Path,
    supports: Mapping[str, Sequence[int]],
    n_sensors: int,
    *,
    title: str = "Eigenvector supports |supp(C v_i)|",
) -> Path:
    """Grouped bars of ``|supp(C v_i)|`` per eigenvector for each design, dashed line at ``p``."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(7.5, 3.8))
    names = list(supports)
    n = len(next(iter(supports.values())))
    width = 0.8 / len(names)
    idx = np.arange(1, n + 1)
    for j, name in enumerate(names):
        ax.bar(idx + (j - (len(names) - 1) / 2) * width, supports[name], width, label=name)
    ax.axhline(n_sensors, color="k", linestyle="--", linewidth=1.2, label=f"p = {n_sensors}")
    ax.set_xticks(idx)
    ax.set_xlabel("eigenvector index i (eigenvalues sorted)")
    ax.set_ylabel("|supp(C v_i)|  (sensors)")
    ax.set_ylim(0, n_sensors + 1.6)
    ax.set_title(title)
    ax.legend(loc="upper center", fontsize=8, ncol=len(names) + 1)
    ax.grid(axis="y", alpha=0.3)
    return save_figure(fig, path)


def plot_attack_heatmaps(
    path: str | Path,
    rows: Sequence[tuple[str, np.ndarray, np.ndarray]],
    sensor_names: Sequence[str],
    dt: float,
    *,
    t0: float = 0.0,
) -> Path:
    """Estimated attack, true attack and their difference, sensor × time, one row per decoder.

    ``rows`` holds ``(label, estimated, true)`` with arrays of shape (N, p). Colours are signed
    (red positive, blue negative, white zero) on a symmetric scale shared within each row's
    estimated and true panels; the error panel has its own symmetric scale.
    """
    plt = pyplot()
    from matplotlib.colors import SymLogNorm

    fig, axes = plt.subplots(len(rows), 3, figsize=(13, 2.3 * len(rows) + 0.6), squeeze=False)
    for r, (label, est, true) in enumerate(rows):
        est, true = np.asarray(est, float), np.asarray(true, float)
        err = est - true
        N = est.shape[0]
        extent = (t0, t0 + N * dt, len(sensor_names) - 0.5, -0.5)
        vmax = max(float(np.abs(true).max()), float(np.abs(est).max()), 1e-12)
        emax = max(float(np.abs(err).max()), 1e-12)
        lin = max(vmax * 1e-3, 1e-6)
        panels = [
            (est, f"{label}: estimated attack ê", vmax),
            (true, f"{label}: true attack e", vmax),
            (err, f"{label}: error ê − e", emax),
        ]
        for c, (data, title, top) in enumerate(panels):
            ax = axes[r, c]
            im = ax.imshow(
                data.T,
                aspect="auto",
                cmap="RdBu_r",
                norm=SymLogNorm(linthresh=min(lin, top), vmin=-top, vmax=top),
                extent=extent,
                interpolation="nearest",
            )
            ax.set_title(title, fontsize=9)
            ax.set_yticks(range(len(sensor_names)))
            ax.set_yticklabels(sensor_names, fontsize=8)
            ax.set_xlabel("time (s)")
            cb = fig.colorbar(im, ax=ax, pad=0.01)
            cb.set_label("m or rad (symlog)", fontsize=7)
            cb.ax.tick_params(labelsize=7)
    fig.tight_layout()
    return save_figure(fig, path)


def _xy(ax, arr: np.ndarray, **kw):
    ax.plot(arr[:, 0], arr[:, 1], **kw)


def plot_mitm_trajectories(
    path: str | Path,
    true_path: np.ndarray,
    estimates: Mapping[str, np.ndarray],
) -> Path:
    """True path and each method's estimated path (positions, (N, 3), NED), one row per method.

    Left column: horizontal plane (x, y); right column: altitude (−z) against x.
    """
    plt = pyplot()
    names = list(estimates)
    fig, axes = plt.subplots(
        len(names), 2, figsize=(10.0, 2.9 * len(names) + 0.8), squeeze=False, layout="constrained"
    )
    true_path = np.asarray(true_path, float)
    for i, name in enumerate(names):
        est = np.asarray(estimates[name], float)
        for j, (a, b, ylabel) in enumerate([(0, 1, "y (m)"), (0, 2, "altitude −z (m)")]):
            ax = axes[i, j]
            sign = -1.0 if b == 2 else 1.0
            ax.plot(true_path[:, a], sign * true_path[:, b], "b-", lw=2, label="true path")
            valid = np.isfinite(est[:, a]) & np.isfinite(est[:, b])
            ax.plot(est[valid, a], sign * est[valid, b], "r--", lw=1.1, label="estimated path")
            ax.plot(true_path[0, a], sign * true_path[0, b], "b^", ms=9, label="start")
            ax.plot(true_path[-1, a], sign * true_path[-1, b], "bs", ms=8, label="end (landing)")
            ax.set_xlabel("x (m)")
            ax.set_ylabel(ylabel)
            ax.grid(alpha=0.3)
            ax.set_title(f"{name}: {'horizontal plane' if j == 0 else 'altitude'}", fontsize=10)
    handles, labels = axes[0, 0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside lower center", ncols=4, fontsize=9)
    fig.suptitle("MITM on the telemetry link: true vs estimated path", fontsize=12)
    return save_figure(fig, path)


def plot_gps_grid(
    path: str | Path,
    desired: np.ndarray,
    actual: Mapping[tuple[str, str], np.ndarray],
    methods: Sequence[str],
    measurement_sets: Sequence[str],
    *,
    title: str = "GPS spoofing: desired vs actual path (horizontal plane)",
) -> Path:
    """Desired vs actual horizontal path for each (method, number of measurements): a grid with
    methods as rows and measurement sets as columns."""
    plt = pyplot()
    fig, axes = plt.subplots(
        len(methods), len(measurement_sets),
        figsize=(4.3 * len(measurement_sets), 4.0 * len(methods)),
        squeeze=False, layout="constrained",
    )
    desired = np.asarray(desired, float)
    for i, method in enumerate(methods):
        for j, meas in enumerate(measurement_sets):
            ax = axes[i, j]
            _xy(ax, desired, color="b", lw=2, label="desired")
            act = np.asarray(actual[(method, meas)], float)
            _xy(ax, act, color="r", ls="--", lw=1.2, label="actual")
            ax.set_title(f"{method}, {meas} measurements", fontsize=10)
            ax.set_xlabel("x (m)")
            ax.set_ylabel("y (m)")
            ax.grid(alpha=0.3)
            ax.set_aspect("equal", adjustable="datalim")
            ax.legend(fontsize=7, loc="upper right")
    fig.suptitle(title, fontsize=12)
    return save_figure(fig, path)


def plot_phase(
    path: str | Path,
    rate: Mapping[tuple[int, str, int], float],
    time_ms: Mapping[tuple[int, str, int], float],
    *,
    title: str = "Phase transition",
) -> Path:
    """The sweep's phase-transition figure: exact-recovery rate against ``q`` for each decoder,
    one panel per horizon ``T``, and a last panel with the median time per window.

    ``rate`` and ``time_ms`` map ``(T, decoder, q)`` to the cell's rate (0–1) and milliseconds.
    """
    plt = pyplot()
    Ts = sorted({k[0] for k in rate})
    decs = list(dict.fromkeys(k[1] for k in rate))
    qs = sorted({k[2] for k in rate})
    fig, axes = plt.subplots(1, len(Ts) + 1, figsize=(3.6 * (len(Ts) + 1), 3.8), squeeze=False,
                             layout="constrained")
    markers = "osD^vP*X"
    for j, T in enumerate(Ts):
        ax = axes[0, j]
        for i, d in enumerate(decs):
            pts = [(q, rate[(T, d, q)]) for q in qs if (T, d, q) in rate]
            if pts:
                x, y = zip(*pts, strict=True)
                ax.plot(x, 100 * np.asarray(y), marker=markers[i % len(markers)], label=d)
        ax.set_title(f"T = {T}", fontsize=10)
        ax.set_xlabel("attacked sensors per step q")
        ax.set_ylabel("exact recovery (%)")
        ax.set_xticks(qs)
        ax.set_ylim(-3, 103)
        ax.grid(alpha=0.3)
    handles, labels = axes[0, 0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside lower center", ncols=min(len(decs), 6), fontsize=8)
    ax = axes[0, -1]
    for i, d in enumerate(decs):
        vals = [time_ms[k] for k in time_ms if k[1] == d]
        ax.bar(i, np.median(vals) if vals else np.nan, color=f"C{i}")
    ax.set_xticks(range(len(decs)), decs, rotation=30, fontsize=8)
    ax.set_yscale("log")
    ax.set_ylabel("median time per window (ms)")
    ax.set_title("time per window", fontsize=10)
    ax.grid(alpha=0.3, axis="y")
    fig.suptitle(title, fontsize=10)
    return save_figure(fig, path)
