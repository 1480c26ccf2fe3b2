"""Tests of secest.simulate: receiver-side (MITM) and closed-loop tracking (GPS) simulation."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.linalg import solve_discrete_are

import secest
from secest.attacks import bias, gaussian_noise, ramp, replay
from secest.filters import Estimate, KalmanFilter, SecureKalmanFilter
from secest.models import quadrotor
from secest.simulate import Trajectory, simulate_receiver, simulate_tracking


def random_system(seed: int, n: int = 3, p: int = 5, m: int = 0, lam=(0.7, 0.85, 0.97)):
    rng = np.random.default_rng(seed)
    V = rng.normal(size=(n, n))
    A = V @ np.diag(lam[:n]) @ np.linalg.solve(V, np.eye(n))
    return secest.LTISystem(A, rng.normal(size=(p, n)), B=rng.normal(size=(n, m)) if m else None)


def lqr_gain(A, B, Q, R):
    """``G = −K`` with ``K`` the discrete LQR gain (so ``A + B G`` is stable)."""
    P = solve_discrete_are(A, B, Q, R)
    return -np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A)


QUAD_Q = np.diag([20.0, 1, 0.01, 0.01, 20, 1, 0.01, 0.01, 20, 1])
QUAD_R = 8 * np.diag([1.0, 1, 0.1])
POSITIONS = np.eye(10)[[0, 4, 8]]


def quad_loop():
    """The quadrotor's (A0, B, G, g, hover thrust, limits): secest.models' plant, this file's
    LQR gain ``G``."""
    q = quadrotor()
    G = lqr_gain(q.A0, q.B, QUAD_Q, QUAD_R)
    return q.A0, q.B, G, q.g, q.hover_thrust, q.u_min, q.u_max


def x_step(N, metres):
    """The reference of ``N`` steps holding ``p_x = metres``, every other state at 0."""
    xr = np.zeros((N, 10))
    xr[:, 0] = metres
    return xr


# -- receiver side -------------------------------------------------------------------------------
def test_receiver_shapes_and_noise_free_states():
    sys = random_system(0)
    x0 = np.array([1.0, -1.0, 2.0])
    attack = ramp(30, 5, 0, 0.5)
    run = simulate_receiver(
        sys, x0, 30, attack=attack,
        estimators={
            "kf": KalmanFilter(sys, 0.01, 0.01),
            "kf+se": SecureKalmanFilter(sys, 0.01, 0.01, 8),
        },
    )
    assert isinstance(run, Trajectory) and len(run) == 30
    expect = np.array([np.linalg.matrix_power(sys.A, k) @ x0 for k in range(30)])
    np.testing.assert_allclose(run.states, expect, atol=1e-12)
    np.testing.assert_allclose(run.clean, expect @ sys.C.T, atol=1e-12)
    np.testing.assert_array_equal(run.attack, attack.values)
    np.testing.assert_array_equal(run.attack_mask, attack.mask)
    np.testing.assert_allclose(run.measurements, run.clean + attack.values)
    assert run.inputs is None and run.reference is None and run.saturated is None
    assert set(run.estimates) == {"kf", "kf+se"}
    assert run.estimates["kf"].x.shape == (30, 3)
    assert run.estimates["kf+se"].flagged.shape == (30, 5)
    assert run.estimates["kf+se"].flagged[7:, 0].all()
    with pytest.raises(TypeError):
        run.estimates["new"] = None  # type: ignore[index]
    with pytest.raises(secest.InputError, match="estimate needs exactly one estimator"):
        run.estimate  # noqa: B018


def test_receiver_seeding_and_independent_noise_streams():
    sys = random_system(1)
    kw = dict(process_cov=0.01, meas_cov=np.diag([0.1, 0.2, 0.3, 0.4, 0.5]))
    a = simulate_receiver(sys, np.ones(3), 50, rng=3, **kw)
    b = simulate_receiver(sys, np.ones(3), 50, rng=np.random.default_rng(3), **kw)
    c = simulate_receiver(sys, np.ones(3), 50, rng=4, **kw)
    np.testing.assert_array_equal(a.states, b.states)
    np.testing.assert_array_equal(a.measurements, b.measurements)
    assert not np.array_equal(a.measurements, c.measurements)
    # measurement noise does not depend on whether there is process noise
    d = simulate_receiver(sys, np.ones(3), 50, rng=3, meas_cov=kw["meas_cov"])
    np.testing.assert_array_equal(a.measurement_noise, d.measurement_noise)
    assert not d.process_noise.any()
    # the noise has the requested variances: 20 000 samples give a relative standard error of
    # sqrt(2/20 000) = 1% on each, so rtol=0.05 is a 5-sigma band
    long = simulate_receiver(sys, np.ones(3), 20_000, rng=3, meas_cov=kw["meas_cov"])
    variances = np.var(long.measurement_noise, axis=0)
    np.testing.assert_allclose(variances, [0.1, 0.2, 0.3, 0.4, 0.5], rtol=0.05)


def test_receiver_with_inputs_and_replay():
    sys = random_system(2, m=2)
    rng = np.random.default_rng(2)
    U = rng.normal(size=(20, 2))
    recorded = rng.normal(size=(20, 5))
    attack = replay(recorded, [1, 2], start=5)
    run = simulate_receiver(sys, np.zeros(3), 20, inputs=U, attack=attack)
    x = np.zeros(3)
    for k in range(20):
        np.testing.assert_allclose(run.states[k], x, atol=1e-12)
        x = sys.A @ x + sys.B @ U[k]
    np.testing.assert_array_equal(run.measurements[5:, 1:3], recorded[5:, 1:3])
    np.testing.assert_allclose(run.attack[5:, 1:3], recorded[5:, 1:3] - run.clean[5:, 1:3])
    np.testing.assert_array_equal(run.inputs, U)


def test_receiver_kf_se_beats_kf_under_the_mitm_attack():
    sys = random_system(3)
    T = secest.analyze(sys, q=1).horizon
    N, sigma = 120, 0.02
    attack = ramp(N, 5, 0, 0.5, start=T) + gaussian_noise(N, 5, [1, 2, 3, 4], 1.0, start=T, rng=1)
    kf, skf = KalmanFilter(sys, 1e-4, sigma**2), SecureKalmanFilter(sys, 1e-4, sigma**2, T)
    run = simulate_receiver(
        sys, [3.0, -2.0, 1.0], N, estimators={"kf": kf, "kf+se": skf},
        process_cov=1e-4, meas_cov=sigma**2, attack=attack, rng=5,
    )
    err = {k: np.sqrt(np.mean((v.x[T:] - run.states[T:]) ** 2)) for k, v in run.estimates.items()}
    assert err["kf"] > 10 * err["kf+se"]


# -- closed-loop tracking ------------------------------------------------------------------------
def test_tracking_hover_holds_with_gravity_feedforward():
    A0, B, G, g, hover, lo, hi = quad_loop()
    xr = np.zeros(10)
    xr[[0, 4, 8]] = [1.0, 2.0, -3.0]
    N = 40
    kf = KalmanFilter(secest.LTISystem(A0, POSITIONS, B=B), 1e-6, 1e-4, x0=xr, P0=1e-6)
    ref = np.tile(xr, (N, 1))
    run = simulate_tracking(A0, B, POSITIONS, G, kf, ref, xr, g=g, u_min=lo, u_max=hi)
    np.testing.assert_allclose(run.states, np.tile(xr, (N, 1)), atol=1e-9)
    np.testing.assert_allclose(run.inputs, np.tile([0, 0, hover], (N, 1)), atol=1e-9)
    assert hover == pytest.approx(14.01, abs=0.01)
    assert run.inputs.shape == (N, 3) and run.saturated.shape == (N, 3) and not run.saturated.any()
    assert run.estimate.x.shape == (N, 10) and set(run.estimates) == {"estimate"}


def test_tracking_saturates_and_filter_sees_the_applied_input():
    """A 20 m step saturates the angle command; the open-loop filter fed the clipped input
    (``filter_input="control"``) still tracks the state exactly."""
    A0, B, G, g, hover, lo, hi = quad_loop()
    N = 120
    xr = x_step(N, 20.0)
    x0 = np.zeros(10)
    kf = KalmanFilter(secest.LTISystem(A0, POSITIONS, B=B), 1e-6, 1e-4, x0=x0, P0=1e-6)
    run = simulate_tracking(A0, B, POSITIONS, G, kf, xr, x0, g=g, u_min=lo, u_max=hi)
    assert run.saturated[:5, 0].all()
    assert np.all(run.inputs >= lo - 1e-12) and np.all(run.inputs <= hi + 1e-12)
    np.testing.assert_allclose(run.inputs[run.saturated[:, 0], 0], hi[0])
    np.testing.assert_allclose(run.estimate.x, run.states, atol=1e-8)
    free = simulate_tracking(A0, B, POSITIONS, G, kf, xr, x0, g=g)
    assert np.abs(free.inputs[:, 0]).max() > hi[0] and not free.saturated.any()
    assert not np.allclose(free.states, run.states)


def test_tracking_reference_mode_matches_the_closed_loop_model():
    A0, B, G, g, hover, lo, hi = quad_loop()
    N = 60
    xr = np.zeros((N, 10))
    xr[:, [0, 4, 8]] = [0.5, -0.5, -1.0]
    model = secest.LTISystem(A0 + B @ G, POSITIONS, B=B)
    kf = KalmanFilter(model, 1e-6, 1e-4, x0=np.zeros(10), P0=1e-6)
    run = simulate_tracking(
        A0, B, POSITIONS, G, kf, xr, np.zeros(10), g=g, filter_input="reference"
    )
    np.testing.assert_allclose(run.estimate.x, run.states, atol=1e-8)
    # the wrong input convention is visibly wrong (so the test above means something)
    bad = simulate_tracking(A0, B, POSITIONS, G, kf, xr, np.zeros(10), g=g, filter_input="none")
    assert np.abs(bad.estimate.x - bad.states).max() > 1e-3


def test_a_biased_estimate_bends_the_real_path():
    A0, B, G, g, hover, lo, hi = quad_loop()
    N = 400
    xr = np.zeros((N, 10))
    kf = KalmanFilter(secest.LTISystem(A0, POSITIONS, B=B), 1e-6, 1e-2, P0=1e-2)
    spoof = bias(N, 3, 0, 2.0)  # GPS says 2 m further along x than the truth
    run = simulate_tracking(A0, B, POSITIONS, G, kf, xr, np.zeros(10), g=g, u_min=lo, u_max=hi,
                            attack=spoof, meas_cov=1e-4, rng=0)
    assert run.states[-1, 0] == pytest.approx(-2.0, abs=0.1)  # flown to where the lie is at 0
    assert abs(run.states[-1, 4]) < 0.05 and abs(run.states[-1, 8]) < 0.05


def test_tracking_kf_se_keeps_the_path_that_kf_loses():
    """Regulation to 0 with a ramp on one sensor: the KF's estimate, hence the vehicle, is
    dragged away; KF+SE (open-loop model with the applied inputs) stays on the reference."""
    # seed 5: l1 recovers this attack in the window (checked for a constant attack as well;
    # for some random systems it does not even at q = 1, since l1 is weaker than l0)
    sys = random_system(5, m=1, lam=(0.8, 0.95, 1.05))  # one unstable mode: feedback is needed
    A0, B, C = sys.A, sys.B, sys.C
    G = lqr_gain(A0, B, np.eye(3), np.eye(1))
    T = secest.analyze(sys).horizon
    N, sigma = 150, 0.01
    xr = np.zeros((N, 3))
    attack = ramp(N, 5, 2, 0.3, start=T)
    kw = dict(attack=attack, meas_cov=sigma**2, process_cov=1e-6, rng=1)
    kf = simulate_tracking(A0, B, C, G, KalmanFilter(sys, 1e-6, sigma**2), xr, np.zeros(3), **kw)
    skf = simulate_tracking(
        A0, B, C, G, SecureKalmanFilter(sys, 1e-6, sigma**2, T), xr, np.zeros(3), **kw
    )
    # same seed, same noise, whichever estimator ran
    np.testing.assert_array_equal(kf.measurement_noise, skf.measurement_noise)
    np.testing.assert_array_equal(kf.process_noise, skf.process_noise)
    dev = lambda run: np.abs(run.states).max()  # noqa: E731
    assert dev(kf) > 5.0
    assert dev(skf) < 0.05
    assert skf.estimate.flagged[T:, 2].all()
    assert skf.estimate.flagged[T:, [0, 1, 3, 4]].mean() < 0.05


def test_tracking_seeding_is_reproducible():
    sys = random_system(5, m=1)
    G = lqr_gain(sys.A, sys.B, np.eye(3), np.eye(1))
    xr = np.zeros((30, 3))
    kw = dict(meas_cov=0.01, process_cov=0.001)
    def run(seed):
        kf = KalmanFilter(sys, 0.001, 0.01)
        return simulate_tracking(sys.A, sys.B, sys.C, G, kf, xr, np.ones(3), rng=seed, **kw)

    a, b, c = run(7), run(7), run(8)
    np.testing.assert_array_equal(a.states, b.states)
    np.testing.assert_array_equal(a.estimate.x, b.estimate.x)
    assert not np.array_equal(a.states, c.states)


def test_time_varying_feedforward_is_used():
    sys = random_system(6, m=1)
    G = np.zeros((1, 3))
    Uff = np.linspace(0, 1, 10)[:, None]
    run = simulate_tracking(sys.A, sys.B, sys.C, G, KalmanFilter(sys, 0.1, 0.1), np.zeros((10, 3)),
                            np.zeros(3), u_ff=Uff)
    np.testing.assert_allclose(run.inputs, Uff)
    run = simulate_tracking(sys.A, sys.B, sys.C, G, KalmanFilter(sys, 0.1, 0.1), np.zeros((10, 3)),
                            np.zeros(3), u_ff=[0.5], u_min=-0.2, u_max=0.2)
    np.testing.assert_allclose(run.inputs, 0.2)
    assert run.saturated.all()


# -- validation ------------------------------------------------------------------------------------
class NotAFilter:
    def step(self, y, u=None):
        return np.zeros(3)


def test_bad_inputs_raise_clear_errors():
    sys = random_system(7, m=1)
    A, B, C = sys.A, sys.B, sys.C
    G = np.zeros((1, 3))
    kf = KalmanFilter(sys, 0.1, 0.1)
    xr = np.zeros((10, 3))
    x0 = np.zeros(3)
    with pytest.raises(secest.InputError,
                       match="system must be an LTISystem or a python-control StateSpace; got"):
        simulate_receiver(A, x0, 10)
    with pytest.raises(secest.InputError, match=r"n_steps must be in \[1, inf\]; got 0"):
        simulate_receiver(sys, x0, 0)
    with pytest.raises(secest.InputError, match=r"x0 has 2 entries; expected n_states=3"):
        simulate_receiver(sys, [1.0, 2.0], 10)
    with pytest.raises(secest.InputError, match="inputs were given but the system has no input"):
        simulate_receiver(random_system(7), x0, 10, inputs=np.zeros((10, 1)))
    with pytest.raises(secest.InputError, match=r"inputs has 9 rows; expected n_steps=10"):
        simulate_receiver(sys, x0, 10, inputs=np.zeros((9, 1)))
    with pytest.raises(secest.InputError, match=r"attack has shape \(10, 4\); expected \(n_steps"):
        simulate_receiver(sys, x0, 10, attack=ramp(10, 4, 0, 1.0))
    with pytest.raises(secest.InputError, match="attack must be a secest.attacks.Attack or None"):
        simulate_receiver(sys, x0, 10, attack=np.zeros((10, 5)))
    with pytest.raises(secest.InputError, match="estimator 'x' must have a step"):
        simulate_receiver(sys, x0, 10, estimators={"x": object()})
    with pytest.raises(secest.InputError, match="estimator 'x'.step must return a secest"):
        simulate_receiver(sys, x0, 10, estimators={"x": NotAFilter()})
    with pytest.raises(secest.InputError, match="meas_cov must be positive semi-definite"):
        simulate_receiver(sys, x0, 10, meas_cov=-1.0)
    with pytest.raises(secest.InputError, match="rng must be a numpy Generator"):
        simulate_receiver(sys, x0, 10, rng="x")
    with pytest.raises(secest.InputError, match="A0 must be a non-empty square matrix"):
        simulate_tracking(np.ones((3, 2)), B, C, G, kf, xr, x0)
    with pytest.raises(secest.InputError, match=r"B has 2 rows; expected n_states=3"):
        simulate_tracking(A, np.ones((2, 1)), C, G, kf, xr, x0)
    with pytest.raises(secest.InputError, match=r"G has 2 rows; expected n_inputs=1"):
        simulate_tracking(A, B, C, np.zeros((2, 3)), kf, xr, x0)
    with pytest.raises(secest.InputError, match=r"C has 2 columns; expected n_states=3"):
        simulate_tracking(A, B, np.ones((5, 2)), G, kf, xr, x0)
    with pytest.raises(secest.InputError, match="reference has 0 rows"):
        simulate_tracking(A, B, C, G, kf, np.zeros((0, 3)), x0)
    with pytest.raises(secest.InputError, match="g is not in the range of B"):
        simulate_tracking(A, B, C, G, kf, xr, x0, g=[1.0, 0.0, 0.0])
    with pytest.raises(secest.InputError, match="u_min must not exceed u_max"):
        simulate_tracking(A, B, C, G, kf, xr, x0, u_min=1.0, u_max=0.0)
    with pytest.raises(secest.InputError, match=r"u_max has 2 entries; expected n_inputs=1"):
        simulate_tracking(A, B, C, G, kf, xr, x0, u_max=[1.0, 2.0])
    with pytest.raises(secest.InputError, match=r"u_ff has 9 rows; expected n_steps=10"):
        simulate_tracking(A, B, C, G, kf, xr, x0, u_ff=np.zeros((9, 1)))
    with pytest.raises(secest.InputError, match="filter_input must be one of"):
        simulate_tracking(A, B, C, G, kf, xr, x0, filter_input="plant")
    with pytest.raises(secest.InputError, match="estimator 'estimate' must have a step"):
        simulate_tracking(A, B, C, G, "kf", xr, x0)
    with pytest.raises(secest.InputError, match="must return a secest.filters.Estimate"):
        simulate_tracking(A, B, C, G, NotAFilter(), xr, x0)


def test_custom_estimator_returning_an_estimate_is_accepted():
    sys = random_system(8)

    class Truthful:
        """Reports the clean measurement's least-squares state; no reset method."""

        def __init__(self):
            self.k = 0

        def step(self, y, u=None):
            x = np.linalg.lstsq(sys.C, y, rcond=None)[0]
            z5, f5 = np.zeros(5), np.zeros(5, dtype=bool)
            est = Estimate(self.k, x, np.eye(3), x, np.eye(3), z5, z5, ~f5, f5, f5, z5, f5, y)
            self.k += 1
            return est

    run = simulate_receiver(sys, np.ones(3), 5, estimators={"ls": Truthful()})
    np.testing.assert_allclose(run.estimates["ls"].x, run.states, atol=1e-10)


