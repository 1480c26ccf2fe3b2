"""The Kalman filter against the Gaussian conditional of the whole trajectory (Q ≠ 0).

Every state and measurement is linear in ``z = [x(0), w(0..N−2), v(0..N−1)]`` (Gaussian, mean
``[x0, 0, 0]``, covariance ``diag(P0, Q, …, Q, R, …, R)``) plus the known input response:

    x(k) = A^k x(0) + Σ_{j<k} A^{k−1−j} (B u(j) + w(j)),   y(j) = C x(j) + v(j).

So ``x̂(k|k)``, ``P(k|k)`` are the conditional mean and covariance of ``x(k)`` given the
measurement entries the filter used up to ``k`` (``x̂(k|k−1)``, ``P(k|k−1)`` the same up to
``k − 1``), computed here in one dense solve over the stacked record — no recursion, no Riccati
step, nothing shared with the filter. Dense, correlated ``Q``, ``R`` and ``P0``, inputs, missing
entries, a ``drop`` mask and the innovation gate each enter, so a wrong term in ``predict`` or
``update`` moves some figure.
"""

import numpy as np
import pytest

from secest import KalmanFilter, LTISystem
from secest.filters import GatedKalmanFilter

from .test_kalman_least_squares import _spd

N, n, p, m_in = 8, 3, 4, 2


def _model(seed=7):
    rng = np.random.default_rng(seed)
    A = np.array([[0.95, 0.3, 0.0], [-0.2, 0.9, 0.25], [0.1, 0.0, 1.05]])
    B = rng.normal(size=(n, m_in))
    C = rng.normal(size=(p, n))
    Q = _spd(rng, n, corr=0.6) * 0.3
    R = _spd(rng, p, corr=0.8)
    P0 = _spd(rng, n, corr=0.5) * 2.0
    x0 = rng.normal(size=n)
    Us = rng.normal(size=(N, m_in))
    return rng, A, B, C, Q, R, P0, x0, Us


class Trajectory:
    """x(k) = G[k] z + g[k], y(j) = C x(j) + v(j) with z ~ N(mz, Sz)."""

    def __init__(self, A, B, C, Q, R, P0, x0, Us):
        nz = n + (N - 1) * n + N * p
        self.C = C
        self.mz = np.concatenate([x0, np.zeros(nz - n)])
        self.Sz = np.zeros((nz, nz))
        self.Sz[:n, :n] = P0
        for j in range(N - 1):
            s = n + j * n
            self.Sz[s:s + n, s:s + n] = Q
        v0 = n + (N - 1) * n
        for j in range(N):
            s = v0 + j * p
            self.Sz[s:s + p, s:s + p] = R
        self.G, self.g, self.Hy = [], [], []
        G = np.zeros((n, nz))
        G[:, :n] = np.eye(n)
        g = np.zeros(n)
        for k in range(N):
            if k:
                G = A @ G
                G[:, n + (k - 1) * n: n + k * n] += np.eye(n)  # + w(k−1)
                g = A @ g + B @ Us[k - 1]  # + B u(k−1)
            self.G.append(G.copy())
            self.g.append(g.copy())
            Hk = C @ G
            Hk[:, v0 + k * p: v0 + (k + 1) * p] += np.eye(p)  # + v(k)
            self.Hy.append(Hk)

    def posterior(self, k, Ys, used):
        """Mean and covariance of x(k) given the entries ``used[j]`` of ``Ys[j]``, j < len."""
        rows = [self.Hy[j][used[j]] for j in range(len(used))]
        offs = [self.C[used[j]] @ self.g[j] for j in range(len(used))]
        vals = [Ys[j][used[j]] for j in range(len(used))]
        Gk, gk = self.G[k], self.g[k]
        mean, cov = Gk @ self.mz + gk, Gk @ self.Sz @ Gk.T
        if rows and sum(r.shape[0] for r in rows):
            H = np.vstack(rows)
            y = np.concatenate(vals) - np.concatenate(offs)
            S = H @ self.Sz @ H.T
            cross = Gk @ self.Sz @ H.T
            gain = np.linalg.solve(S, cross.T).T
            mean = mean + gain @ (y - H @ self.mz)
            cov = cov - gain @ cross.T
        return mean, cov


