"""Test-only builders: random systems whose eigenstructure we control, and attacked windows."""

from __future__ import annotations

import numpy as np
from scipy.optimize import linprog

import secest


def random_system(rng, n=10, p=5, m=0, lam_range=(0.5, 0.99)) -> secest.LTISystem:
    """A system with n distinct positive real eigenvalues and a dense random C (full support)."""
    lam = np.sort(rng.uniform(*lam_range, n))
    V = rng.normal(size=(n, n))
    A = V @ np.diag(lam) @ np.linalg.solve(V, np.eye(n))
    C = rng.normal(size=(p, n))
    B = rng.normal(size=(n, m)) if m else None
    return secest.LTISystem(A, C, B=B)


def attacked_window(rng, system, T, q, scale=1e2, x0=None, U=None):
    """Noise-free window ``Y = Φx0 + ΓU + E`` with ``q`` attacked sensors per step, drawn anew."""
    n, p = system.n_states, system.n_sensors
    x0 = rng.normal(size=n) if x0 is None else x0
    Y = (system.observability(T) @ x0).reshape(T, p)
    if U is not None:
        Y = Y + system.forced_response(U)
    E = np.zeros((T, p))
    for k in range(T):
        idx = rng.choice(p, size=q, replace=False)
        E[k, idx] = rng.normal(size=q) * scale * (1 + np.abs(Y).max())
    return x0, Y + E, E


def attacked_windows(rng, sys, T, N):
    """N sliding windows (N, T, p) of one trajectory, two sensors a step attacked at ~100× the
    signal, drawn anew each step."""
    x = rng.normal(size=sys.n_states)
    p = sys.n_sensors
    Y = np.empty((T + N, p))
    for k in range(T + N):
        y = sys.C @ x
        idx = rng.choice(p, size=2, replace=False)
        y[idx] += rng.normal(size=2) * 100 * (1 + np.abs(y).max())
        Y[k], x = y, sys.A @ x
    return np.array([Y[i : i + T] for i in range(N)])


def independent_lad(Phi, r):
    """min_x ‖r − Φx‖₁ in its t-form, by HiGHS's interior-point method (another form and solver)."""
    rows, n = Phi.shape
    c = np.concatenate([np.zeros(n), np.ones(rows)])
    eye = np.eye(rows)
    A_ub = np.block([[Phi, -eye], [-Phi, -eye]])  # ±(Φx − r) ≤ t
    b_ub = np.concatenate([r, -r])
    bounds = [(None, None)] * n + [(0, None)] * rows
    res = linprog(c, A_ub=A_ub, b_ub=b_ub, bounds=bounds, method="highs-ipm")
    assert res.status == 0, res.message
    return res.x[:n], res.fun
