"""``SecureKalmanFilter(fusion="window")`` against the Gaussian conditional of the whole record.

At every exact window ``s … k`` the fused estimate is the conditional mean and covariance of
``x(k)`` given the entries the fusion trusts: rows before ``s`` without every entry an exact
window holding them flagged (the union), rows ``s … k`` without this window's flags. The
reference is the dense solve of ``test_kalman_gaussian_conditioning.Trajectory`` (dense ``Q``,
``R``, ``P0``, inputs): nothing shared with the filter's recursion.
"""

import dataclasses

import numpy as np
import pytest

import secest
from secest import LTISystem, SecureKalmanFilter

from .test_kalman_gaussian_conditioning import N, Trajectory, _model, p

T = 3


def _record(seed=7):
    rng, A, B, C, Q, R, P0, x0, Us = _model(seed)
    x = x0 + np.linalg.cholesky(P0) @ rng.normal(size=x0.size)
    Ys = np.empty((N, p))
    for k in range(N):
        if k:
            x = A @ x + B @ Us[k - 1] + np.linalg.cholesky(Q) @ rng.normal(size=x.size)
        Ys[k] = C @ x + np.linalg.cholesky(R) @ rng.normal(size=p)
    Ys[:, 0] += 50.0  # sensor 0 attacked throughout
    return LTISystem(A, C, B=B), Q, R, P0, x0, Us, Ys


def _flags(k):
    """The exact window ending at k: sensor 0 attacked; windows 4 and 5 also call sensor 2 of
    row 4 attacked, window 6 (which still holds row 4) revises it to clean."""
    F = np.zeros((T, p), dtype=bool)
    F[:, 0] = True
    if k in (4, 5):
        F[4 - (k - T + 1), 2] = True
    return F


def test_fused_estimate_is_the_gaussian_conditional_at_q_nonzero():
    sys, Q, R, P0, x0, Us, Ys = _record()
    ref = Trajectory(sys.A, sys.B, sys.C, Q, R, P0, x0, Us)
    dec = secest.StreamingDecoder(sys, horizon=T)
    # q=2: windows 4 and 5 flag two of the 4 sensors at row 4, more than the default bound
    # (max_correctable(4) = 1), and an answer beyond the bound would not be fused
    skf = SecureKalmanFilter(sys, Q, R, T, method=None, x0=x0, P0=P0, q=2)
    union = np.zeros((N, p), dtype=bool)  # what every exact window so far flagged, per row
    for k in range(N):
        u = Us[k - 1] if k else None
        res = dec.update(Ys[k], u_prev=u)
        if res is not None:  # the decoder's x0 and residual, with the flags of _flags(k)
            assert res.success
            res = dataclasses.replace(res, method="l0", attacked=_flags(k))
            union[k - T + 1:k + 1] |= res.attacked
        est = skf.step(Ys[k], u, decoded=res)
        if res is None:
            continue
        s = k - T + 1
        used = [~union[j] for j in range(s)] + [~f for f in _flags(k)]
        x_ref, P_ref = ref.posterior(k, Ys, used)
        np.testing.assert_allclose(est.x, x_ref, rtol=1e-8, atol=1e-9)
        np.testing.assert_allclose(est.P, P_ref, rtol=1e-8, atol=1e-10)
    assert union[4, 2] and not _flags(6)[4 - 4, 2]


