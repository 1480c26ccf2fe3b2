"""SecureKalmanFilter's corrections and flags on noise-free data with a known attack.

Noise-free, the l0 window decoder recovers the attack exactly, so each correction has a closed
reference computed with the plain :class:`KalmanFilter` (itself checked against the Gaussian
conditional in test_kalman_gaussian_conditioning.py): ``subtract-all`` and ``subtract-flagged``
filter ``y − ê = y − e``, the clean outputs; ``drop-flagged`` filters ``y`` with the attacked
entries missing. The attack starts once the first window is full, so every attacked step is
decoded. Paper's Algorithm 1 settings: prior start, no gate, no fusion.
"""

import re

import numpy as np
import pytest

import secest
from secest.attacks import ramp
from secest.filters import KalmanFilter, SecureKalmanFilter

from .test_filters import outputs, random_system

Q, R, P0 = 0.01, 0.01, 4.0


def _setting():
    system = random_system(10)
    T = secest.analyze(system, q=1).horizon
    N = 3 * T
    _, Y = outputs(system, [2.0, -1.0, 0.5], N)
    attack = ramp(N, system.n_sensors, 1, 3.0, start=T)
    return system, T, Y, attack


def _secure(system, T, correction):
    return SecureKalmanFilter(system, Q=Q, R=R, P0=P0, horizon=T, correction=correction,
                              start="prior", gate=None, fusion="none", restart_after=None)


@pytest.mark.parametrize("correction", ["subtract-all", "subtract-flagged"])
def test_subtracting_the_decoded_attack_filters_the_clean_outputs(correction):
    system, T, Y, attack = _setting()
    tr = _secure(system, T, correction).filter(attack.apply(Y))
    clean = KalmanFilter(system, Q=Q, R=R, P0=P0).filter(Y)
    np.testing.assert_array_equal(tr.flagged, attack.mask)
    np.testing.assert_allclose(tr.attack_estimate[T:], attack.values[T:], atol=1e-8)
    np.testing.assert_allclose(tr.x, clean.x, rtol=1e-8, atol=1e-8)
    np.testing.assert_allclose(tr.P, clean.P, rtol=1e-8, atol=1e-12)


def test_dropping_the_flagged_entries_filters_the_rest():
    system, T, Y, attack = _setting()
    Ya = attack.apply(Y)
    tr = _secure(system, T, "drop-flagged").filter(Ya)
    reference = KalmanFilter(system, Q=Q, R=R, P0=P0).filter(np.where(attack.mask, np.nan, Ya))
    np.testing.assert_array_equal(tr.flagged, attack.mask)
    np.testing.assert_array_equal(tr.used, ~attack.mask)
    np.testing.assert_allclose(tr.x, reference.x, rtol=1e-8, atol=1e-8)
    np.testing.assert_allclose(tr.P, reference.P, rtol=1e-8, atol=1e-12)


def _raises(message, **kwargs):
    system = random_system(10)
    with pytest.raises(secest.InputError, match=f"^{re.escape(message)}$"):
        SecureKalmanFilter(system, Q=Q, R=R, **kwargs)


def test_bad_settings_are_named():
    _raises("horizon must be in [1, inf]; got 0", horizon=0)
    _raises("horizon must be in [1, inf]; got 0", horizon=0, method=None)  # no decoder to say it
    _raises("decoder_options were given with method=None (no decoder)", horizon=8, method=None,
            decoder_options={"tol": 1.0})
    _raises("attack_tol contains 1 non-finite entries; expected finite values", horizon=8,
            attack_tol=np.inf)
    _raises("attack_tol must be >= 0; got -1.0", horizon=8, attack_tol=-1.0)


def test_the_edges_of_each_setting_s_range_are_accepted():
    """horizon 1 (no decoder), restart_after 1, persistence 1, attack_tol 0 are all valid."""
    system = random_system(10)
    assert SecureKalmanFilter(system, Q=Q, R=R, horizon=1, method=None).horizon == 1
    for kwargs in ({"restart_after": 1}, {"persistence": 1.0}, {"attack_tol": 0.0}):
        SecureKalmanFilter(system, Q=Q, R=R, horizon=8, **kwargs)