def _check(est, ref, k, Ys, used, C, R):
    x_prior, P_prior = ref.posterior(k, Ys, used[:k])
    x_post, P_post = ref.posterior(k, Ys, used[: k + 1])
    np.testing.assert_allclose(est.x_prior, x_prior, rtol=1e-8, atol=1e-9)
    np.testing.assert_allclose(est.P_prior, P_prior, rtol=1e-8, atol=1e-9)
    np.testing.assert_allclose(est.x, x_post, rtol=1e-8, atol=1e-9)
    np.testing.assert_allclose(est.P, P_post, rtol=1e-8, atol=1e-9)
    reported = ~np.isnan(Ys[k])
    S = C @ P_prior @ C.T + R
    nu = np.where(reported, np.nan_to_num(Ys[k]) - C @ x_prior, 0.0)
    std = np.where(reported, np.sqrt(np.diag(S)), 0.0)
    np.testing.assert_allclose(est.innovation, nu, rtol=1e-8, atol=1e-9)
    np.testing.assert_allclose(est.innovation_std, std, rtol=1e-8, atol=1e-12)
    assert est.missing.tolist() == (~reported).tolist()
    assert est.used.tolist() == used[k].tolist()
    assert est.rejected.tolist() == (reported & ~used[k]).tolist()
    np.testing.assert_allclose(est.corrected, np.where(reported, Ys[k], 0.0))
    assert est.k == k


@pytest.mark.parametrize("missing", [False, True])
def test_step_is_the_gaussian_conditional_of_the_trajectory(missing):
    rng, A, B, C, Q, R, P0, x0, Us = _model()
    Ys = rng.normal(size=(N, p)) * 2.0
    if missing:
        Ys[1, 2] = np.nan
        Ys[3, [0, 3]] = np.nan
        Ys[5, :] = np.nan
    ref = Trajectory(A, B, C, Q, R, P0, x0, Us)
    kf = KalmanFilter(LTISystem(A, C, B=B), Q=Q, R=R, x0=x0, P0=P0)
    used = [~np.isnan(y) for y in Ys]
    for k in range(N):
        est = kf.step(Ys[k], None if k == 0 else Us[k - 1])
        _check(est, ref, k, Ys, used, C, R)
        np.testing.assert_allclose(kf.x, est.x, rtol=1e-12)
        np.testing.assert_allclose(kf.P, est.P, rtol=1e-12)
    # the batch run gives the same record
    trace = KalmanFilter(LTISystem(A, C, B=B), Q=Q, R=R, x0=x0, P0=P0).filter(Ys, Us)
    mean, cov = ref.posterior(N - 1, Ys, used)
    np.testing.assert_allclose(trace.x[-1], mean, rtol=1e-8, atol=1e-9)
    np.testing.assert_allclose(trace.P[-1], cov, rtol=1e-8, atol=1e-9)


def test_predict_then_update_with_drop_is_the_conditional_without_the_dropped_entries():
    rng, A, B, C, Q, R, P0, x0, Us = _model(8)
    Ys = rng.normal(size=(N, p)) * 2.0
    Ys[4, 1] = np.nan
    drops = [rng.random(p) < 0.4 for _ in range(N)]
    drops[4][1] = True  # dropping a missing entry: still missing, not rejected
    ref = Trajectory(A, B, C, Q, R, P0, x0, Us)
    kf = KalmanFilter(LTISystem(A, C, B=B), Q=Q, R=R, x0=x0, P0=P0)
    used = [~np.isnan(Ys[k]) & ~drops[k] for k in range(N)]
    for k in range(N):
        if k:
            kf.predict(Us[k - 1])
            mean, cov = ref.posterior(k, Ys, used[:k])  # predict alone: the prior of step k
            np.testing.assert_allclose(kf.x, mean, rtol=1e-8, atol=1e-9)
            np.testing.assert_allclose(kf.P, cov, rtol=1e-8, atol=1e-9)
        est = kf.update(Ys[k], drop=drops[k])
        _check(est, ref, k, Ys, used, C, R)