def test_consistent_windows_pass_the_chi2_test_at_its_quantile_with_q_nonzero():
    # no attack, every window's flags right: the prior-vs-window test must reject about
    # 1 − FUSION_CONSISTENCY = 0.1 % of the windows; a test that leaves the process noise
    # inside the window out (the rows as a rigid path of x(s)) rejected several per cent
    from secest.filters.fusion import FUSION_CONSISTENCY

    rng, A, B, C, Q, R, P0, x0, _ = _model(3)
    sys = LTISystem(A * 0.9, C)  # stable: a long record
    n_steps = 600
    x = x0.copy()
    Ys = np.empty((n_steps, p))
    for k in range(n_steps):
        if k:
            x = sys.A @ x + np.linalg.cholesky(Q) @ rng.normal(size=x.size)
        Ys[k] = C @ x + np.linalg.cholesky(R) @ rng.normal(size=p)
    dec = secest.StreamingDecoder(sys, horizon=T)
    skf = SecureKalmanFilter(sys, Q, R, T, method=None, x0=x0, P0=P0)
    fused = []
    fuse = skf._fusion.fuse
    skf._fusion.fuse = lambda res, k, test: fused.append(fuse(res, k, test)) or fused[-1]
    for y in Ys:
        res = dec.update(y)
        if res is not None:
            res = dataclasses.replace(res, method="l0", attacked=np.zeros((T, p), dtype=bool))
        skf.step(y, decoded=res)
    rejected = sum(f is None for f in fused[1:]) / (len(fused) - 1)  # the first is untested
    assert len(fused) == n_steps - T + 1
    assert rejected < 4 * (1 - FUSION_CONSISTENCY)


def test_window_start_with_dense_r_is_the_generalized_least_squares_fit():
    # start="window" at Q = 0 with a dense R: the restart is the GLS fit of x(s) on the first
    # window's clean entries, noise R per step (block diagonal), carried to the window's end
    from .test_filters import random_system

    sys = random_system(15)
    rng = np.random.default_rng(2)
    L = np.tril(rng.normal(size=(5, 5))) * 0.01 + np.eye(5) * 0.01
    R = L @ L.T
    n_steps, x = 8, np.array([1.0, -2.0, 0.5])
    Ys = np.empty((n_steps, 5))
    for k in range(n_steps):
        Ys[k] = sys.C @ x + L @ rng.normal(size=5)
        x = sys.A @ x
    Ys[:, 0] += 20.0
    dec = secest.StreamingDecoder(sys, horizon=n_steps, method="l0", attack_tol=0.2, tol=0.1)
    skf = SecureKalmanFilter(sys, 0.0, R, n_steps, method=None, fusion="none", gate=None,
                             attack_tol=0.2)
    for y in Ys:
        res = dec.update(y)
        est = skf.step(y, decoded=res)
    assert res.success and res.attacked[:, 0].all() and res.attacked.sum() == n_steps
    c = ~res.attacked.ravel()
    Phi = sys.observability(n_steps)[c]
    Sinv = np.linalg.inv(np.kron(np.eye(n_steps), R)[np.ix_(c, c)])
    cov = np.linalg.inv(Phi.T @ Sinv @ Phi)
    x0 = cov @ Phi.T @ Sinv @ Ys.ravel()[c]
    M = np.linalg.matrix_power(sys.A, n_steps - 1)
    np.testing.assert_allclose(est.x, M @ x0, rtol=1e-8, atol=1e-10)
    np.testing.assert_allclose(est.P, M @ cov @ M.T, rtol=1e-7, atol=1e-14)


def _runs_longest(column):
    """The longest run of True in a boolean sequence, counted one entry at a time."""
    best = cur = 0
    for v in column:
        cur = cur + 1 if v else 0
        best = max(best, cur)
    return best


def test_persistent_sensors_are_widened_to_the_whole_window_and_nothing_else():
    from secest.filters.fusion import persistent

    rng = np.random.default_rng(4)
    for _ in range(200):
        T, q = int(rng.integers(1, 12)), int(rng.integers(2, 6))
        a = rng.random((T, 5)) < rng.uniform(0.1, 0.9)
        out = persistent(a, q)
        for i in range(5):
            if _runs_longest(a[:, i]) >= q:
                assert out[:, i].all()
            else:
                np.testing.assert_array_equal(out[:, i], a[:, i])
    a = rng.random((6, 5)) < 0.5
    assert persistent(a, None) is a


