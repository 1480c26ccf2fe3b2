"""Scores of a run: position errors, attack-estimate errors, exact-decoding rates.

Plain functions of arrays (time on axis 0); NaN rows (no estimate yet) are left out and counted.
"""

from __future__ import annotations

import numpy as np

__all__ = ["rmse", "position_error", "path_metrics", "attack_estimate_rmse"]


def rmse(errors: np.ndarray) -> float:
    """Root mean square of the Euclidean norm of each row of ``errors`` (N, d), NaN rows left
    out."""
    e = np.asarray(errors, float)
    if e.shape[0] == 0:
        return float("nan")
    e = e.reshape(e.shape[0], -1)
    keep = np.isfinite(e).all(axis=1)
    if not keep.any():
        return float("nan")
    return float(np.sqrt(np.mean(np.sum(e[keep] ** 2, axis=1))))


def position_error(estimated: np.ndarray, true: np.ndarray) -> np.ndarray:
    """Euclidean distance per step between two (N, 3) position tracks."""
    return np.linalg.norm(np.asarray(estimated, float) - np.asarray(true, float), axis=1)


def path_metrics(actual: np.ndarray, desired: np.ndarray) -> dict[str, float]:
    """``path_error`` (RMS distance) and ``max_deviation`` between two (N, 3) position tracks."""
    d = position_error(actual, desired)
    return {"path_error": float(np.sqrt(np.mean(d**2))), "max_deviation": float(d.max())}


def attack_estimate_rmse(estimated: np.ndarray, true: np.ndarray) -> float:
    """RMS over steps of ``‖ê(k) − e(k)‖₂`` (both (N, p)), NaN rows left out."""
    return rmse(np.asarray(estimated, float) - np.asarray(true, float))