def test_predict_without_input_is_a_zero_input():
    _, A, B, C, Q, R, P0, x0, _ = _model(9)
    ref = Trajectory(A, B, C, Q, R, P0, x0, np.zeros((N, m_in)))
    kf = KalmanFilter(LTISystem(A, C, B=B), Q=Q, R=R, x0=x0, P0=P0)
    kf.predict()
    mean, cov = ref.posterior(1, np.zeros((N, p)), [])
    np.testing.assert_allclose(kf.x, mean, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(kf.P, cov, rtol=1e-10, atol=1e-12)


def _simulate(rng, A, B, C, Q, R, x0, P0, Us):
    """Measurements drawn from the model itself, so a gate of a few σ passes most of them."""
    x = rng.multivariate_normal(x0, P0)
    Ys = np.empty((N, p))
    for k in range(N):
        if k:
            x = A @ x + B @ Us[k - 1] + rng.multivariate_normal(np.zeros(n), Q)
        Ys[k] = C @ x + rng.multivariate_normal(np.zeros(p), R)
    return Ys


@pytest.mark.parametrize("gate", [0.7, 1.5])
def test_gated_filter_is_the_conditional_on_the_entries_inside_the_gate(gate):
    """The gate's decision is recomputed from the reference's own prior: sensor i is used when
    |ν_i| ≤ gate·sqrt(S_ii); the estimate is then the conditional on the used entries."""
    rng, A, B, C, Q, R, P0, x0, Us = _model(10)
    Ys = _simulate(rng, A, B, C, Q, R, x0, P0, Us)
    Ys[2, 0] += 40.0  # an outlier the gate must drop
    Ys[6, 3] = np.nan
    ref = Trajectory(A, B, C, Q, R, P0, x0, Us)
    kf = GatedKalmanFilter(LTISystem(A, C, B=B), Q=Q, R=R, x0=x0, P0=P0, gate=gate)
    used = []
    n_rejected = 0
    for k in range(N):
        x_prior, P_prior = ref.posterior(k, Ys, used)
        reported = ~np.isnan(Ys[k])
        nu = np.nan_to_num(Ys[k]) - C @ x_prior
        inside = np.abs(nu) <= gate * np.sqrt(np.diag(C @ P_prior @ C.T + R))
        used.append(reported & inside)
        n_rejected += int((reported & ~inside).sum())
        est = kf.step(Ys[k], None if k == 0 else Us[k - 1])
        _check(est, ref, k, Ys, used, C, R)
    assert used[2][0] is np.False_
    assert 2 <= n_rejected < N * p // 2  # the gate bites, but not everywhere


def test_the_gate_is_at_its_width_in_standard_deviations():
    """At step 0 the prior is (x0, P0), so sensor 0's normalised innovation
    |y_0 − C_0 x0| / sqrt((C P0 Cᵀ + R)_00) is known without the filter: a gate a hair above it
    keeps the sensor, a hair below drops it."""
    rng, A, B, C, Q, R, P0, x0, Us = _model(11)
    y = _simulate(rng, A, B, C, Q, R, x0, P0, Us)[0]
    ratio = np.abs(y - C @ x0) / np.sqrt(np.diag(C @ P0 @ C.T + R))
    i = int(np.argmax(ratio))
    assert ratio[i] > 0.5
    system = LTISystem(A, C, B=B)
    for factor, kept in ((1 + 1e-9, True), (1 - 1e-9, False)):
        kf = GatedKalmanFilter(system, Q=Q, R=R, x0=x0, P0=P0, gate=ratio[i] * factor)
        assert kf.step(y).used[i] is np.bool_(kept), factor