def test_tracking_leaves_the_callers_reference_writeable():
    # the Trajectory freezes its arrays; it must freeze its own copy, not the caller's
    A0 = np.array([[1.0, 0.1], [0.0, 1.0]])
    B = np.array([[0.0], [0.1]])
    G = np.array([[-1.0, -1.5]])
    kf = KalmanFilter(secest.LTISystem(A0 + B @ G, np.eye(2), B=B), 1e-4, 1e-4)
    xr = np.zeros((5, 2))
    run = simulate_tracking(A0, B, np.eye(2), G, kf, xr, [1.0, 0.0], filter_input="reference")
    assert xr.flags.writeable
    xr[0, 0] = 7.0
    assert run.reference[0, 0] == 0.0 and not run.reference.flags.writeable


def test_tracking_takes_the_plant_as_a_system_as_the_design_functions_do():
    """``simulate_tracking(plant, G=…, …)`` with an LTISystem or a python-control StateSpace
    is the array call ``simulate_tracking(A0, B, C, G, …)``, to the bit."""
    A0, B, G, g, hover, lo, hi = quad_loop()
    N = 30
    xr = x_step(N, 2.0)
    x0 = np.zeros(10)
    plant = secest.LTISystem(A0, POSITIONS, B=B, dt=0.025)

    def run(*args, **kw):
        kf = KalmanFilter(plant, 1e-6, 1e-4, x0=x0, P0=1e-6)
        return simulate_tracking(*args, estimator=kf, reference=xr, x0=x0, g=g, u_min=lo,
                                 u_max=hi, meas_cov=1e-4, rng=3, **kw)

    want = run(A0, B, POSITIONS, G)
    for system in (plant, plant.to_statespace()):
        got = run(system, G=G)
        np.testing.assert_array_equal(got.states, want.states)
        np.testing.assert_array_equal(got.estimate.x, want.estimate.x)
    with pytest.raises(secest.InputError, match=r"^B and C come from the system given as the "
                                                r"first argument; got them again \(pass G, "
                                                r"estimator, reference, x0 by keyword\)$"):
        simulate_tracking(plant, B, POSITIONS, G, KalmanFilter(plant, 1e-6, 1e-4), xr, x0)
    with pytest.raises(secest.InputError, match=r"^G is required; got None$"):
        simulate_tracking(plant, estimator=KalmanFilter(plant, 1e-6, 1e-4), reference=xr, x0=x0)
    with pytest.raises(secest.InputError, match=r"^the system has no input matrix B"):
        simulate_tracking(secest.LTISystem(A0, POSITIONS), G=G, estimator=None, reference=xr,
                          x0=x0)


