"""Tests of secest.filters: Kalman filter, gated Kalman filter and KF+SE (Algorithm 1)."""

from __future__ import annotations

import re

import numpy as np
import pytest

import secest
from secest.attacks import ramp
from secest.filters import (
    ATTACK_SIGMAS,
    CORRECTIONS,
    Estimate,
    FilterTrace,
    GatedKalmanFilter,
    KalmanFilter,
    SecureKalmanFilter,
    as_covariance,
)


def random_system(seed: int, n: int = 3, p: int = 5, m: int = 0) -> secest.LTISystem:
    """Distinct positive real eigenvalues and generic C: full supports, Theorem 1 applies."""
    rng = np.random.default_rng(seed)
    lam = np.array([0.7, 0.85, 0.97, 0.6, 0.9][:n])
    V = rng.normal(size=(n, n))
    A = V @ np.diag(lam) @ np.linalg.solve(V, np.eye(n))
    B = rng.normal(size=(n, m)) if m else None
    return secest.LTISystem(A, rng.normal(size=(p, n)), B=B)


def outputs(system: secest.LTISystem, x0, N, U=None, rng=None, Q=0.0):
    """True states and noise-free outputs of ``system`` (row k = step k)."""
    rng = np.random.default_rng(rng)
    X = np.empty((N, system.n_states))
    x = np.asarray(x0, dtype=float)
    for k in range(N):
        X[k] = x
        x = system.A @ x + (0 if U is None else system.B @ U[k])
        if Q:
            x = x + rng.normal(scale=np.sqrt(Q), size=x.size)
    return X, X @ system.C.T


# -- Kalman filter ------------------------------------------------------------------------------
def scalar_riccati_prior(a, c, q, r):
    """Closed form of the scalar DARE  P = a² P r / (c² P + r) + q  (positive root)."""
    # c² P² + (r − a² r − q c²) P − q r = 0
    b = r - a * a * r - q * c * c
    return (-b + np.sqrt(b * b + 4 * c * c * q * r)) / (2 * c * c)


@pytest.mark.parametrize(
    "a,c,q,r", [(0.9, 1.0, 0.1, 1.0), (1.0, 2.0, 0.5, 0.3), (1.2, 0.7, 0.01, 2.0)]
)
def test_scalar_steady_state_matches_closed_form(a, c, q, r):
    sys = secest.LTISystem([[a]], [[c]])
    kf = KalmanFilter(sys, Q=q, R=r, P0=5.0)
    ss = kf.steady_state()
    P_prior = scalar_riccati_prior(a, c, q, r)
    assert ss.P_prior[0, 0] == pytest.approx(P_prior, rel=1e-10)
    assert ss.gain[0, 0] == pytest.approx(P_prior * c / (c * c * P_prior + r), rel=1e-10)
    assert ss.P[0, 0] == pytest.approx(P_prior * r / (c * c * P_prior + r), rel=1e-10)
    assert kf.steady_state_gain()[0, 0] == pytest.approx(ss.gain[0, 0])
    # the time-varying filter converges to it, whatever the data
    for y in np.random.default_rng(0).normal(size=200):
        est = kf.step([y])
    assert est.P_prior[0, 0] == pytest.approx(P_prior, rel=1e-9)


def test_scalar_time_varying_covariance_and_mean_match_closed_form():
    """Q = 0, A = C = 1: x̂(k) is the precision-weighted mean of the prior and the data."""
    sys = secest.LTISystem([[1.0]], [[1.0]])
    x0, P0, r = 3.0, 2.0, 0.5
    ys = np.random.default_rng(1).normal(1.0, 1.0, size=30)
    kf = KalmanFilter(sys, Q=0.0, R=r, x0=[x0], P0=P0)
    for k, y in enumerate(ys):
        est = kf.step([y])
        info = 1 / P0 + (k + 1) / r  # 1/P(k) = 1/P0 + (k+1)/r
        assert est.P[0, 0] == pytest.approx(1 / info, rel=1e-12)
        assert est.x[0] == pytest.approx((x0 / P0 + ys[: k + 1].sum() / r) / info, rel=1e-12)
        assert est.innovation[0] == pytest.approx(y - est.x_prior[0])
        assert est.innovation_std[0] == pytest.approx(np.sqrt(est.P_prior[0, 0] + r))


def test_multivariate_filter_converges_to_dare_gain_and_stays_symmetric():
    sys = random_system(2)
    kf = KalmanFilter(sys, Q=np.diag([0.1, 0.2, 0.05]), R=0.3, P0=10.0)
    _, Y = outputs(sys, [1.0, -2.0, 0.5], 300)
    tr = kf.filter(Y)
    ss = kf.steady_state()
    np.testing.assert_allclose(kf.P, ss.P, rtol=1e-8, atol=1e-12)
    np.testing.assert_allclose(tr.P, np.swapaxes(tr.P, 1, 2), atol=0)
    assert np.all(np.linalg.eigvalsh(tr.P) > 0)
    # DARE residual of the steady prior
    A, C, Q, R = sys.A, sys.C, kf.Q, kf.R
    P = ss.P_prior
    rhs = A @ P @ A.T - A @ P @ C.T @ np.linalg.solve(C @ P @ C.T + R, C @ P @ A.T) + Q
    np.testing.assert_allclose(P, rhs, atol=1e-10)


def test_filter_batch_equals_stepping_and_uses_input_convention():
    sys = random_system(3, m=2)
    rng = np.random.default_rng(3)
    U = rng.normal(size=(40, 2))
    X, Y = outputs(sys, [0.5, 1.0, -1.0], 40, U)
    kf = KalmanFilter(sys, Q=1e-6, R=1e-4, x0=X[0], P0=1e-8)
    tr = kf.filter(Y, U)
    # with the exact prior and exact inputs (row k applied between k and k+1) x̂ = x
    np.testing.assert_allclose(tr.x, X, atol=1e-8)
    kf2 = KalmanFilter(sys, Q=1e-6, R=1e-4, x0=X[0], P0=1e-8)
    xs = [kf2.step(Y[k], None if k == 0 else U[k - 1]).x for k in range(40)]
    np.testing.assert_array_equal(np.array(xs), tr.x)
    assert isinstance(tr, FilterTrace) and len(tr) == 40
    # N-1 rows of Us are accepted (the last input is never used)
    np.testing.assert_array_equal(kf.filter(Y, U[:-1]).x, tr.x)
    # a wrongly shifted input sequence gives a visibly wrong estimate
    shifted = kf.filter(Y, np.roll(U, 1, axis=0))
    assert np.abs(shifted.x - X).max() > 1e-3


