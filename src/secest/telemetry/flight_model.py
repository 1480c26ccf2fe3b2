"""What a replay builds from a flight log: the known input (NED acceleration), each sensor's
samples on the model's time grid, the lead-in's noise estimate, and the per-axis model
``[p, v(, b)]`` with its exactly correctable ``q``."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..analysis import max_correctable, min_support_over_window
from ..systems import LTISystem
from .ulog import FlightLog

__all__ = ["GRAVITY", "MIN_NOISE_STD", "AxisModel", "attitude_at", "axis_model", "known_input",
           "lead_in_noise_std", "nearest_on_grid", "rotation"]

GRAVITY = 9.80665  # m/s², NED down
#: Smallest noise std a sensor is given (m or m/s): a quantised sensor can look noiseless.
MIN_NOISE_STD = 0.02


def rotation(q: np.ndarray) -> np.ndarray:
    """Rotation matrices body FRD → NED of unit quaternions ``q = [w, x, y, z]`` (N, 3, 3)."""
    q = q / np.linalg.norm(q, axis=1, keepdims=True)
    w, x, y, z = q.T
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], axis=-1),
        np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], axis=-1),
        np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], axis=-1),
    ], axis=1)


def attitude_at(log: FlightLog, t: np.ndarray) -> np.ndarray:
    """Attitude quaternions at times ``t`` (component-wise interpolation, sign-continuous)."""
    q = np.array(log.att_q, dtype=float)
    flip = np.concatenate([[1.0], np.sign(np.sum(q[1:] * q[:-1], axis=1))])
    q = q * np.cumprod(np.where(flip == 0, 1.0, flip))[:, None]
    out = np.column_stack([np.interp(t, log.att_t, q[:, i]) for i in range(4)])
    return out / np.linalg.norm(out, axis=1, keepdims=True)


def known_input(log: FlightLog, grid: np.ndarray, dt: float) -> np.ndarray:
    """NED acceleration (specific force rotated, plus gravity), averaged per step ``[t_k, t_k+dt)``;
    steps without an IMU sample take the interpolated value."""
    a = np.einsum("nij,nj->ni", rotation(attitude_at(log, log.imu_t)), log.accel_body)
    a[:, 2] += GRAVITY
    idx = np.floor((log.imu_t - grid[0]) / dt).astype(np.int64)
    inside = (idx >= 0) & (idx < grid.size)
    sums = np.zeros((grid.size, 3))
    counts = np.zeros(grid.size)
    np.add.at(sums, idx[inside], a[inside])
    np.add.at(counts, idx[inside], 1.0)
    have = counts > 0
    out = np.empty((grid.size, 3))
    mid = grid + dt / 2
    for i in range(3):
        out[have, i] = sums[have, i] / counts[have]
        out[~have, i] = np.interp(mid[~have], log.imu_t, a[:, i])
    return out


def nearest_on_grid(t_s: np.ndarray, values: np.ndarray, grid: np.ndarray,
                    dt: float) -> np.ndarray:
    """Per grid step, the finite sample nearest to ``t_k`` within ``±dt/2``; NaN if none."""
    out = np.full(grid.size, np.nan)
    ok = np.isfinite(values)
    t_s, values = t_s[ok], values[ok]
    if not t_s.size:
        return out
    k = np.rint((t_s - grid[0]) / dt).astype(np.int64)
    inside = (k >= 0) & (k < grid.size)
    k, t_s, values = k[inside], t_s[inside], values[inside]
    dist = np.abs(t_s - grid[k])
    order = np.lexsort((-dist, k))  # per k, the nearest sample last: it wins the assignment
    out[k[order]] = values[order]
    return out


@dataclass(frozen=True, slots=True)
class AxisModel:
    """One axis: the model, its sensors and what was calibrated."""

    axis: str
    system: LTISystem
    simulated: tuple[str, ...]
    relative: tuple[str, ...]
    offsets: dict
    noise_std: np.ndarray
    position_sources: int
    correctable_q: int


def axis_model(
    axis: str, sensors: list[str], noise_std: np.ndarray, *, dt: float, bias: bool,
    horizon: int, simulated=(), relative=(), offsets=None,
) -> AxisModel:
    """``[p, v(, b)]`` model with one row of ``C`` per sensor (``*.pos`` or ``*.vel``) and the
    exact correctable ``q`` at ``horizon`` (``min |supp(Φ z)| > 2 q T``)."""
    if bias:
        A = np.array([[1.0, dt, -dt * dt / 2], [0.0, 1.0, -dt], [0.0, 0.0, 1.0]])
        B = np.array([[dt * dt / 2], [dt], [0.0]])
        states = (f"p_{axis}", f"v_{axis}", f"b_{axis}")
    else:
        A = np.array([[1.0, dt], [0.0, 1.0]])
        B = np.array([[dt * dt / 2], [dt]])
        states = (f"p_{axis}", f"v_{axis}")
    n = A.shape[0]
    C = np.zeros((len(sensors), n))
    for i, s in enumerate(sensors):
        C[i, 0 if s.endswith(".pos") else 1] = 1.0
    system = LTISystem(A, C, B=B, dt=dt, sensor_names=tuple(sensors), state_names=states,
                       input_names=(f"a_{axis}",))
    support = min_support_over_window(system, horizon)
    q = 0
    while q + 1 <= max_correctable(len(sensors)) and support > 2 * (q + 1) * horizon:
        q += 1
    return AxisModel(axis, system, tuple(simulated), tuple(relative), dict(offsets or {}),
                     np.asarray(noise_std, float), sum(s.endswith(".pos") for s in sensors), q)


def lead_in_noise_std(y: np.ndarray, steps: np.ndarray, block: int = 10) -> float:
    """Robust std of a sensor's residual to a quadratic in time over blocks of ``block`` steps
    (the lead-in's white noise; slow drifts, such as a GPS's wander, are not in it)."""
    res = []
    for start in range(0, steps.size - block + 1, block):
        k = steps[start : start + block]
        v = y[k]
        ok = np.isfinite(v)
        if ok.sum() >= 5:
            coef = np.polyfit(k[ok], v[ok], 2)
            r = v[ok] - np.polyval(coef, k[ok])
            res.append(r * math.sqrt(ok.sum() / (ok.sum() - 3)))
    if not res:
        return MIN_NOISE_STD
    r = np.concatenate(res)
    return max(float(1.4826 * np.median(np.abs(r - np.median(r)))), MIN_NOISE_STD)
