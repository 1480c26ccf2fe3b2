"""Replay of a real PX4 flight through the secure estimator, with injected spoofing.

Per axis (north, east, down) the model is ``x = [p, v, b]`` at a fixed rate (10 Hz default):
``p⁺ = p + dt v + dt²/2 (u − b)``, ``v⁺ = v + dt (u − b)``, ``b⁺ = b``, where the known input
``u`` is the IMU's specific force rotated to NED by the attitude quaternion, plus gravity,
averaged over the step, and ``b`` is the accelerometer bias on that axis (optional). Sensors are
every position or velocity source in the log: GPS receivers, the barometer, a downward
rangefinder, visual odometry (delays from the log's EKF2 parameters). Relative sensors (baro,
rangefinder, visual odometry) get their offset to the first GPS calibrated on the clean lead-in
before the attack starts; every sensor's noise is measured there too.

The reference is the log's ``vehicle_local_position``: PX4's own EKF estimate, not ground truth.
"""

from __future__ import annotations

import math
import os
import time
from dataclasses import dataclass, field

import numpy as np

from .. import attacks
from .._validation import InputError, as_int, as_positive_float
from ..decoders import METHODS
from ..filters import GatedKalmanFilter, KalmanFilter, SecureKalmanFilter
from ..io import load_toml
from ..scenarios import AttackSection, read_section
from .flight_model import (
    GRAVITY,
    AxisModel,
    attitude_at,
    axis_model,
    known_input,
    lead_in_noise_std,
    nearest_on_grid,
    rotation,
)
from .ulog import FlightLog

__all__ = [
    "AXES",
    "GRAVITY",
    "AxisModel",
    "AxisReplay",
    "ReplayConfig",
    "ReplayResult",
    "axis_model",
    "default_attack",
    "load_attack",
    "known_input",
    "replay_log",
]

AXES = {"n": 0, "e": 1, "d": 2}
#: Fastest model rate (Hz) a replay accepts: no PX4 topic is logged faster.
MAX_RATE = 1000.0
MIN_IMU_RATE = 50.0  # Hz: below this the known input is poorly sampled
ESTIMATORS = ("KF", "KF (gated)", "SE", "KF+SE")


@dataclass(frozen=True, slots=True)
class ReplayConfig:
    """How a log is replayed (the CLI's options)."""

    axes: tuple[str, ...] = ("n", "e", "d")
    rate: float = 10.0
    horizon: int = 11
    q: int = 1
    bias: bool = True
    sim_receivers: int = 0
    t0: float | None = None
    t1: float | None = None
    attack: AttackSection | None = None
    seed: int = 0
    method: str | None = None
    #: accelerometer noise the filters assume (m/s², per step average)
    accel_std: float = 0.5
    #: random walk of the accelerometer bias per step (m/s²)
    bias_std: float = 0.002
    #: seconds between simulated receivers' shifts of the GPS error series
    sim_shift: float = 7.0


def default_attack(axis_sensors: list[str]) -> AttackSection:
    """A 1 m/s ramp on the first GPS position from 10 s after t0, plus 5-unit noise on one other
    sensor per step."""
    return AttackSection(signal="ramp", target="gps0.pos", start=10.0, slope=1.0,
                         noise_std=5.0, noise_count=1, noise_from=())


def load_attack(path: str | os.PathLike) -> AttackSection:
    """The ``[attack]`` table of a TOML file (a scenario file or a file with only that table).

    ``start`` is in seconds after ``t0``; ``target`` and ``noise_from`` name replay sensors
    (``gps0.pos``, ``gps0.vel``, ``baro.pos``, ``range.pos``, ``vio.pos``, ``sim1.pos``, …).
    """
    data = load_toml(path)
    if "attack" not in data:
        raise InputError(f"{path}: no [attack] table; expected one as in the scenario files")
    section = read_section(AttackSection, data["attack"], f"{path}: [attack]")
    if section.signal not in ("ramp", "sinusoid"):
        raise InputError(f"{path}: [attack].signal must be 'ramp' or 'sinusoid'; "
                         f"got {section.signal!r}")
    return section