def test_missing_entries_are_dropped_from_the_update():
    sys = random_system(4)
    rng = np.random.default_rng(4)
    _, Y = outputs(sys, [1.0, 2.0, 3.0], 25)
    Y = Y + rng.normal(scale=0.1, size=Y.shape)
    R = np.diag([0.1, 0.2, 0.3, 0.4, 0.5])
    Ym = Y.copy()
    Ym[:, 2] = np.nan
    tr = KalmanFilter(sys, Q=0.01, R=R).filter(Ym)
    # same as the filter that never had sensor 2
    keep = [0, 1, 3, 4]
    ref = KalmanFilter(sys.with_sensors(keep), Q=0.01, R=R[np.ix_(keep, keep)]).filter(Y[:, keep])
    np.testing.assert_allclose(tr.x, ref.x, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(tr.P, ref.P, rtol=1e-12, atol=1e-14)
    assert tr.missing[:, 2].all() and not tr.used[:, 2].any()
    assert np.all(tr.innovation[:, 2] == 0) and np.isfinite(tr.x).all()
    assert not tr.rejected.any()


def test_a_huge_finite_measurement_is_not_taken_for_a_missing_one():
    """A finite y far beyond the filter's scale is used, not taken for missing (NaN), and
    leaks no warning; the common case's shared "none" record is not a missing flag."""
    sys = random_system(4)
    y = np.array([1.0, 2.0, 1e200, 3.0, 4.0])
    est = KalmanFilter(sys, Q=0.01, R=0.1).step(y)
    assert not est.missing.any() and est.used.all()
    assert np.isfinite(est.x).all() and np.abs(est.x).max() > 1e150  # the huge entry moved x
    np.testing.assert_array_equal(est.corrected, y)
    # one NaN beside it: only that entry is missing
    y[0] = np.nan
    est = KalmanFilter(sys, Q=0.01, R=0.1).step(y)
    np.testing.assert_array_equal(est.missing, [True, False, False, False, False])
    assert est.innovation[0] == 0 and est.corrected[0] == 0 and est.used[1:].all()


def test_all_missing_step_keeps_the_prediction():
    sys = random_system(5)
    kf = KalmanFilter(sys, Q=0.01, R=0.1)
    kf.step(np.ones(5))
    est = kf.step(np.full(5, np.nan))
    np.testing.assert_array_equal(est.x, est.x_prior)
    np.testing.assert_array_equal(est.P, est.P_prior)
    assert est.missing.all() and not est.used.any() and est.k == 1


def test_estimate_arrays_are_read_only():
    est = KalmanFilter(random_system(6), Q=0.1, R=0.1).step(np.ones(5))
    assert isinstance(est, Estimate)
    with pytest.raises(ValueError, match="read-only"):
        est.x[0] = 1.0
    with pytest.raises(AttributeError):
        est.k = 3  # type: ignore[misc]


def test_reset_restores_the_prior():
    kf = KalmanFilter(random_system(7), Q=0.1, R=0.1, x0=[1.0, 2.0, 3.0], P0=2.0)
    a = kf.step(np.ones(5)).x
    kf.step(np.zeros(5))
    kf.reset()
    assert kf.k == 0
    np.testing.assert_array_equal(kf.step(np.ones(5)).x, a)


# -- gated Kalman filter --------------------------------------------------------------------------
def constant_velocity(dt: float = 0.1) -> secest.LTISystem:
    """One position sensor sees the position: the situation of a GPS axis."""
    return secest.LTISystem([[1.0, dt], [0.0, 1.0]], [[1.0, 0.0]])


def test_gate_rejects_an_outlier_spike():
    sys = constant_velocity()
    sigma = 0.1
    rng = np.random.default_rng(8)
    X, Y = outputs(sys, [0.0, 1.0], 100)
    Y = Y + rng.normal(scale=sigma, size=Y.shape)
    spiked = Y.copy()
    spiked[60, 0] += 100 * sigma
    gated = GatedKalmanFilter(sys, Q=np.diag([1e-6, 1e-4]), R=sigma**2, P0=1.0)
    tr = gated.filter(spiked)
    assert tr.rejected[60, 0] and tr.rejected.sum() == 1
    assert not tr.used[60, 0]
    assert tr.innovation[60, 0] / tr.innovation_std[60, 0] > 5
    # same as if the spike had been missing
    holed = Y.copy()
    holed[60, 0] = np.nan
    ref = KalmanFilter(sys, Q=np.diag([1e-6, 1e-4]), R=sigma**2, P0=1.0).filter(holed)
    np.testing.assert_allclose(tr.x, ref.x, rtol=1e-12, atol=1e-12)
    # the plain filter is thrown off by it
    plain = KalmanFilter(sys, Q=np.diag([1e-6, 1e-4]), R=sigma**2, P0=1.0).filter(spiked)
    assert abs(plain.x[60, 0] - X[60, 0]) > 5 * abs(tr.x[60, 0] - X[60, 0])


def test_gate_follows_a_slow_ramp():
    """Each step's innovation stays inside the gate, so the estimate is dragged along."""
    sys = constant_velocity()
    sigma = 0.1
    rng = np.random.default_rng(9)
    N = 300
    X, Y = outputs(sys, [0.0, 1.0], N)
    attack = ramp(N, 1, 0, 0.2 * sigma, start=50)
    Ya = attack.apply(Y + rng.normal(scale=sigma, size=Y.shape))
    tr = GatedKalmanFilter(sys, Q=np.diag([1e-6, 1e-4]), R=sigma**2, P0=1.0).filter(Ya)
    assert not tr.rejected.any()
    final_error = tr.x[-1, 0] - X[-1, 0]
    assert final_error == pytest.approx(attack.values[-1, 0], rel=0.2)  # followed the lie


def test_gate_width_is_respected():
    sys = secest.LTISystem([[1.0]], [[1.0]])
    kf = GatedKalmanFilter(sys, Q=0.0, R=1.0, P0=3.0, gate=2.0)  # S = 4, sqrt(S) = 2
    assert kf.step([3.9]).rejected[0] == False  # noqa: E712  (|ν|/σ = 1.95)
    kf.reset()
    assert kf.step([4.1]).rejected[0] == True  # noqa: E712  (|ν|/σ = 2.05)


# -- KF + SE (Algorithm 1) ----------------------------------------------------------------------
@pytest.mark.parametrize("correction", CORRECTIONS)
def test_secure_filter_without_attack_is_the_kalman_filter(correction):
    sys = random_system(10)
    T = secest.analyze(sys, q=1).horizon
    _, Y = outputs(sys, [2.0, -1.0, 0.5], 3 * T)
    kf = KalmanFilter(sys, Q=0.01, R=0.01, P0=4.0).filter(Y)
    # the paper's Algorithm 1 (prior start, no gate): exactly the Kalman filter without attack
    skf = SecureKalmanFilter(sys, Q=0.01, R=0.01, P0=4.0, horizon=T, correction=correction,
                             start="prior", gate=None)
    tr = skf.filter(Y)
    assert not tr.decoded[: T - 1].any() and tr.decoded[T - 1 :].all()
    assert not tr.flagged.any()
    assert all(s == "optimal" for s in tr.decode_status[T - 1 :])
    assert tr.decode_status[0] is None
    np.testing.assert_allclose(tr.x, kf.x, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(np.abs(tr.attack_estimate).max(), 0.0, atol=1e-8)


def test_secure_filter_without_attack_does_no_harm_under_noise():
    sys = random_system(11)
    T = secest.analyze(sys, q=1).horizon
    rng = np.random.default_rng(11)
    N, sigma = 150, 0.05
    X, Y = outputs(sys, [2.0, -1.0, 0.5], N, rng=rng, Q=1e-4)
    Y = Y + rng.normal(scale=sigma, size=Y.shape)
    kf = KalmanFilter(sys, Q=1e-4, R=sigma**2).filter(Y)
    tr = SecureKalmanFilter(sys, Q=1e-4, R=sigma**2, horizon=T).filter(Y)
    assert tr.flagged.mean() < 0.01  # false alarms at 4 σ are rare
    rmse = lambda x: np.sqrt(np.mean((x[T:] - X[T:]) ** 2))  # noqa: E731
    assert rmse(tr.x) <= 1.05 * rmse(kf.x)


def test_secure_filter_removes_a_large_ramp_the_kalman_filter_cannot():
    sys = random_system(12)
    T = secest.analyze(sys, q=1).horizon
    rng = np.random.default_rng(12)
    N, sigma = 120, 0.02
    X, Y = outputs(sys, [1.0, 1.0, -1.0], N, rng=rng, Q=1e-5)
    attack = ramp(N, 5, 0, 1.0, start=T)  # grows to ~100 (thousands of σ)
    noisy = Y + rng.normal(scale=sigma, size=Y.shape)
    Ya = attack.apply(noisy)
    kf = KalmanFilter(sys, Q=1e-5, R=sigma**2).filter(Ya)
    skf = SecureKalmanFilter(sys, Q=1e-5, R=sigma**2, horizon=T).filter(Ya)
    clean = KalmanFilter(sys, Q=1e-5, R=sigma**2).filter(noisy)
    err = lambda tr: np.abs(tr.x[T:] - X[T:]).max()  # noqa: E731
    assert err(kf) > 10.0
    assert err(skf) < 5 * err(clean) + 5 * sigma
    # the decoder found the attack where it was and flagged nothing else
    attacked = attack.mask[T:]
    assert tr_flag_rate(skf.flagged[T:], attacked) > 0.97
    assert skf.flagged[T:][~attacked].mean() < 0.01
    np.testing.assert_allclose(
        skf.attack_estimate[T:, 0], attack.values[T:, 0], atol=10 * sigma
    )
    # the secure estimator's own estimate is good too, and NaN before the window fills
    assert np.isnan(skf.x_secure[: T - 1]).all()
    assert np.abs(skf.x_secure[T:] - X[T:]).max() < 1.0


def tr_flag_rate(flagged: np.ndarray, mask: np.ndarray) -> float:
    return float(flagged[mask].mean())


def test_secure_filter_window_uses_known_inputs():
    """Noise-free with known inputs: ê = 0 and the window's own estimate is x(k) exactly."""
    sys = random_system(13, m=2)
    T = secest.analyze(sys, q=1).horizon
    rng = np.random.default_rng(13)
    N = 2 * T + 3
    U = rng.normal(size=(N, 2))
    X, Y = outputs(sys, [0.3, -0.2, 1.0], N, U)
    tr = SecureKalmanFilter(sys, Q=0.01, R=0.01, horizon=T).filter(Y, U)
    np.testing.assert_allclose(tr.attack_estimate, 0.0, atol=1e-7)
    np.testing.assert_allclose(tr.x_secure[T - 1 :], X[T - 1 :], atol=1e-7)
    assert not tr.flagged.any()


def test_secure_filter_with_inputs_removes_a_bias():
    sys = random_system(14, m=1)
    T = secest.analyze(sys, q=1).horizon
    rng = np.random.default_rng(14)
    N = 3 * T
    U = rng.normal(size=(N, 1))
    X, Y = outputs(sys, [0.3, -0.2, 1.0], N, U)
    from secest.attacks import bias

    attack = bias(N, 5, 3, 50.0, start=T)  # after the window fills: ê(k) = 0 before
    tr = SecureKalmanFilter(sys, Q=1e-6, R=1e-4, horizon=T).filter(attack.apply(Y), U)
    assert tr.flagged[T:, 3].all() and not tr.flagged[:, [0, 1, 2, 4]].any()
    clean = KalmanFilter(sys, Q=1e-6, R=1e-4).filter(Y, U)
    np.testing.assert_allclose(tr.x[: T - 1], clean.x[: T - 1])  # before the first window
    assert np.abs(tr.x[T:] - X[T:]).max() < 2 * np.abs(clean.x[T:] - X[T:]).max() + 1e-3


def test_secure_filter_handles_missing_entries():
    sys = random_system(15)
    T = secest.analyze(sys, q=1).horizon
    N = 3 * T
    X, Y = outputs(sys, [1.0, 0.0, -1.0], N)
    attack = ramp(N, 5, 1, 2.0, start=T)
    Ya = attack.apply(Y)
    Ya[::3, 4] = np.nan
    Ya[T + 2, :] = np.nan  # a whole step lost
    tr = SecureKalmanFilter(sys, Q=1e-6, R=1e-4, horizon=T).filter(Ya)
    assert np.isfinite(tr.x).all() and np.isfinite(tr.attack_estimate).all()
    assert tr.missing[::3, 4].all() and not tr.used[::3, 4].any()
    assert np.all(tr.attack_estimate[np.isnan(Ya)] == 0)
    assert all(s == "optimal" for s in tr.decode_status[T - 1 :])
    assert tr.flagged[T:, 1][~np.isnan(Ya[T:, 1])].all()
    assert np.abs(tr.x[-T:] - X[-T:]).max() < 0.05


def test_unobservable_window_falls_back_to_the_kalman_step():
    sys = random_system(16)
    T = secest.analyze(sys, q=1).horizon
    skf = SecureKalmanFilter(sys, Q=0.01, R=0.01, horizon=T)
    for _ in range(T):
        est = skf.step(np.full(5, np.nan))
    assert est.decoded and est.decode_status == "unobservable"
    assert est.x_secure is None and not est.flagged.any()
    np.testing.assert_array_equal(est.x, est.x_prior)


def test_secure_filter_default_threshold_and_gate_option():
    sys = random_system(17)
    R = np.diag([0.01, 0.04, 0.09, 0.16, 0.25])
    skf = SecureKalmanFilter(sys, Q=0.01, R=R, horizon=8)
    np.testing.assert_allclose(skf.attack_tol, ATTACK_SIGMAS * np.sqrt(np.diag(R)))
    assert isinstance(SecureKalmanFilter(sys, 0.01, R, 8, gate=3.0).kf, GatedKalmanFilter)
    assert SecureKalmanFilter(sys, 0.01, R, 8, attack_tol=0.5).attack_tol.tolist() == [0.5] * 5
    K = KalmanFilter(sys, 0.01, R).steady_state_gain()
    np.testing.assert_allclose(skf.steady_state_gain(), K)
    assert "horizon=8" in repr(skf) and "KalmanFilter(" in repr(KalmanFilter(sys, 0.01, R))


# -- validation --------------------------------------------------------------------------------
def test_bad_inputs_raise_clear_errors():
    sys = random_system(18)
    with pytest.raises(secest.InputError, match="system must be an LTISystem or a python-"
                       "control StateSpace; got ndarray"):
        KalmanFilter(np.eye(3), 0.1, 0.1)
    with pytest.raises(secest.InputError, match="Q must be positive semi-definite"):
        KalmanFilter(sys, -np.eye(3), 0.1)
    with pytest.raises(secest.InputError, match="R must be positive definite"):
        KalmanFilter(sys, 0.1, np.zeros(5))
    with pytest.raises(secest.InputError, match="R must be symmetric"):
        KalmanFilter(sys, 0.1, np.eye(5) + np.triu(np.ones((5, 5)), 1))
    with pytest.raises(secest.InputError, match=r"Q has 2 rows; expected size=3"):
        KalmanFilter(sys, np.eye(2), 0.1)
    with pytest.raises(secest.InputError, match=r"R has 4 entries; expected size=5"):
        KalmanFilter(sys, 0.1, np.ones(4))
    with pytest.raises(secest.InputError, match="Q must be a number or a numeric array; got None"):
        KalmanFilter(sys, None, 0.1)
    with pytest.raises(secest.InputError, match="R must be a number or a numeric array"):
        KalmanFilter(sys, 0.1, "big")
    with pytest.raises(secest.InputError, match="Q contains 1 non-finite"):
        KalmanFilter(sys, np.inf, 0.1)
    with pytest.raises(secest.InputError, match=r"x0 has 2 entries; expected n_states=3"):
        KalmanFilter(sys, 0.1, 0.1, x0=[1.0, 2.0])
    with pytest.raises(secest.InputError, match="P0 must be positive semi-definite"):
        KalmanFilter(sys, 0.1, 0.1, P0=-1.0)
    kf = KalmanFilter(sys, 0.1, 0.1)
    with pytest.raises(secest.InputError, match=r"y has 4 entries; expected n_sensors=5"):
        kf.step(np.ones(4))
    with pytest.raises(secest.InputError, match="y contains infinite entries"):
        kf.step([1, 1, np.inf, 1, 1])
    # a batch is validated once, as a whole, before any step (the steps take it as validated)
    bad = np.ones((4, 5))
    bad[2, 1] = np.inf
    for filt in (KalmanFilter(sys, 0.1, 0.1), SecureKalmanFilter(sys, 0.1, 0.1, 2)):
        with pytest.raises(secest.InputError, match="Ys contains infinite entries"):
            filt.filter(bad)
        assert filt.k == 0
    with pytest.raises(secest.InputError, match="u was given but the system has no input matrix B"):
        kf.step(np.ones(5), [1.0])
    with pytest.raises(secest.InputError, match="Us was given but the system has no input"):
        kf.filter(np.ones((3, 5)), np.ones((3, 1)))
    with pytest.raises(secest.InputError, match=r"Ys has 4 columns; expected n_sensors=5"):
        kf.filter(np.ones((3, 4)))
    sysu = random_system(18, m=2)
    kfu = KalmanFilter(sysu, 0.1, 0.1)
    with pytest.raises(secest.InputError, match=r"u has 3 entries; expected n_inputs=2"):
        kfu.step(np.ones(5), np.ones(3))
    with pytest.raises(secest.InputError, match=r"Us has 5 rows; expected N=3 or N-1=2"):
        kfu.filter(np.ones((3, 5)), np.ones((5, 2)))
    with pytest.raises(secest.InputError, match=r"Us has 5 rows; expected N=3 or N-1=2"):
        SecureKalmanFilter(sysu, 0.1, 0.1, 8).filter(np.ones((3, 5)), np.ones((5, 2)))
    with pytest.raises(secest.InputError, match="gate must be a positive finite number; got 0"):
        GatedKalmanFilter(sys, 0.1, 0.1, gate=0)
    with pytest.raises(secest.InputError, match="correction must be one of"):
        SecureKalmanFilter(sys, 0.1, 0.1, 8, correction="subtract")
    with pytest.raises(secest.InputError, match="attack_tol must be >= 0"):
        SecureKalmanFilter(sys, 0.1, 0.1, 8, attack_tol=-1.0)
    with pytest.raises(secest.InputError, match=r"attack_tol has 2 entries; expected n_sensors=5"):
        SecureKalmanFilter(sys, 0.1, 0.1, 8, attack_tol=[1.0, 2.0])
    with pytest.raises(secest.InputError, match="attack_tol must be a number or a numeric array"):
        SecureKalmanFilter(sys, 0.1, 0.1, 8, attack_tol="x")
    one = sys.with_sensors([0])
    with pytest.raises(secest.InputError, match=r"horizon=1 gives rank\(Phi\)=1; expected n_st"):
        SecureKalmanFilter(one, 0.1, 0.1, 1)
    with pytest.raises(secest.InputError, match="method must be one of"):
        SecureKalmanFilter(sys, 0.1, 0.1, 8, method="magic")


def test_steady_state_without_stabilising_solution_raises():
    # the unstable mode 2.0 is not seen by C: not detectable
    sys = secest.LTISystem(np.diag([2.0, 0.5]), [[0.0, 1.0]])
    with pytest.raises(
        secest.InputError,
        match=r"^the filter's Riccati equation has no stabilising solution \(.*\); expected "
        r"\(A, C\) detectable and no unreachable mode of \(A, Q\) on the unit circle$",
    ):
        KalmanFilter(sys, 0.1, 0.1).steady_state()


def test_as_covariance_forms():
    np.testing.assert_array_equal(as_covariance("Q", 2.0, 2, definite=True), 2 * np.eye(2))
    np.testing.assert_array_equal(as_covariance("Q", [1.0, 3.0], 2, definite=True), np.diag([1, 3]))
    with pytest.raises(secest.InputError, match="Q must be a 2-D array"):
        as_covariance("Q", np.ones((2, 2, 2)), 2, definite=False)


def test_state_is_not_exposed_for_mutation_and_window_copies_its_input():
    sys = random_system(19)
    kf = KalmanFilter(sys, 0.1, 0.1)
    kf.x[0] = 100.0  # a copy: the filter is unaffected
    assert kf.x[0] == 0.0
    T = 6
    _, Y = outputs(sys, [1.0, 2.0, 3.0], 2 * T)
    Y = ramp(2 * T, 5, 0, 5.0).apply(Y)
    ref = SecureKalmanFilter(sys, 0.1, 0.01, T).filter(Y)
    skf = SecureKalmanFilter(sys, 0.1, 0.01, T)
    buf = np.empty(5)
    xs = []
    for row in Y:
        buf[:] = row  # one buffer reused for every step
        xs.append(skf.step(buf).x)
    np.testing.assert_array_equal(np.array(xs), ref.x)


# -- public parts, shared decodes, one tolerance ------------------------------------------------
def test_kalman_filter_without_process_noise_is_batch_least_squares():
    # Q = 0: x(k) = A^k x(0), so the filter's x̂(N−1) is the least-squares fit of every
    # measurement with the prior as N(x0, P0), carried to the end (solved independently here)
    sys = random_system(11, n=3, p=2)
    rng = np.random.default_rng(1)
    N, R, P0, prior = 30, 0.04, 2.0, np.array([0.5, -1.0, 0.2])
    _, Y = outputs(sys, [1.0, 2.0, -1.0], N)
    Y = Y + rng.normal(scale=0.2, size=Y.shape)
    Phi = sys.observability(N)
    # min ‖(Φ x0 − y)/√R‖² + ‖(x0 − prior)/√P0‖²  (stacked, lstsq)
    A_ls = np.vstack([Phi / np.sqrt(R), np.eye(3) / np.sqrt(P0)])
    b_ls = np.concatenate([Y.ravel() / np.sqrt(R), prior / np.sqrt(P0)])
    x0_ls = np.linalg.lstsq(A_ls, b_ls, rcond=None)[0]
    cov0 = np.linalg.inv(A_ls.T @ A_ls)
    AN = np.linalg.matrix_power(sys.A, N - 1)
    trace = KalmanFilter(sys, Q=0.0, R=R, x0=prior, P0=P0).filter(Y)
    np.testing.assert_allclose(trace.x[-1], AN @ x0_ls, rtol=1e-8, atol=1e-10)
    np.testing.assert_allclose(trace.P[-1], AN @ cov0 @ AN.T, rtol=1e-6, atol=1e-12)


def test_predict_and_update_are_the_step_and_drop_is_missing():
    sys = random_system(12, n=3, p=4, m=1)
    rng = np.random.default_rng(2)
    Y, U = rng.normal(size=(6, 4)), rng.normal(size=(6, 1))
    a, b = KalmanFilter(sys, 0.01, 0.1), KalmanFilter(sys, 0.01, 0.1)
    drop = np.array([False, True, False, True])
    for k in range(6):
        ea = a.step(np.where(drop, np.nan, Y[k]), None if k == 0 else U[k - 1])
        if k:
            b.predict(U[k - 1])
        eb = b.update(Y[k], drop=drop)
        np.testing.assert_allclose(eb.x, ea.x, rtol=1e-12)
        np.testing.assert_allclose(eb.P, ea.P, rtol=1e-12)
        assert eb.rejected.tolist() == drop.tolist() and not eb.used[drop].any()
    with pytest.raises(secest.InputError, match=r"drop must be a boolean array of shape "
                                                r"\(n_sensors,\)=\(4,\); got int64 of shape"):
        b.update(Y[0], drop=[0, 1, 0, 1])


def _attacked_stream(sys, N, rng):
    X, Y = outputs(sys, [1.0, -2.0, 0.5], N)
    Y = Y + rng.normal(scale=0.01, size=Y.shape)
    Y[:, 0] += np.linspace(0, 5, N)  # ramp on sensor 0
    Y[np.arange(N), rng.integers(1, sys.n_sensors, N)] += rng.normal(scale=3.0, size=N)
    return X, Y


@pytest.mark.parametrize("correction", CORRECTIONS)
def test_fed_decode_results_give_the_same_filter_as_its_own_decoder(correction):
    sys = random_system(13)
    rng = np.random.default_rng(3)
    _, Y = _attacked_stream(sys, 40, rng)
    own = SecureKalmanFilter(sys, 1e-4, 1e-4, 8, correction=correction, attack_tol=0.05)
    fed = SecureKalmanFilter(sys, 1e-4, 1e-4, 8, correction=correction, attack_tol=0.05,
                             method=None)
    stream = secest.StreamingDecoder(sys, 8, attack_tol=0.05)
    results = [stream.update(y) for y in Y]
    a, b = own.filter(Y), fed.filter(Y, decoded=results)
    np.testing.assert_array_equal(a.x, b.x)
    np.testing.assert_array_equal(a.flagged, b.flagged)
    # one tolerance: the filter's flags are the decoder's newest row of `attacked`
    for k, res in enumerate(results):
        if res is not None:
            assert b.flagged[k].tolist() == res.attacked[-1].tolist()
            np.testing.assert_allclose(
                b.x_secure[k], np.linalg.matrix_power(sys.A, 7) @ res.x0, rtol=1e-10
            )
    assert b.flagged[8:, 0].mean() > 0.9  # the ramp is flagged
    with pytest.raises(secest.InputError, match=r"this filter has no decoder \(method=None\); "
                                                r"pass decoded="):
        fed.step(Y[0])
    with pytest.raises(secest.InputError, match="decoded must be a DecodeResult or None; got int"):
        fed.step(Y[0], decoded=3)
    with pytest.raises(secest.InputError, match=r"decoded has 2 entries; expected one per row "
                                                r"of Ys \(40\)"):
        fed.filter(Y, decoded=results[:2])


def _flagged_run(N):
    """random_system(15) over N steps, T = 8, 1 cm noise (R per sensor 1..3 × σ²): a ramp on
    sensor 0 and a large error on one more sensor per step, every attacked entry flaggable."""
    sys = random_system(15)
    T, sigma = 8, 0.01
    rng = np.random.default_rng(5)
    X, Y = outputs(sys, [1.0, -2.0, 0.5], N)
    Y = Y + rng.normal(scale=sigma, size=Y.shape)
    E = np.zeros_like(Y)
    E[:, 0] = 10.0 + np.arange(N)  # large: every attacked entry is flagged
    E[np.arange(N), 1 + np.arange(N) % 4] += 50.0 * (1 + np.arange(N) % 3)
    R = np.full(5, sigma**2) * np.array([1.0, 2.0, 1.0, 3.0, 1.0])
    return sys, T, N, X, Y + E, E, R


def test_window_start_is_the_least_squares_fit_of_the_clean_rows():
    # the first decoded window restarts the filter at the weighted least-squares fit of the rows
    # not attacked, with covariance (Φ_Sᵀ R⁻¹ Φ_S)⁻¹, carried to the window end (closed form)
    sys, T, N, X, Y, E, R = _flagged_run(12)
    opts = {"decoder_options": {"tol": 0.1}}
    skf = SecureKalmanFilter(sys, 1e-8, R, T, method="l0", attack_tol=0.5, fusion="none", **opts)
    tr = skf.filter(Y)
    k = T - 1
    clean = (E[:T] == 0).ravel()
    W = 1 / np.sqrt(np.tile(R, T))[clean]
    Phi = sys.observability(T)[clean] * W[:, None]
    x0 = np.linalg.lstsq(Phi, Y[:T].ravel()[clean] * W, rcond=None)[0]
    AT = np.linalg.matrix_power(sys.A, T - 1)
    assert tr.flagged[k].tolist() == (E[k] != 0).tolist()
    np.testing.assert_allclose(tr.x[k], AT @ x0, rtol=1e-8, atol=1e-10)
    # the window's model is deterministic: the process noise over its T − 1 steps is added
    Qw = sum(np.linalg.matrix_power(sys.A, i) @ (1e-8 * np.eye(3)) @ np.linalg.matrix_power(
        sys.A, i).T for i in range(T - 1))
    np.testing.assert_allclose(tr.P[k], AT @ np.linalg.inv(Phi.T @ Phi) @ AT.T + Qw, rtol=1e-6)
    # the paper's start (the prior, run through the attacked first window) is far off
    prior = SecureKalmanFilter(sys, 1e-8, R, T, method="l0", attack_tol=0.5, start="prior",
                               fusion="none", **opts)
    assert np.abs(prior.filter(Y).x[k] - X[k]).max() > 10 * np.abs(tr.x[k] - X[k]).max()
    with pytest.raises(secest.InputError,
                       match=r"start must be one of \['window', 'consistent', 'prior'\]; got 'x'"):
        SecureKalmanFilter(sys, 0.1, 0.1, 8, start="x")


@pytest.mark.parametrize("restart_after", [10, None])
def test_filter_that_lost_the_clean_data_restarts_from_an_l0_window(restart_after):
    sys = random_system(16)
    T, N, sigma = 8, 40, 0.01
    rng = np.random.default_rng(6)
    X, Y = _attacked_stream(sys, N, rng)
    skf = SecureKalmanFilter(sys, 1e-8, sigma**2, T, method="l0", attack_tol=6 * sigma,
                             restart_after=restart_after, fusion="none",
                             decoder_options={"tol": 4 * sigma})
    for k in range(20):
        skf.step(Y[k])
    assert np.abs(skf.x - X[19]).max() < 0.05
    skf.kf.restart(skf.x + 5.0, 1e-6 * np.eye(3))  # lock lost: confident and 5 off
    for k in range(20, N):
        est = skf.step(Y[k])
    if restart_after is None:  # the gate throws the clean data out from then on
        assert np.abs(est.x - X[-1]).max() > 1.0
    else:
        assert np.abs(est.x - X[-1]).max() < 0.05
    with pytest.raises(secest.InputError, match="restart_after must be"):
        SecureKalmanFilter(sys, 0.1, 0.1, 8, restart_after=0)


@pytest.mark.parametrize("P0", [1.0, 100.0])
def test_fused_estimate_is_the_batch_map_on_every_clean_row(P0):
    # fusion="window" with l0 and Q = 0: at every exact window the estimate is the maximum a
    # posteriori x(k) given the prior and every row so far without its attacked entries (the
    # lagged filter's rows plus the window's), i.e. the batch weighted least squares (closed
    # form here, independent of the filter's recursion)
    sys, T, N, X, Y, E, R = _flagged_run(30)
    skf = SecureKalmanFilter(sys, 0.0, R, T, method="l0", attack_tol=0.5, P0=P0,
                             decoder_options={"tol": 0.1})
    tr = skf.filter(Y)
    assert (tr.flagged[T - 1:] == (E[T - 1:] != 0)).all()
    Phi_all = sys.observability(N)
    for k in (T - 1, T, 2 * T + 3, N - 1):
        clean = (E[: k + 1] == 0).ravel()
        W = 1 / np.sqrt(np.tile(R, k + 1))[clean]
        Phi = Phi_all[: (k + 1) * 5][clean] * W[:, None]
        info = Phi.T @ Phi + np.eye(3) / P0  # prior N(0, P0 I)
        x0 = np.linalg.solve(info, Phi.T @ (Y[: k + 1].ravel()[clean] * W))
        Ak = np.linalg.matrix_power(sys.A, k)
        np.testing.assert_allclose(tr.x[k], Ak @ x0, rtol=1e-7, atol=1e-9)
        np.testing.assert_allclose(tr.P[k], Ak @ np.linalg.solve(info, Ak.T), rtol=1e-6,
                                   atol=1e-14)
        assert np.abs(tr.x[k] - X[k]).max() < 0.05
    # without fusion the filter restarts from the first window only: a different estimate
    plain = SecureKalmanFilter(sys, 0.0, R, T, method="l0", attack_tol=0.5, P0=P0,
                               fusion="none", decoder_options={"tol": 0.1}).filter(Y)
    assert np.abs(plain.x[N - 1] - tr.x[N - 1]).max() > 1e-9
    with pytest.raises(secest.InputError, match=r"fusion must be one of \['window', 'none'\]; "
                                                r"got 'x'"):
        SecureKalmanFilter(sys, 0.1, 0.1, 8, fusion="x")


@pytest.mark.parametrize("consistency", [0.999, None])
def test_window_that_disagrees_with_the_lagged_filter_is_not_fused(monkeypatch, consistency):
    # the lagged filter is made confident and 5 off: the next exact window disagrees with it
    # far beyond the χ² quantile, so it is not fused and the inner filter's own update stands;
    # without the test (None) the fusion follows the wrong lagged filter
    import secest.filters.fusion as fusion_mod

    monkeypatch.setattr(fusion_mod, "FUSION_CONSISTENCY", consistency)
    sys = random_system(16)
    T, N, sigma = 8, 30, 0.01
    rng = np.random.default_rng(6)
    X, Y = _attacked_stream(sys, N, rng)
    skf = SecureKalmanFilter(sys, 1e-8, sigma**2, T, method="l0", attack_tol=6 * sigma,
                             decoder_options={"tol": 4 * sigma})
    for k in range(20):
        est = skf.step(Y[k])
    assert np.abs(est.x - X[19]).max() < 0.05
    skf._fusion._lag.restart(skf._fusion._lag.x + 5.0, 1e-8 * np.eye(3))
    est = skf.step(Y[20])
    if consistency is None:
        assert np.abs(est.x - X[20]).max() > 1.0
    else:
        assert np.abs(est.x - X[20]).max() < 0.05


@pytest.mark.parametrize("exact_first", [False, True])
def test_lagged_filter_does_not_run_away_without_exact_windows(exact_first):
    # unstable A, all-zero measurements, l1 results handed in (as the experiments' "KF+SE
    # (fast)" row runs): no window is exact (or only the first), and the lagged filter used to
    # predict on every step without data until its covariance overflowed (step ~879 here)
    import warnings

    sys = secest.LTISystem(np.diag([1.5, 0.9, 0.5]), random_system(3).C)
    T, N = 4, 1000
    Y = np.zeros((N, 5))
    dec = secest.StreamingDecoder(sys, horizon=T)
    results = [dec.update(y) for y in Y]
    if exact_first:
        l0 = secest.StreamingDecoder(sys, horizon=T, method="l0")
        results[:T] = [l0.update(y) for y in Y[:T]]
        assert results[T - 1].method == "l0" and results[T - 1].success
    skf = SecureKalmanFilter(sys, 0.01, 0.01, T, method=None)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        tr = skf.filter(Y, decoded=results)
    assert np.isfinite(tr.x).all() and np.isfinite(tr.P).all()
    assert skf._fusion._lag_from is None  # stopped T steps after the last exact window
    assert np.abs(skf._fusion._lag.P).max() < 1e3


def test_handed_in_result_of_another_horizon_is_refused():
    sys = random_system(4)
    Y = outputs(sys, [1.0, 0.0, -1.0], 10)[1]
    res = secest.StreamingDecoder(sys, horizon=10)
    for y in Y:
        r = res.update(y)
    for start in ("window", "prior"):
        skf = SecureKalmanFilter(sys, 0.01, 0.01, 8, method=None, start=start)
        with pytest.raises(secest.InputError, match=r"^decoded covers 10 steps; "
                                                    r"expected horizon=8$"):
            skf.step(Y[0], decoded=r)


def test_handed_in_result_with_flags_not_boolean_rows_is_refused():
    """The step acts on ``attacked[-1]`` (the compiled filter step takes it unchecked): a
    handed-in result whose flags are not a boolean (horizon, n_sensors) array is refused, the
    filter unchanged; the same result with boolean flags is taken."""
    import dataclasses

    sys = random_system(4)
    Y = outputs(sys, [1.0, 0.0, -1.0], 8)[1]
    dec = secest.StreamingDecoder(sys, horizon=8)
    for y in Y:
        r = dec.update(y)
    skf = SecureKalmanFilter(sys, 0.01, 0.01, 8, method=None)
    p = sys.n_sensors
    for bad, shown in ((r.attacked.astype(np.int64), f"int64 of shape (8, {p})"),
                       (r.attacked[:, :1].copy(), "bool of shape (8, 1)"),
                       (r.attacked.ravel().copy(), f"bool of shape ({8 * p},)")):
        odd = dataclasses.replace(r, attacked=bad)
        with pytest.raises(secest.InputError, match=re.escape(
                f"decoded.attacked must be a boolean array of shape (8, {p}); got {shown}")):
            skf.step(Y[-1], decoded=odd)
        assert skf.k == 0
    est = skf.step(Y[-1], decoded=r)
    assert est.decoded and est.k == 0


def test_attack_model_bound_judges_the_flags_the_filter_acts_on_with_per_sensor_tolerances():
    # with per-sensor attack_tol the decoder's own flags use its default relative tolerance
    # (noise-level residuals flagged everywhere); the bound q must judge the filter's flags,
    # else no answer is ever within it and a 5 m attack on sensor 2 is never flagged
    from secest import LTISystem, SecureKalmanFilter

    rng = np.random.default_rng(1)
    n, p, T, N = 3, 6, 8, 60
    A, C = np.diag([0.95, 0.8, 0.6]), rng.normal(size=(p, n))
    X = np.zeros((N, n))
    X[0] = [1.0, -1.0, 0.5]
    for k in range(N - 1):
        X[k + 1] = A @ X[k]
    Y = X @ C.T + 0.01 * rng.normal(size=(N, p))
    Y[:, 2] += 5.0  # 80× every tolerance below
    Q, R = 1e-6 * np.eye(n), 1e-4 * np.eye(p)
    tol = [0.06, 0.061, 0.062, 0.063, 0.064, 0.065]
    tr = SecureKalmanFilter(LTISystem(A, C), Q, R, T, method="fast", attack_tol=tol,
                            q=1).filter(Y)
    assert tr.flagged[T:, 2].all()
    assert not np.delete(tr.flagged[T:], 2, axis=1).any()


@pytest.mark.parametrize("correction", ["drop-flagged", "subtract-all"])
def test_the_secure_filter_is_the_public_predict_and_update_of_a_kalman_filter(correction):
    """Built from public parts: with no gate, start or fusion of its own, each step of
    SecureKalmanFilter is KalmanFilter.predict(u) then .update(y, drop=flagged) (or the update
    of y − ê(k)), with the flags and ê(k) of its decoder's window, a StreamingDecoder's."""
    sys = random_system(17, m=1)
    rng = np.random.default_rng(5)
    N, T = 30, 8
    U = rng.normal(size=(N, 1))
    X, Yc = outputs(sys, rng.normal(size=3), N, U=U)
    Y = Yc + 0.01 * rng.normal(size=Yc.shape)
    Y[:, 0] += np.linspace(0, 5, N)  # a ramp on sensor 0
    skf = SecureKalmanFilter(sys, 1e-4, 1e-4, T, correction=correction, attack_tol=0.05,
                             gate=None, start="prior", fusion="none")
    kf = KalmanFilter(sys, 1e-4, 1e-4)
    stream = secest.StreamingDecoder(sys, T, attack_tol=0.05)
    flagged = 0
    for k in range(N):
        u = None if k == 0 else U[k - 1]
        est = skf.step(Y[k], u)
        res = stream.update(Y[k], u_prev=u)
        if k:
            kf.predict(u)
        if res is None or not res.success:
            want = kf.update(Y[k])
        elif correction == "drop-flagged":
            want = kf.update(Y[k], drop=res.attacked[-1])
        else:
            want = kf.update(Y[k] - res.last_attack)
        np.testing.assert_allclose(est.x, want.x, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(est.P, want.P, rtol=1e-12, atol=1e-14)
        if res is not None and res.success:  # one tolerance: the filter's flags, the decoder's
            np.testing.assert_array_equal(est.flagged, res.attacked[-1])
        flagged += int(est.flagged[0])
    assert flagged >= N - T - 2  # the ramp is flagged: the decoder's answers were acted on


@pytest.mark.parametrize("correction", ["drop-flagged", "subtract-all"])
def test_a_steps_decoder_fields_are_the_windows_result_read_in_any_order(correction):
    """Each step's ``attack_estimate``, ``flagged``, ``decoded``, ``decode_status`` and
    ``x_secure`` (made from the window's result when read) against an independent stream's
    result of the same window, the fields read in a random order: zeros / none / False / None
    before the window fills, ``ê(k)``, the newest flags and ``x_end`` after, and a window with
    no answer (every entry missing: unobservable) reported as such."""
    sys = random_system(16)
    T = secest.analyze(sys, q=1).horizon
    rng = np.random.default_rng(3)
    x, Y = rng.normal(size=sys.n_states), []
    for k in range(T + 30):
        y = sys.C @ x + 1e-3 * rng.normal(size=5)
        y[k % 5] += 5.0
        Y.append(y)
        x = sys.A @ x
    Y[T + 5 :] = [np.full(5, np.nan)] * T + Y[T + 5 + T :]  # a whole window missing
    tol = 0.05
    skf = SecureKalmanFilter(sys, Q=1e-6, R=1e-6, horizon=T, attack_tol=tol,
                             correction=correction)
    ref = secest.StreamingDecoder(sys, T, attack_tol=tol)
    order = np.random.default_rng(4)
    names = ["attack_estimate", "flagged", "decoded", "decode_status", "x_secure"]
    failed = 0
    for y in Y:
        est, res = skf.step(y), ref.update(y)
        got = {name: getattr(est, name) for name in order.permutation(names)}
        if res is None:
            assert not got["decoded"] and got["decode_status"] is None
            assert got["x_secure"] is None and not got["flagged"].any()
            assert not got["attack_estimate"].any()
            continue
        assert got["decoded"] and got["decode_status"] == str(res.status)
        assert type(got["decode_status"]) is str
        if res.success:
            np.testing.assert_allclose(got["attack_estimate"], res.attack[-1], atol=1e-8)
            np.testing.assert_allclose(got["x_secure"], res.x_end, rtol=1e-8, atol=1e-8)
            np.testing.assert_array_equal(got["flagged"], np.abs(res.attack[-1]) > tol)
        else:
            failed += 1
            assert got["x_secure"] is None and not got["flagged"].any()
            assert not got["attack_estimate"].any()
        for value in got.values():
            if isinstance(value, np.ndarray):
                assert not value.flags.writeable
    assert failed >= 1
