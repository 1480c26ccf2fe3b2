"""Figures of ``secest estimate`` and ``secest replay`` (matplotlib through secest.plots' optional
import: without matplotlib these raise ImportError and the commands skip the PNG)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from ..plots import pyplot, save_figure

__all__ = ["plot_estimates", "plot_replay"]

REFERENCE_NOTE = ("reference = the log's vehicle_local_position "
                  "(PX4's EKF estimate, not ground truth)")


def plot_estimates(
    path: str | Path,
    t: np.ndarray,
    x: np.ndarray,
    flags: np.ndarray,
    states: Sequence[str],
    sensors: Sequence[str],
) -> Path:
    """One panel per state (the secure estimate) and a raster of the flagged sensors."""
    plt = pyplot()
    n = len(states)
    fig, axes = plt.subplots(n + 1, 1, figsize=(8.0, 1.7 * n + 1.9), sharex=True,
                             squeeze=False, layout="constrained",
                             gridspec_kw={"height_ratios": [1.0] * n + [0.4 + 0.12 * len(sensors)]})
    axes = axes[:, 0]
    x = np.asarray(x, float).reshape(len(t), n)
    for i, name in enumerate(states):
        axes[i].plot(t, x[:, i], lw=1.0, color="C0")
        axes[i].set_ylabel(name)
        axes[i].grid(alpha=0.3)
    ax = axes[-1]
    flags = np.asarray(flags, bool).reshape(len(t), len(sensors))
    for j in range(len(sensors)):
        hit = flags[:, j]
        ax.plot(np.asarray(t)[hit], np.full(hit.sum(), j), "|", color="C3", ms=7)
    ax.set_yticks(range(len(sensors)), sensors, fontsize=8)
    ax.set_ylim(-0.7, len(sensors) - 0.3)
    ax.set_ylabel("flagged")
    ax.set_xlabel("time (s)")
    fig.suptitle("secure estimate (SecureKalmanFilter) and sensors flagged attacked", fontsize=11)
    return save_figure(fig, path)


def plot_replay(
    path: str | Path,
    t: np.ndarray,
    reference: np.ndarray,
    measured: Mapping[str, np.ndarray],
    estimates: Mapping[str, np.ndarray],
    *,
    axis: str,
    title: str,
) -> Path:
    """Position of one axis: the reference, the attacked sensors, each estimator; and the error."""
    plt = pyplot()
    fig, (ax, ax_err) = plt.subplots(2, 1, figsize=(9.0, 6.4), sharex=True,
                                     layout="constrained", gridspec_kw={"height_ratios": [2, 1]})
    ax.plot(t, reference, color="k", lw=2.2, label="reference (PX4 EKF)")
    for i, (name, y) in enumerate(measured.items()):
        ax.plot(t, y, ".", ms=2.0, color=f"C{(i + 5) % 10}", alpha=0.6, label=name)
    styles = {"KF": ("C3", "-"), "KF (gated)": ("C1", "--"), "SE": ("C2", "-"),
              "KF+SE": ("C0", "-.")}
    for j, (name, x) in enumerate(estimates.items()):
        color, ls = styles.get(name, (f"C{j % 10}", ":"))
        ax.plot(t, x, ls, color=color, lw=1.3, label=name)
        ax_err.plot(t, np.abs(x - reference), ls, color=color, lw=1.1, label=name)
    lo, hi = np.nanpercentile(reference, [0, 100])
    span = max(hi - lo, 1.0)
    ax.set_ylim(lo - 0.6 * span, hi + 0.6 * span)
    ax.set_ylabel(f"position {axis} (m, NED)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, ncols=3, loc="upper left")
    ax_err.set_yscale("log")
    ax_err.set_ylabel("|estimate − reference| (m)")
    ax_err.set_xlabel("time (s)")
    ax_err.grid(alpha=0.3, which="both")
    fig.suptitle(f"{title}\n{REFERENCE_NOTE}", fontsize=10)
    return save_figure(fig, path)