def _assert_fusion_matches_dense(T, persistence, flags, widened):
    """Run the default filter fed l0 results flagged by ``flags(k)`` on the seed-11 record and
    check every fused step against the dense Gaussian conditional whose rows leave out
    ``widened(k)`` in the window and the union of the windows' widened flags before it (the
    lagged filter's rows). Returns the number of windows checked."""
    sys, Q, R, P0, x0, Us, Ys = _record(seed=11)
    ref = Trajectory(sys.A, sys.B, sys.C, Q, R, P0, x0, Us)
    dec = secest.StreamingDecoder(sys, horizon=T)
    # q=p: the flags below put up to 3 of the 4 sensors out at a step, beyond the default
    # bound max_correctable(4) = 1, past which an answer would not be fused
    skf = SecureKalmanFilter(sys, Q, R, T, method=None, x0=x0, P0=P0, persistence=persistence,
                             q=p)
    union = np.zeros((N, p), dtype=bool)
    fused = 0
    for k in range(N):
        u = Us[k - 1] if k else None
        res = dec.update(Ys[k], u_prev=u)
        if res is not None:
            res = dataclasses.replace(res, method="l0", attacked=flags(k))
        est = skf.step(Ys[k], u, decoded=res)
        if res is None:
            continue
        s = k - T + 1
        window = widened(k)
        union[s:k + 1] |= window
        used = [~union[j] for j in range(s)] + [~f for f in window]
        x_ref, P_ref = ref.posterior(k, Ys, used)
        np.testing.assert_allclose(est.x, x_ref, rtol=1e-8, atol=1e-9)
        np.testing.assert_allclose(est.P, P_ref, rtol=1e-8, atol=1e-10)
        fused += 1
    return fused


def test_fusion_leaves_a_persistent_sensor_out_of_its_whole_window():
    # T = 4, persistence 0.5: a sensor flagged 2 steps in a row is out at every step of that
    # window; the first window (rows 0-3) flags sensor 1 at rows 0, 1 and 3 (2 looks clean:
    # the crossing of an attacked signal with the fit), sensor 3 at row 2 alone (kept as it
    # is). Reference: the dense Gaussian conditional with those entries out; rows 0-3 reach
    # the lagged filter at steps 4-7 with the union of the exact windows' flags, widened)
    T4 = 4

    def flags(k):
        F = np.zeros((T4, p), dtype=bool)
        F[:, 0] = True
        if k == 3:
            F[[0, 1, 3], 1] = True
            F[2, 3] = True
        return F

    def widened(k):
        window = flags(k)
        if k == 3:
            window[:, 1] = True  # sensor 1 widened; sensor 3's single flag is not
        return window

    _assert_fusion_matches_dense(T4, 0.5, flags, widened)


def test_persistence_must_be_a_fraction():
    sys = secest.LTISystem(np.eye(2) * 0.9, np.eye(2))
    with pytest.raises(secest.InputError, match=r"persistence must be in \(0, 1\] or None; got 2"):
        SecureKalmanFilter(sys, 0.1, 0.1, 2, persistence=2.0)
    with pytest.raises(secest.InputError, match="persistence must be a positive finite number"):
        SecureKalmanFilter(sys, 0.1, 0.1, 2, persistence=0.0)



def _widened_by_hand(a, run_length, q):
    """What :func:`persistent` should widen, one entry at a time: sensors whose longest run
    reaches ``run_length``, longest first (ties: lower index), at most ``q``, each only if the
    steps it would add where ``q`` sensors are already out are fewer than its flagged steps."""
    T, p = a.shape
    runs = [_runs_longest(a[:, i]) for i in range(p)]
    order = sorted((i for i in range(p) if runs[i] >= run_length), key=lambda i: (-runs[i], i))
    out = a.copy()
    chosen = []
    for i in order:
        if len(chosen) == q:
            break
        flagged = sum(bool(a[t, i]) for t in range(T))
        against = sum(1 for t in range(T) if not a[t, i] and sum(out[t]) >= q)
        if against < flagged:
            chosen.append(i)
            for t in range(T):
                out[t, i] = True
    return out


