"""What a scenario run is built from, read off its config: the steps, the attack, ``q`` and the
window, the filters' noise, the decoders' options and the secure design (one per sensor set and
process, cached)."""

from __future__ import annotations

import functools

import numpy as np

from .. import attacks
from .._validation import InputError
from ..analysis import CorrectabilityReport, analyze, max_correctable
from ..decoders.secure import DEFAULT_METHOD
from ..design import design_secure_gain
from ..models import quadrotor
from ..scenarios import Scenario
from ..systems import LTISystem

POSITIONS = ("p_x", "p_y", "p_z")

#: the receiver's prior on the state: zero mean, this standard deviation (m, m/s, rad)
PRIOR_STD = 10.0

#: the sensor noise std the filters assume in a scenario without measurement noise (R must be
#: positive definite); also the attack threshold's unit there
R_FALLBACK_STD = 1e-3

#: l0's search budget in the scenarios (its default is 200 000). A level tree needs 10⁴ leaves
#: on the quadrotor's 5 sensors at q = 2; where the rows left clean by 2 sensors stay
#: numerically rank-deficient over many steps (a draw whose design sees an axis only through
#: couplings of ~1e-12), the tree does not close and grows to the budget: 57-125 s a run at
#: 200 000. Over the budget l0 answers solver_failed: the window is reported and skipped.
L0_MAX_LEAVES = 20_000


def decoder_method(s: Scenario) -> str:
    return DEFAULT_METHOD if s.estimator.method == "default" else s.estimator.method


def n_steps(s: Scenario, dt: float) -> int:
    return max(2, int(round(s.duration / dt)))


def check_window_fits(s: Scenario, N: int, T: int, dt: float, label: str) -> None:
    if N < T:  # no window would ever be decoded, and no metric scored
        raise InputError(
            f"duration={s.duration} s gives {N} steps, fewer than the window T={T} of {label}; "
            f"expected a duration of at least {T * dt:g} s"
        )


def _index(names: tuple[str, ...], wanted: tuple[str, ...], where: str) -> list[int]:
    out = []
    for w in wanted:
        if w not in names:
            raise InputError(f"{where} names {w!r}, which is not measured; measured: {names}")
        out.append(names.index(w))
    return out


def make_attack(s: Scenario, sensors: tuple[str, ...], N: int, dt: float, rng) -> attacks.Attack:
    """The scenario's attack: a signal on ``target`` plus noise on ``noise_count`` other sensors."""
    a = s.attack
    (target,) = _index(sensors, (a.target,), "[attack].target")
    start = int(round(a.start / dt))
    if a.signal == "ramp":
        signal = attacks.ramp(N, len(sensors), [target], a.slope * dt, start=start)
    else:
        signal = attacks.sinusoid(N, len(sensors), [target], a.amplitude, a.period / dt,
                                  start=start)
    pool = a.noise_from or tuple(n for n in sensors if n != a.target)
    idx = _index(sensors, pool, "[attack].noise_from")
    if a.noise_std == 0:
        return signal
    noise = attacks.gaussian_noise(N, len(sensors), idx, a.noise_std, count=a.noise_count, rng=rng)
    return signal + noise


def q_and_horizon(s: Scenario, system: LTISystem, label: str,
                  report: CorrectabilityReport | None = None) -> tuple[int, int, dict]:
    """The scenario's ``q``, its window ``T`` and the flown loop's analysis for that ``q``.

    ``report`` is the loop's analysis when the caller has it (the secure design's own of the
    closed loop it returns, ``SecureDesign.report`` / ``lqr_report``): it is retargeted to the
    scenario's ``q`` (:meth:`CorrectabilityReport.for_q`) rather than the loop analysed again;
    the design's is for the most its supports correct, the scenario's ``q`` may be another.
    """
    p = system.n_sensors
    q = max_correctable(p) if s.estimator.q == -1 else s.estimator.q
    q_used = min(q, max_correctable(p))
    report = analyze(system, q=q_used) if report is None else report.for_q(q_used)
    T = s.estimator.horizon or report.horizon
    if T is None:
        raise InputError(
            f"Theorem 1 gives no horizon for {label} ({'; '.join(report.reasons)}); "
            "set [estimator].horizon to a number"
        )
    return q, int(T), report.to_dict()


def noise_cov(std: float, size: int) -> np.ndarray | None:
    return None if std == 0 else np.full(size, std**2)


def _measurement_std(s: Scenario) -> float:
    """The sensor noise std the filters assume: ``[estimator]``'s, 0 meaning the truth's
    (``[noise]``); 0 in a noiseless scenario (callers needing R > 0 fall back to
    ``R_FALLBACK_STD``)."""
    return s.estimator.kf_measurement_std or s.noise.measurement_std


def filter_noise(s: Scenario, n: int, p: int) -> tuple[np.ndarray, np.ndarray]:
    """The Kalman filters' ``Q, R``: ``[estimator]``'s assumed stds, 0 meaning the truth's
    (``[noise]``). ``Q`` may be 0 (a flight with no process noise, as the paper's MITM: the
    filters then know the model is exact); ``R`` must be positive definite, so a noiseless
    scenario's filters assume ``R_FALLBACK_STD``."""
    q_std = s.estimator.kf_process_std or s.noise.process_std
    r_std = _measurement_std(s) or R_FALLBACK_STD
    return np.full(n, q_std**2), np.full(p, r_std**2)


def attack_tol(s: Scenario) -> float:
    r_std = _measurement_std(s) or R_FALLBACK_STD
    return s.estimator.attack_tol_sigmas * r_std


def method_options(s: Scenario, method: str) -> dict:
    """Options a compared method needs under noise (l0: its consistency threshold)."""
    if method == "l0":
        r_std = _measurement_std(s)
        out = {"max_leaves": L0_MAX_LEAVES}
        return out | ({"tol": s.estimator.l0_tol_sigmas * r_std} if r_std > 0 else {})
    return {}


def secure_design(quad, sensors, s: Scenario, objective: str = "conditioning"):
    return _design_cached(tuple(sensors), s.controller.cost_budget, s.controller.design_seed,
                          objective)


@functools.lru_cache(maxsize=64)
def _design_cached(sensors: tuple[str, ...], cost_budget: float, seed: int, objective: str):
    # deterministic per (sensors, budget, seed) and frozen: one design per process serves the
    # MITM draw and the GPS set with the same sensors, and both GPS estimator models
    quad = quadrotor()
    return design_secure_gain(quad.open_loop(*sensors), Q=quad.Q, R=quad.R, objective=objective,
                              cost_budget=cost_budget, rng=seed)