@pytest.mark.parametrize("gate", [None, 2.5])
def test_the_inner_filter_starts_from_the_given_x0_and_uses_the_given_gate(gate):
    """Prior start: before the first window the secure filter is the Kalman filter from x0."""
    system, T, Y, _ = _setting()
    x0 = np.array([1.0, -2.0, 0.5])
    skf = SecureKalmanFilter(system, Q=Q, R=R, P0=P0, x0=x0, horizon=T, start="prior",
                             gate=gate, fusion="none")
    if gate is not None:
        assert skf.kf.gate == gate
    tr = skf.filter(Y[: T - 1])
    reference = KalmanFilter(system, Q=Q, R=R, P0=P0, x0=x0).filter(Y[: T - 1])
    np.testing.assert_allclose(tr.x, reference.x, rtol=1e-12, atol=1e-12)


def test_after_restart_after_gated_steps_the_filter_restarts_from_the_next_exact_window():
    """An unmodelled jump of the state at step k0 (Q = 1e-6): from k0 on the gate throws out
    every clean sensor (the decoder flags none), and the windows holding the jump have no l0
    explanation. The class notes: after ``restart_after`` such steps in a row the filter
    restarts from the next window an exact method answers — here every window from k0 + T − 1
    on, so the restart is at step k0 + restart_after − 1, and from there the estimate is the
    window's exact fit (noise-free: the true state)."""
    system = random_system(10)
    T = secest.analyze(system, q=1).horizon
    N, k0, r = 40, 12, T + 3
    X = np.empty((N, 3))
    x = np.array([2.0, -1.0, 0.5])
    for k in range(N):
        if k == k0:
            x = x + np.array([8.0, -6.0, 5.0])
        X[k] = x
        x = system.A @ x
    Y = X @ system.C.T
    tr = SecureKalmanFilter(system, Q=1e-6, R=1e-4, horizon=T, fusion="none", restart_after=r,
                            method="l0").filter(Y)
    err = np.linalg.norm(tr.x - X, axis=1)
    restart = k0 + r - 1
    assert not tr.flagged.any() and tr.rejected[k0:restart + 1].all()
    assert (err[T - 1:k0] < 1e-6).all()  # started from the first window
    assert (err[k0:restart] > 1.0).all()  # lost: the gate keeps out every clean sensor
    assert (err[restart:] < 1e-6).all()  # restarted at exactly the r-th such step


def _without_decoder(m=1):
    system = random_system(10, m=m)
    T = secest.analyze(system, q=1).horizon
    skf = SecureKalmanFilter(system, Q=Q, R=R, P0=P0, horizon=T, method=None, gate=None,
                             fusion="none")
    return system, T, skf


def test_handed_in_results_and_inputs_reach_the_steps():
    """With no decoder and no result handed in, a batch with known inputs is the plain Kalman
    filter's (the inputs must reach the inner filter); a step asks for ``decoded=``."""
    system, T, skf = _without_decoder()
    U = np.random.default_rng(0).normal(size=(3 * T, 1))
    _, Y = outputs(system, [2.0, -1.0, 0.5], 3 * T, U=U)
    tr = skf.filter(Y, U, decoded=[None] * len(Y))
    np.testing.assert_allclose(tr.x, KalmanFilter(system, Q=Q, R=R, P0=P0).filter(Y, U).x,
                               rtol=1e-12, atol=1e-12)
    with pytest.raises(secest.InputError,
                       match=r"^this filter has no decoder \(method=None\); pass decoded=$"):
        skf.step(Y[0])


def test_handed_in_results_are_checked():
    system, T, skf = _without_decoder()
    _, Y = outputs(system, [2.0, -1.0, 0.5], T)
    with pytest.raises(secest.InputError,
                       match=re.escape(f"decoded has 3 entries; expected one per row of Ys ({T})")):
        skf.filter(Y, decoded=[None] * 3)
    with pytest.raises(secest.InputError, match=r"^Ys must be a 2-D array; got shape \(\)$"):
        skf.filter(5.0, decoded=[])
    # a result for a 4-sensor system: right horizon and states, wrong sensors
    other = random_system(10, p=4, m=1)
    res = secest.SecureDecoder(other, T, method="l0").decode(Y[:, :4])
    with pytest.raises(secest.InputError, match=re.escape(
            "decoded has 4 sensors and 3 states; expected n_sensors=5, n_states=3")):
        skf.filter(Y, decoded=[None] * (T - 1) + [res])