# -- the replay ------------------------------------------------------------------------------
@dataclass(frozen=True, slots=True)
class AxisReplay:
    """One replayed axis: measurements (clean and attacked), estimates and metrics."""

    model: AxisModel
    Y_clean: np.ndarray
    Y: np.ndarray
    U: np.ndarray
    reference: np.ndarray
    estimates: dict
    metrics: dict
    attack_target: str


@dataclass(frozen=True, slots=True)
class ReplayResult:
    """Everything ``write_replay`` writes."""

    log: str
    t: np.ndarray
    axes: dict
    warnings: tuple[str, ...]
    notes: tuple[str, ...]
    elapsed_s: float
    config: ReplayConfig = field(default_factory=ReplayConfig)

    def metrics(self) -> dict:
        """``metrics.json``: per estimator over every replayed axis, then per axis."""
        est = {}
        for name in ESTIMATORS:
            errs = np.concatenate([a.metrics[name]["_err"] for a in self.axes.values()])
            us = [a.metrics[name]["us_per_window"] for a in self.axes.values()]
            est[name] = {"rmse_m": _r(np.sqrt(np.mean(errs**2))), "max_m": _r(np.max(errs)),
                         "us_per_window": _r(float(np.mean(us)), 1)}
        axes = {}
        for ax, a in self.axes.items():
            m = a.model
            axes[ax] = {
                "sensors": list(m.system.sensor_names),
                "position_sources": m.position_sources,
                "correctable_q": m.correctable_q,
                "horizon": self.config.horizon,
                "noise_std": {s: _r(v, 4) for s, v in zip(m.system.sensor_names, m.noise_std,
                                                         strict=True)},
                "offsets_m": {s: _r(v, 3) for s, v in m.offsets.items()},
                "attack_target": a.attack_target,
                "estimators": {k: {kk: vv for kk, vv in v.items() if not kk.startswith("_")}
                               for k, v in a.metrics.items()},
            }
        return {
            "log": self.log,
            "reference": "vehicle_local_position: PX4's own EKF estimate, not ground truth",
            "estimators": est,
            "axes": axes,
            "sensors": {ax: list(a.model.system.sensor_names) for ax, a in self.axes.items()},
            "simulated": sorted({s for a in self.axes.values() for s in a.model.simulated}),
            "rate_hz": self.config.rate,
            "t0_s": _r(float(self.t[0]), 3),
            "t1_s": _r(float(self.t[-1]), 3),
            "elapsed_s": _r(self.elapsed_s, 3),
            "warnings": list(self.warnings),
        }


def _r(v: float, digits: int = 4) -> float:
    return float(round(float(v), digits))


def _intervals(t: np.ndarray, gap: float = 0.5) -> list[tuple[float, float]]:
    if not t.size:
        return []
    breaks = np.flatnonzero(np.diff(t) > gap)
    starts = np.concatenate([[t[0]], t[breaks + 1]])
    ends = np.concatenate([t[breaks], [t[-1]]])
    return list(zip(starts.tolist(), ends.tolist(), strict=True))


def check_log(log: FlightLog, t0: float, t1: float) -> list[str]:
    """Warnings about a log that can serve, with reasons; refuses (InputError) one that cannot."""
    warnings = []
    fixes = [np.isfinite(g.pos[:, 0]) & (g.t >= t0) & (g.t <= t1) for g in log.gps]
    if not any(f.any() for f in fixes):
        raise InputError(f"{log.path}: no GPS fix (fix_type >= 3) between {t0:.1f} s and "
                         f"{t1:.1f} s; a replay needs one")
    rate = log.imu_rate
    if rate < MIN_IMU_RATE:
        warnings.append(f"IMU logged at {rate:.1f} Hz (< {MIN_IMU_RATE:.0f} Hz): the known "
                        "input (acceleration) is poorly sampled; expect larger model errors")
    if log.accel_clipping is not None:
        clip_t = log.imu_t[log.accel_clipping != 0]
        spans = [(a, b) for a, b in _intervals(clip_t) if b >= t0 and a <= t1]
        if spans:
            text = ", ".join(f"{a:.1f}-{b:.1f} s" for a, b in spans)
            warnings.append(f"accelerometer clipping at {text}: the known input is wrong there")
    return warnings


