"""``DecodeResult.x_end``: the decoded x0 carried to the window's newest step, by the decoder.

Expected values come from a loop ``x ← A x + B u`` over the window's steps (no prepared
matrices), from the true trajectory where the decode is exact, and from the other decoding paths
(batch, streaming with ``u`` or ``u_prev``, ``decode_many``, the compiled step), which must agree.
"""

import importlib.util

import numpy as np
import pytest

from secest import DecodeStatus, LTISystem, SecureDecoder, SecureKalmanFilter, StreamingDecoder
from secest.filters.fusion import WindowFit

from .helpers import random_system

HAVE_NUMBA = importlib.util.find_spec("numba") is not None


def _walk(system, x0, U, steps):
    """x(steps) from x0 by stepping the model, u(j) = U[j] (zero without inputs)."""
    x = np.array(x0, dtype=float)
    for j in range(steps):
        x = system.A @ x
        if U is not None:
            x = x + system.B @ U[j]
    return x


def _trajectory(rng, system, steps, q, U=None, missing=0.0):
    """True states and measurements (q sensors attacked per step, entries missing at random)."""
    n, p = system.n_states, system.n_sensors
    X = np.empty((steps, n))
    Y = np.empty((steps, p))
    x = rng.normal(size=n)
    for k in range(steps):
        X[k] = x
        Y[k] = system.C @ x
        idx = rng.choice(p, size=q, replace=False)
        Y[k, idx] += rng.normal(size=q) * 50.0 * (1 + np.abs(Y[k]).max())
        x = system.A @ x + (system.B @ U[k] if U is not None else 0.0)
    Y[rng.random(Y.shape) < missing] = np.nan
    return X, Y


@pytest.mark.parametrize("n,p,m,seed", [(3, 5, 0, 0), (4, 6, 2, 1), (6, 7, 3, 2), (5, 5, 1, 3)])
def test_every_path_carries_x0_to_the_window_end(n, p, m, seed):
    rng = np.random.default_rng(seed)
    system = random_system(rng, n=n, p=p, m=m)
    T, steps = 2 * n + 2, 3 * n + 8
    U = rng.normal(size=(steps, m)) if m else None
    X, Y = _trajectory(rng, system, steps, q=1, U=U, missing=0.04)
    dec = SecureDecoder(system, T, method="lad")
    by_u, by_u_prev = StreamingDecoder(system, T), StreamingDecoder(system, T)
    windows, inputs, singles, exact = [], [], [], 0
    for k in range(steps):
        u = None if U is None else U[k]
        a = by_u.update(Y[k], u)
        b = by_u_prev.update(Y[k], u_prev=None if U is None or k == 0 else U[k - 1])
        if k < T - 1:
            continue
        s = k - T + 1
        Uw = None if U is None else U[s : k + 1]
        one = dec.decode(Y[s : k + 1], Uw)
        windows.append(Y[s : k + 1])
        inputs.append(Uw)
        singles.append(one)
        for res in (one, a, b):
            assert res.x_end.shape == (n,) and not res.x_end.flags.writeable
            if not res.success:
                assert np.isnan(res.x_end).all()
                continue
            scale = 1 + np.abs(res.x0).max()
            np.testing.assert_allclose(res.x_end, _walk(system, res.x0, Uw, T - 1),
                                       rtol=1e-10, atol=1e-10 * scale)
            # where the decode found the true x(s) (l1 need not, even inside the bound),
            # x_end is the true x(k) of the trajectory
            if np.allclose(res.x0, X[s], rtol=1e-8, atol=1e-8):
                np.testing.assert_allclose(res.x_end, X[k], rtol=1e-6, atol=1e-6)
                exact += 1
        np.testing.assert_allclose(a.x_end, b.x_end, rtol=1e-9, atol=1e-9)
    assert exact >= len(windows)  # most windows are decoded exactly (three paths each)
    many = dec.decode_many(np.array(windows), None if U is None else np.array(inputs))
    assert many.x_end.shape == (len(windows), n) and not many.x_end.flags.writeable
    for i, one in enumerate(singles):
        np.testing.assert_allclose(many.x_end[i], one.x_end, rtol=1e-9, atol=1e-9)


@pytest.mark.skipif(not HAVE_NUMBA, reason="numba not installed")
def test_the_compiled_step_fills_x_end_too():
    rng = np.random.default_rng(7)
    system = random_system(rng, n=5, p=6)
    T, steps = 12, 40
    X, Y = _trajectory(rng, system, steps, q=1)
    stream = StreamingDecoder(system, T, engine="numba")
    for k in range(steps):
        res = stream.update(Y[k])
        if res is not None:
            np.testing.assert_allclose(res.x_end, _walk(system, res.x0, None, T - 1),
                                       rtol=1e-10, atol=1e-10)
            np.testing.assert_allclose(res.x_end, X[k], rtol=1e-6, atol=1e-6)


def test_an_unobservable_window_has_no_end_state_and_an_overflow_no_warning():
    rng = np.random.default_rng(3)
    system = random_system(rng, n=3, p=5)
    res = StreamingDecoder(system, 4)
    for _ in range(4):
        out = res.update(np.full(5, np.nan))
    assert out.status == DecodeStatus.UNOBSERVABLE and np.isnan(out.x_end).all()
    # an unstable model seen by small sensors: x0 and every y finite, x(T−1) beyond the float
    # range: inf, not a warning (pytest turns any warning into an error)
    fast = LTISystem(np.diag([4.0, 3.0]), 1e-6 * rng.normal(size=(5, 2)))
    dec = SecureDecoder(fast, 6)
    x0 = np.array([1e300, -1e300]) / 4.0**5
    Y = (dec.phi @ x0).reshape(6, 5)  # near 1e294 at the end
    out = dec.decode(Y)
    assert out.success and np.isfinite(out.x0).all()
    np.testing.assert_allclose(out.x_end, _walk(fast, out.x0, None, 5), rtol=1e-9)
    big = dec.decode(Y * 1e10)  # x(T−1) near 1e310
    assert big.success and np.isfinite(big.x0).all() and np.isinf(big.x_end[0])


def test_the_filter_reads_x_end_and_carries_its_refit_by_the_same_map():
    """x_secure is the decoder's x_end, and the start from the window is the window fit's x0
    stepped through the model with the window's inputs (brute force, not A^(T−1))."""
    rng = np.random.default_rng(11)
    system = random_system(rng, n=4, p=6, m=2)
    T, steps = 10, 25
    U = rng.normal(size=(steps, 2))
    _, Y = _trajectory(rng, system, steps, q=1, U=U)
    Y = Y + 1e-3 * rng.normal(size=Y.shape)
    Q, R = 1e-6 * np.eye(4), 1e-6 * np.eye(6)
    kf = SecureKalmanFilter(system, Q, R, T, method="lad", attack_tol=0.05)
    ref = StreamingDecoder(system, T, method="lad", attack_tol=0.05)
    fit = WindowFit(system, Q, R, T)
    for k in range(steps):
        res = ref.update(Y[k], u_prev=U[k - 1] if k else None)
        est = kf.step(Y[k], U[k - 1] if k else None)
        if res is None:
            assert est.x_secure is None
            continue
        np.testing.assert_array_equal(est.x_secure, res.x_end)
        if k == T - 1:  # the first window: the filter restarts from its fit
            x0, _ = fit.fit(res)
            np.testing.assert_allclose(est.x, _walk(system, x0, U[: T - 1], T - 1),
                                       rtol=1e-9, atol=1e-9)