def test_per_sensor_tolerances_flag_each_sensor_by_its_own():
    """attack_tol per sensor: sensor 1 (tolerance 5) carries the ramp 3, 6, 9, ...; it is
    flagged from 6 on, by its own tolerance, not by the others' 0.5 (noise-free, ê = e)."""
    system, T, Y, attack = _setting()
    tol = np.array([0.5, 5.0, 0.5, 0.5, 0.5])
    skf = SecureKalmanFilter(system, Q=Q, R=R, P0=P0, horizon=T, correction="drop-flagged",
                             start="prior", gate=None, fusion="none", attack_tol=tol)
    tr = skf.filter(attack.apply(Y))
    np.testing.assert_allclose(tr.attack_estimate[T:], attack.values[T:], atol=1e-8)
    np.testing.assert_array_equal(tr.flagged, np.abs(attack.values) > tol)
    assert tr.flagged[T + 1, 1] and not tr.flagged[T, 1]


def _jumps(system, N, jumps):
    """True states (noise-free) with an unmodelled jump of the state at each step in ``jumps``."""
    X = np.empty((N, system.n_states))
    x = np.array([2.0, -1.0, 0.5])
    for k in range(N):
        if k in jumps:
            x = x + np.array([8.0, -6.0, 5.0])
        X[k] = x
        x = system.A @ x
    return X


def test_the_count_of_lost_steps_starts_at_zero_and_restarts_at_zero():
    """The start from the first window (step T − 1) is followed at once by a jump (k0 = T), and
    the restart after it (k1 = k0 + r − 1) by a second jump (k1 + 1): each count of gated steps
    starts from 0, so the second restart is at k1 + r (a count left at 1 would restart one
    step early; every window from a jump + T − 1 on has an exact answer, and r − 1 ≥ T).
    Each reported (x, P) is the filter's, and the restarted P is the window's: a plain Kalman
    filter from a diffuse prior over the T rows of the window (Q negligible) gives the same."""
    system = random_system(10)
    T = secest.analyze(system, q=1).horizon
    r = T + 3
    k0 = T
    k1 = k0 + r - 1
    k2 = k1 + r
    N = k2 + 4
    X = _jumps(system, N, {k0, k1 + 1})
    Y = X @ system.C.T
    skf = SecureKalmanFilter(system, Q=1e-12, R=1e-4, horizon=T, fusion="none",
                             restart_after=r, method="l0")
    ests = []
    for k in range(N):
        est = skf.step(Y[k])
        np.testing.assert_array_equal(est.x, skf.x)
        np.testing.assert_array_equal(est.P, skf.P)
        ests.append(est)
    err = np.array([np.linalg.norm(e.x - x) for e, x in zip(ests, X, strict=True)])
    assert not any(e.flagged.any() for e in ests)
    assert (err[T - 1:k0] < 1e-6).all()  # started from the first window
    assert (err[k0:k1] > 1.0).all() and (err[k1] < 1e-6)  # lost from k0, restarted at k1
    assert (err[k1 + 1:k2] > 1.0).all() and (err[k2:] < 1e-6).all()  # again: restarted at k2
    for k in (k1, k2):
        diffuse = KalmanFilter(system, Q=1e-12, R=1e-4, P0=1e8).filter(Y[k - T + 1:k + 1])
        np.testing.assert_allclose(ests[k].P, diffuse.P[-1], rtol=1e-4, atol=1e-12)


def test_a_filter_started_from_its_prior_tests_the_first_fused_window():
    """start="prior" has started from the beginning, so the first exact window is tested
    against the lagged filter's prediction (here the prior, x0 = 0 with P0 = 1e-6 · I, far
    from the true state): it is not fused, and the step is the plain Kalman filter on every
    entry but the one the decoder flags at T − 1 (sensor 1 carries 5 from step 0; a fusion
    would have left it out at every step of the window)."""
    system = random_system(10)
    T = secest.analyze(system, q=1).horizon
    _, Y = outputs(system, [2.0, -1.0, 0.5], T)
    Ya = Y.copy()
    Ya[:, 1] += 5.0
    kw = {"Q": 1e-6, "R": 1e-4, "P0": 1e-6}
    tr = SecureKalmanFilter(system, horizon=T, start="prior", fusion="window", gate=None,
                            method="l0", **kw).filter(Ya)
    last_dropped = Ya.copy()
    last_dropped[T - 1, 1] = np.nan
    all_dropped = Ya.copy()
    all_dropped[:, 1] = np.nan
    np.testing.assert_array_equal(tr.flagged[T - 1], [False, True, False, False, False])
    reference = KalmanFilter(system, **kw).filter(last_dropped)
    np.testing.assert_allclose(tr.x, reference.x, rtol=1e-10, atol=1e-12)
    fusion = KalmanFilter(system, **kw).filter(all_dropped)
    assert np.linalg.norm(tr.x[T - 1] - fusion.x[T - 1]) > 0.05