def replay_log(
    log: FlightLog, config: ReplayConfig = ReplayConfig(), *, report=None
) -> ReplayResult:
    """Replay ``log`` on ``config.axes`` under ``config.attack`` (default: :func:`default_attack`).

    ``report``, if given, is called with one line per axis (its sensors and correctable q) and
    with each warning, before that axis is run.

    Raises
    ------
    InputError
        For a log that cannot serve (no GPS fix, no overlap of the topics), a bad time range,
        an attack naming a sensor the axis does not have, or bad options.
    """
    start_clock = time.perf_counter()
    rate = as_positive_float("--rate", config.rate)
    if rate > MAX_RATE:
        raise InputError(f"--rate must be at most {MAX_RATE:g} Hz (a PX4 log's fastest topics); "
                         f"got {rate:g}")
    dt = 1.0 / rate
    T = as_int("--horizon", config.horizon, low=2)
    q_req = as_int("--q", config.q, low=0)
    n_sim = as_int("--sim-receivers", config.sim_receivers, low=0)
    if config.method is not None and config.method not in METHODS:
        raise InputError(f"--method must be one of {sorted(METHODS)}; got {config.method!r}")
    for ax in config.axes:
        if ax not in AXES:
            raise InputError(f"--axis must be n, e, d or all; got {ax!r}")
    gps0 = log.gps[0]
    fix_t = gps0.t[np.isfinite(gps0.pos[:, 0])]
    lo = max(log.imu_t[0], log.att_t[0], log.reference.t[0], fix_t[0] if fix_t.size else 0.0)
    hi = min(log.imu_t[-1], log.att_t[-1], log.reference.t[-1],
             fix_t[-1] if fix_t.size else log.duration)
    t0 = lo if config.t0 is None else float(config.t0)
    t1 = hi if config.t1 is None else float(config.t1)
    if not (lo <= t0 < t1 <= hi + dt):
        raise InputError(f"--t0 {t0:g} --t1 {t1:g}: expected lo <= t0 < t1 <= hi with the span "
                         f"every topic covers, {lo:.2f} s to {hi:.2f} s")
    warnings = check_log(log, t0, t1)
    lines = [f"warning: {w}" for w in warnings]  # reported once every axis is set up
    # the grid starts at the first GPS fix after t0, so 5 Hz GPS samples fall on grid points
    first = fix_t[fix_t >= t0]
    t_start = float(first[0]) if first.size and first[0] < t0 + 1.0 else t0
    grid = t_start + dt * np.arange(int(math.floor((t1 - t_start) / dt)) + 1)
    attack_cfg = config.attack
    if attack_cfg is None:
        attack_cfg = default_attack([])
    attack_step = int(round(attack_cfg.start / dt))
    if not 0 < attack_step < grid.size:
        raise InputError(f"[attack].start {attack_cfg.start:g} s is outside the replay; expected "
                         "> 0 (the clean lead-in before it calibrates offsets and noise) and "
                         "inside it "
                         f"(0 to {grid[-1] - grid[0]:.1f} s after t0)")
    lead = np.arange(attack_step)  # the clean lead-in: calibration only
    U3 = known_input(log, grid, dt)
    ref = log.reference
    R3 = np.column_stack([np.interp(grid, ref.t, ref.pos[:, i]) for i in range(3)])
    # rangefinder: distance along the body z axis → vertical, with the attitude at the sample
    rng_series = None
    if log.range is not None and log.range.t.size:
        cos_tilt = rotation(attitude_at(log, log.range.t))[:, 2, 2]
        rng_series = (log.range.t, log.range.pos[:, 2] * cos_tilt)
    rngen = np.random.default_rng(config.seed)
    notes: list[str] = []
    axes, setups = {}, {}
    for ax in config.axes:
        i = AXES[ax]
        names, cols, relative, simulated = [], [], [], []
        for g in log.gps:
            names.append(f"{g.name}.pos")
            cols.append(nearest_on_grid(g.t, g.pos[:, i], grid, dt))
            vel = nearest_on_grid(g.t, g.vel[:, i], grid, dt)
            if np.isfinite(vel).any():
                names.append(f"{g.name}.vel")
                cols.append(vel)
        gps_pos = cols[0]
        if ax == "d":
            if log.baro is not None:
                names.append("baro.pos")
                cols.append(nearest_on_grid(log.baro.t, log.baro.pos[:, 2], grid, dt))
                relative.append("baro.pos")
            if rng_series is not None:
                names.append("range.pos")
                cols.append(nearest_on_grid(rng_series[0], rng_series[1], grid, dt))
                relative.append("range.pos")
        if log.vio is not None:
            names.append("vio.pos")
            cols.append(nearest_on_grid(log.vio.t, log.vio.pos[:, i], grid, dt))
            relative.append("vio.pos")
            vel = nearest_on_grid(log.vio.t, log.vio.vel[:, i], grid, dt)
            if np.isfinite(vel).any():
                names.append("vio.vel")
                cols.append(vel)
        # the EKF's frame may sit off the GPS (its height reference is often the baro): the
        # reference is moved onto the first GPS on the clean lead-in, a constant per axis
        ref_shift = float(np.nanmedian(gps_pos[lead] - R3[lead, i]))
        if not np.isfinite(ref_shift):
            ref_shift = 0.0
        ref_axis = R3[:, i] + ref_shift
        if n_sim:
            # the real GPS error series (GPS − reference), shifted in time: simulated receivers
            err = gps_pos - ref_axis
            shift = max(1, int(round(config.sim_shift / dt)))
            for j in range(1, n_sim + 1):
                names.append(f"sim{j}.pos")
                cols.append(ref_axis + np.roll(err, j * shift))
                simulated.append(f"sim{j}.pos")
        Y = np.column_stack(cols)
        # offsets of relative sensors to the first GPS, on the clean lead-in
        offsets = {}
        for s in relative:
            c = names.index(s)
            diff = Y[lead, c] - gps_pos[lead]
            if not np.isfinite(diff).any():
                raise InputError(f"{log.path}: {s} and {names[0]} have no common sample in the "
                                 "lead-in before the attack; cannot calibrate its offset")
            offsets[s] = float(np.nanmedian(diff))
            Y[:, c] -= offsets[s]
        noise = np.array([lead_in_noise_std(Y[:, c], lead) for c in range(Y.shape[1])])
        model = axis_model(ax, names, noise, dt=dt, bias=config.bias, horizon=T,
                           simulated=simulated, relative=relative, offsets=offsets)
        lines.append(_axis_line(model, T))
        if model.correctable_q < q_req:
            warnings.append(
                f"axis {ax}: {model.position_sources} independent position source(s) "
                f"<= 2q = {2 * q_req}: no attack on position is correctable (a constant offset "
                f"is seen only by position sensors); correctable q = {model.correctable_q}")
            lines.append(f"warning: {warnings[-1]}")
        notes.append(f"axis {ax}: reference shifted by {ref_shift:+.3f} m onto {names[0]} "
                     "(median on the lead-in)")
        E = _attack_matrix(attack_cfg, names, grid.size, dt, attack_step, rngen)
        setups[ax] = (model, Y, E, U3[:, i], ref_axis)
    for line in lines:
        if report is not None:
            report(line)
    for ax, (model, Y, E, u, ref_axis) in setups.items():
        axes[ax] = _run_axis(model, Y, E, u, ref_axis, attack_cfg, T, config)
    elapsed = time.perf_counter() - start_clock
    return ReplayResult(log.path, grid, axes, tuple(warnings), tuple(notes), elapsed, config)