def test_persistence_widens_within_q_sensors_per_step():
    from secest.filters.fusion import persistent

    rng = np.random.default_rng(5)
    for _ in range(300):
        T, run_length = int(rng.integers(1, 12)), int(rng.integers(2, 6))
        q = int(rng.integers(1, 4))
        a = rng.random((T, 5)) < rng.uniform(0.1, 0.9)
        np.testing.assert_array_equal(persistent(a, run_length, q),
                                      _widened_by_hand(a, run_length, q))
    # noise rotating every 2 steps over sensors 1-3 beside sensor 0 attacked throughout: each
    # has a run of 2, but widening any would put 3 sensors out at the 4 steps the others hold
    a = np.zeros((6, 4), dtype=bool)
    a[:, 0] = True
    for t in range(6):
        a[t, 1 + t // 2] = True
    assert persistent(a, 2).all()  # without q: everything out
    assert persistent(a, 2, 2) is a
    # a persistent sensor 1 that looks clean at one step (the crossing), sensor 3 there
    b = np.zeros((6, 4), dtype=bool)
    b[:, 0] = b[[0, 1, 3, 4, 5], 1] = b[2, 3] = True
    want = b.copy()
    want[:, 1] = True
    np.testing.assert_array_equal(persistent(b, 2, 2), want)


def test_fusion_does_not_widen_rotating_noise_beyond_q_sensors_per_step():
    # T = 6, persistence 1/3 (runs of 2): window 5 (rows 0-5) has sensor 0 attacked throughout
    # and noise rotating over sensors 1, 2, 3 every 2 steps (2 sensors out per step): widening
    # the rotating sensors would leave out every row, so they are taken as they are. Window 6
    # (rows 1-6) has sensor 1 persistent but for row 3 (sensor 3 there): sensor 1 is out at
    # every step of it. Reference: the dense Gaussian conditional (as above)
    T6 = 6

    def flags(k):
        F = np.zeros((T6, p), dtype=bool)
        F[:, 0] = True
        if k == 5:
            for t in range(T6):
                F[t, 1 + t // 2] = True
        elif k == 6:
            F[[0, 1, 3, 4, 5], 1] = True
            F[2, 3] = True
        return F

    by_hand = {5: flags(5), 6: flags(6) | np.eye(1, p, 1, dtype=bool), 7: flags(7)}
    assert _assert_fusion_matches_dense(T6, 1 / 3, flags, by_hand.__getitem__) == 3


def test_the_fusion_reads_the_rows_its_own_decoder_holds():
    """With its own l0 decoder the fusion reads the decoder's ring (``window_rows``,
    ``window_inputs``); handed the results of the same decoder it holds the rows itself
    (``WindowRows``, checked against the dense conditional above). Both must give the same
    estimates, with inputs, missing entries and a running lagged filter."""
    from .helpers import random_system

    rng = np.random.default_rng(12)
    sys = random_system(rng, n=4, p=7, m=2)
    T7, steps, sigma = 8, 60, 1e-3
    Us = 0.1 * rng.normal(size=(steps, 2))
    x = rng.normal(size=4)
    Ys = np.empty((steps, 7))
    for k in range(steps):
        Ys[k] = sys.C @ x + sigma * rng.normal(size=7)
        Ys[k, (k // 5) % 7] += 3.0  # one sensor at a time, for five steps
        x = sys.A @ x + sys.B @ Us[k] + sigma * rng.normal(size=4)
    Ys[rng.random(Ys.shape) < 0.03] = np.nan
    Q, R, tol = sigma**2 * np.eye(4), sigma**2 * np.eye(7), 6 * sigma
    own = SecureKalmanFilter(sys, Q, R, T7, method="l0", attack_tol=tol,
                             decoder_options={"tol": tol})
    dec = secest.StreamingDecoder(sys, T7, method="l0", attack_tol=tol, tol=tol)
    fed = SecureKalmanFilter(sys, Q, R, T7, method=None, attack_tol=tol)
    assert own._fusion._rows is own.decoder and fed._rows is not None
    lagged = 0
    for k in range(steps):
        u = Us[k - 1] if k else None
        a = own.step(Ys[k], u)
        b = fed.step(Ys[k], u, decoded=dec.update(Ys[k], u_prev=u))
        np.testing.assert_allclose(a.x, b.x, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(a.P, b.P, rtol=1e-12, atol=1e-15)
        lagged = max(lagged, own._fusion._lag.k)
    assert lagged > T7  # rows left the window into the lagged filter


def test_window_rows_hold_the_last_rows_as_the_decoder_ring_does():
    """WindowRows (a doubled ring) against the list of the last T rows and inputs, and against
    the StreamingDecoder's shifted ring the fusion reads otherwise (the newest input is not
    known yet: not compared)."""
    from secest.filters.fusion import WindowRows

    from .helpers import random_system

    rng = np.random.default_rng(4)
    sys = random_system(rng, n=3, p=4, m=2)
    T5 = 5
    rows = WindowRows(T5, 4, 2)
    dec = secest.StreamingDecoder(sys, T5)
    ys, us = [np.full(4, np.nan)] * T5, [np.zeros(2)] * T5
    for k in range(3 * T5 + 2):
        y, u_prev = rng.normal(size=4), (rng.normal(size=2) if k else None)
        rows.push(y, u_prev)
        dec.update(y, u_prev=u_prev)
        if u_prev is not None:
            us[-1] = u_prev
        ys, us = [*ys[1:], y], [*us[1:], np.zeros(2)]
        np.testing.assert_array_equal(rows.window_rows, np.array(ys))
        np.testing.assert_array_equal(rows.window_inputs[:-1], np.array(us)[:-1])
        np.testing.assert_array_equal(rows.window_rows, dec.window_rows)
        np.testing.assert_array_equal(rows.window_inputs[:-1], dec.window_inputs[:-1])
        assert not rows.window_rows.flags.writeable and not dec.window_rows.flags.writeable
    rows.reset()
    assert np.isnan(rows.window_rows).all()


def test_lagged_filter_at_horizon_one_predicts_with_the_input_after_its_row():
    # T = 1: the input after the row leaving the window, u(k−1), reaches the rows only with
    # y(k), after the lagged filter has taken that row. With every window answered and none
    # flagged, the lagged filter is a plain Kalman filter over rows 0 … N−2, then predicted
    # with u(N−2) — stepped here by hand with the public predict / update.
    from secest import KalmanFilter

    rng = np.random.default_rng(0)
    n, p, m, N = 3, 7, 2, 30
    A, C, B = np.diag([0.9, 0.7, 0.5]), rng.normal(size=(p, n)), rng.normal(size=(n, m))
    system = LTISystem(A, C, B=B)
    X, U = np.zeros((N, n)), 5 * rng.normal(size=(N, m))
    for k in range(N - 1):
        X[k + 1] = A @ X[k] + B @ U[k]
    Y = X @ C.T + 0.01 * rng.normal(size=(N, p))
    Q, R = 1e-4 * np.eye(n), 1e-4 * np.eye(p)
    f = SecureKalmanFilter(system, Q, R, 1, method="l0", gate=None,
                           decoder_options={"tol": 0.04})
    f.filter(Y, U)
    kf = KalmanFilter(system, Q, R)
    for k in range(N - 1):
        if k:
            kf.predict(U[k - 1])
        kf.update(Y[k])
    kf.predict(U[N - 2])
    assert f._fusion._lag_from == 0  # every window fused: the lag ran from row 0
    np.testing.assert_allclose(f._fusion._lag.x, kf.x, rtol=1e-9, atol=1e-12)