def test_the_first_window_of_an_l1_method_is_a_start():
    """start="window" with an l1 method (not exact, no fusion): the first decoded window
    restarts the filter from its fit, which on noise-free data is the true state (the prior
    x0 = 0 with P0 = 1e-6 · I alone stays far from it)."""
    system = random_system(10)
    T = secest.analyze(system, q=1).horizon
    X, Y = outputs(system, [2.0, -1.0, 0.5], 2 * T)
    tr = SecureKalmanFilter(system, Q=1e-6, R=1e-4, P0=1e-6, horizon=T, method="fast",
                            fusion="none").filter(Y)
    err = np.linalg.norm(tr.x - X, axis=1)
    assert (err[: T - 1] > 1.0).all() and (err[T - 1:] < 1e-6).all()


def test_known_inputs_carry_each_window_to_its_end():
    """Known inputs (u = None on some steps: zero; u at step 0 has no previous step and is
    ignored): on noise-free data under a ramp attack the window's estimate x̂_SE(k) is the true
    x(k) at every decoded step, and so is the filter from its start on."""
    system = random_system(10, m=1)
    T = secest.analyze(system, q=1).horizon + 3  # 7 > Theorem 1's 4: rows 2 … T − 3 matter
    N = 3 * T
    U = np.random.default_rng(1).normal(size=(N, 1))
    U[::4] = 0.0  # given as None
    X, Y = outputs(system, [2.0, -1.0, 0.5], N, U=U)
    attack = ramp(N, system.n_sensors, 1, 3.0, start=T)
    Ya = attack.apply(Y)
    skf = SecureKalmanFilter(system, Q=1e-6, R=1e-4, horizon=T, method="l0", fusion="none")
    ests = [skf.step(Ya[0], [50.0])]
    for k in range(1, N):
        ests.append(skf.step(Ya[k], None if (k - 1) % 4 == 0 else U[k - 1]))
    for k in range(T - 1, N):
        np.testing.assert_allclose(ests[k].x_secure, X[k], atol=1e-8)
        np.testing.assert_allclose(ests[k].x, X[k], atol=1e-8)


def test_the_settings_are_kept_as_given():
    system = random_system(10)
    skf = SecureKalmanFilter(system, Q=Q, R=R, horizon=8, method="l0",
                             correction="subtract-flagged", fusion="none", persistence=0.5)
    assert (skf.method, skf.correction, skf.fusion, skf.persistence) == (
        "l0", "subtract-flagged", "none", 0.5)
    assert repr(skf) == ("SecureKalmanFilter(n_states=3, n_sensors=5, horizon=8, method='l0', "
                         "correction='subtract-flagged', k=0)")


def test_with_fusion_the_count_of_lost_steps_starts_at_zero_after_each_fused_window():
    """fusion="window": every window before the jump (k0 = 12) is fused, and the count of
    gated steps starts from 0 after each. The windows holding the jump have no exact answer,
    and those after it disagree with the lagged filter's prediction (the state jumped), so
    they are not fused: the filter is lost from k0 and restarts from the window's exact fit
    at the r-th gated step, k0 + r − 1 (a count left at 1 by a fusion restarts a step early)."""
    system = random_system(10)
    T = secest.analyze(system, q=1).horizon
    N, k0, r = 30, 12, T + 3
    X = _jumps(system, N, {k0})
    Y = X @ system.C.T
    tr = SecureKalmanFilter(system, Q=1e-12, R=1e-4, horizon=T, restart_after=r,
                            method="l0").filter(Y)
    err = np.linalg.norm(tr.x - X, axis=1)
    restart = k0 + r - 1
    assert not tr.flagged.any() and tr.rejected[k0:restart + 1].all()
    assert (err[k0:restart] > 1.0).all() and err[restart] < 1e-6
