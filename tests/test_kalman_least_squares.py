"""The Kalman filter against its closed form: with Q = 0 it is batch weighted least squares.

With no process noise every ``x(k)`` is ``A^k x(0)`` plus the known input response, so after the
measurements ``y(0..k)`` the filter's estimate must be the posterior of ``x(0)`` given all of
them — prior ``N(x0, P0)``, likelihood ``y(j) ~ N(C x(j), R)`` — carried to step ``k``:

    H_j = C_j A^j,   Λ = P0⁻¹ + Σ_j H_jᵀ R_j⁻¹ H_j,   x̂(0) = Λ⁻¹ (P0⁻¹ x0 + Σ_j H_jᵀ R_j⁻¹ ỹ_j),
    x̂(k|k) = A^k x̂(0) + f(k),   P(k|k) = A^k Λ⁻¹ A^kᵀ

with ``C_j``, ``R_j`` the rows of ``C`` and the block of ``R`` of the sensors that reported at
``j``, ``f`` the known input response and ``ỹ_j = y_j − C_j f(j)``. A dense, strongly correlated
``R`` (and a dense ``P0``) makes any use of only their diagonals, or of the wrong block when
entries are missing, visible.
"""

import numpy as np
import pytest

from secest import KalmanFilter, LTISystem


def _spd(rng, k, corr):
    """A dense SPD matrix with off-diagonal correlations of about ``corr``."""
    L = rng.normal(size=(k, k))
    M = L @ L.T / k
    d = np.sqrt(np.diag(M))
    M = M / np.outer(d, d)
    M = (1 - corr) * M + corr * np.ones((k, k)) + 0.05 * np.eye(k)
    s = rng.uniform(0.5, 2.0, k)
    return M * np.outer(s, s)


def batch_posterior(A, B, C, R, m, P0, Ys, Us):
    """Posterior mean and covariance of x(0) given every (non-NaN) entry of Ys, by information
    form; x(j) = A^j x(0) + f(j) with f the input response."""
    n = A.shape[0]
    info = np.linalg.inv(P0)
    eta = info @ m
    Ak = np.eye(n)
    f = np.zeros(n)
    for j, y in enumerate(Ys):
        if j > 0:
            f = A @ f + B @ Us[j - 1]
            Ak = A @ Ak
        a = ~np.isnan(y)
        H = C[a] @ Ak
        Ri = np.linalg.inv(R[np.ix_(a, a)])
        info += H.T @ Ri @ H
        eta += H.T @ Ri @ (y[a] - C[a] @ f)
    cov = np.linalg.inv(info)
    return cov @ eta, cov, Ak, f


@pytest.mark.parametrize("missing", [False, True])
def test_kalman_filter_with_q_zero_is_batch_weighted_least_squares(missing):
    rng = np.random.default_rng(5)
    n, p, m_in, N = 3, 4, 1, 12
    A = np.array([[0.9, 0.2, 0.0], [0.0, 0.8, 0.3], [0.1, 0.0, 0.7]])
    B = rng.normal(size=(n, m_in))
    C = rng.normal(size=(p, n))
    R = _spd(rng, p, corr=0.8)
    P0 = _spd(rng, n, corr=0.5)
    x_prior = rng.normal(size=n)
    assert np.abs(R - np.diag(np.diag(R))).max() > 0.3 * np.diag(R).min()  # really correlated
    Ys = rng.normal(size=(N, p)) * 3.0
    Us = rng.normal(size=(N, m_in))
    if missing:
        Ys[2, 1] = np.nan
        Ys[5, [0, 3]] = np.nan
        Ys[7, :] = np.nan
    kf = KalmanFilter(LTISystem(A, C, B=B), Q=0.0, R=R, x0=x_prior, P0=P0)
    trace = kf.filter(Ys, Us)
    for k in (0, 3, N - 1):
        mean0, cov0, Ak, f = batch_posterior(A, B, C, R, x_prior, P0, Ys[: k + 1], Us)
        np.testing.assert_allclose(trace.x[k], Ak @ mean0 + f, rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(trace.P[k], Ak @ cov0 @ Ak.T, rtol=1e-8, atol=1e-10)


def test_the_diagonal_of_r_alone_gives_another_answer():
    """The control: the closed form with only R's diagonal differs well beyond the tolerances
    above, so the test above can tell the two filters apart."""
    rng = np.random.default_rng(5)
    n, p = 3, 4
    A = np.array([[0.9, 0.2, 0.0], [0.0, 0.8, 0.3], [0.1, 0.0, 0.7]])
    B = rng.normal(size=(n, 1))
    C = rng.normal(size=(p, n))
    R = _spd(rng, p, corr=0.8)
    P0 = _spd(rng, n, corr=0.5)
    x_prior = rng.normal(size=n)
    Ys = rng.normal(size=(12, p)) * 3.0
    Us = rng.normal(size=(12, 1))
    full = batch_posterior(A, B, C, R, x_prior, P0, Ys, Us)[0]
    diag = batch_posterior(A, B, C, np.diag(np.diag(R)), x_prior, P0, Ys, Us)[0]
    assert np.abs(full - diag).max() > 1e-2
