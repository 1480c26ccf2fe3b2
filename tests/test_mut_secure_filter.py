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