def test_a_run_leaving_the_float_range_is_an_input_error_at_its_first_step():
    """x0 = 1e308 (C x overflows at once), and an unstable loop run long enough (2^k passes
    1e308 at k = 1024): one InputError naming the step, not an overflow warning and infinities
    in the trajectory."""
    sys = random_system(0)
    with pytest.raises(secest.InputError, match=r"^the simulated state overflows float64 at "
                                                r"step 0 \(max \|x\(0\)\| = 1e\+308\); expected"):
        simulate_receiver(sys, [1e308, 1e308, 1e308], 5)
    A0, B, C = np.array([[2.0]]), np.array([[1.0]]), np.array([[1.0]])
    kf = KalmanFilter(secest.LTISystem(A0, C, B=B), 1e-6, 1e-4)
    with pytest.raises(secest.InputError, match=r"^the simulated state overflows float64 at "
                                                r"step 1024 \(max \|x\(0\)\| = 1\); expected"):
        simulate_tracking(A0, B, C, np.zeros((1, 1)), kf, np.zeros((1100, 1)), [1.0])
    C = 0.5 * np.array([[1.0, 0, 0], [0, 1, 0], [0, 0, 1], [1, 1, 1], [1, -1, 1]])
    unstable = secest.LTISystem(np.diag([2.0, 0.5, 0.5]), C)  # C x stays finite while x does
    with pytest.raises(secest.InputError, match=r"overflows float64 at step 1024 "):
        simulate_receiver(unstable, [1.0, 0.0, 0.0], 1100)