def _attack_matrix(cfg: AttackSection, names: list[str], N: int, dt: float, start: int, rng):
    if cfg.target not in names:
        raise InputError(f"[attack].target {cfg.target!r} is not a sensor of this axis; "
                         f"expected one of {names}")
    target = names.index(cfg.target)
    p = len(names)
    if cfg.signal == "ramp":
        attack = attacks.ramp(N, p, [target], cfg.slope * dt, start=start)
    else:
        attack = attacks.sinusoid(N, p, [target], cfg.amplitude, cfg.period / dt, start=start)
    if cfg.noise_std > 0:
        pool = list(cfg.noise_from) or [n for n in names if n != cfg.target]
        for n in pool:
            if n not in names:
                raise InputError(f"[attack].noise_from names {n!r}; expected sensors of {names}")
        idx = [names.index(n) for n in pool]
        attack = attack + attacks.gaussian_noise(N, p, idx, cfg.noise_std,
                                                 count=cfg.noise_count, start=start, rng=rng)
    return attack.values


def _run_axis(model: AxisModel, Y_clean, E, u, reference, attack_cfg, T, config):
    system = model.system
    names = list(system.sensor_names)
    N, n = Y_clean.shape[0], system.n_states
    Y = np.where(np.isnan(Y_clean), np.nan, Y_clean + E)
    U = u.reshape(N, 1)
    R = model.noise_std**2
    dt = system.dt
    q_std = [config.accel_std * dt * dt / 2, config.accel_std * dt]
    if config.bias:
        q_std.append(config.bias_std)
    Q = np.array(q_std) ** 2
    # prior: the first position and velocity seen (any sensor), no bias
    x0 = np.zeros(n)
    for c, s in enumerate(names):
        col = Y_clean[:, c]
        ok = np.flatnonzero(np.isfinite(col[:5]))
        if ok.size:
            x0[0 if s.endswith(".pos") else 1] = col[ok[0]]
    P0 = np.array([4.0, 1.0, 0.1][:n])
    filters = {
        "KF": KalmanFilter(system, Q, R, x0=x0, P0=P0),
        "KF (gated)": GatedKalmanFilter(system, Q, R, x0=x0, P0=P0),
        # No innovation gate in KF+SE: a real log's model errors (a 10 Hz IMU as known input)
        # are far beyond Q, so a 5-sigma gate locks every sensor out, as it does the gated KF
        # (hundreds of metres on motor_failure); here the decoder is the defence.
        "KF+SE": SecureKalmanFilter(system, Q, R, T, x0=x0, P0=P0, gate=None,
                                    **({} if config.method is None else
                                       {"method": config.method})),
    }
    traces, seconds = {}, {}
    for name, f in filters.items():
        start = time.perf_counter()
        traces[name] = f.filter(Y, U)
        seconds[name] = time.perf_counter() - start
    estimates = {name: tr.x[:, 0] for name, tr in traces.items()}
    estimates["SE"] = traces["KF+SE"].x_secure[:, 0]
    seconds["SE"] = seconds["KF+SE"]
    metrics = {}
    scored = np.arange(T - 1, N)
    for name in ESTIMATORS:
        x = estimates[name][scored]
        ok = np.isfinite(x)
        err = np.abs(x[ok] - reference[scored][ok])
        metrics[name] = {
            "rmse_m": _r(np.sqrt(np.mean(err**2))),
            "max_m": _r(np.max(err)),
            "us_per_window": _r(1e6 * seconds[name] / N, 1),
            "steps_scored": int(ok.sum()),
            "_err": err,
        }
        if name == "KF+SE":
            tr = traces["KF+SE"]
            metrics[name]["windows_not_answered"] = int(
                sum(1 for d, s in zip(tr.decoded, tr.decode_status, strict=True)
                    if d and s not in ("optimal", "converged")))
            metrics[name]["flagged"] = {s: int(c) for s, c in zip(names, tr.flagged.sum(axis=0),
                                                                   strict=True)}
    return AxisReplay(model, Y_clean, Y, U, reference, estimates, metrics, attack_cfg.target)


def _axis_line(m: AxisModel, horizon: int) -> str:
    sensors = ", ".join(s + (" (simulated)" if s in m.simulated else "")
                        for s in m.system.sensor_names)
    return (f"axis {m.axis}: {sensors}; {m.position_sources} position source(s), "
            f"correctable q = {m.correctable_q} at T = {horizon}")
