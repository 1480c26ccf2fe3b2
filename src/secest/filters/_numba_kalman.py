"""The Kalman filters' predict and update in one compiled call (used only when numba is installed).

:func:`predict_update` is :meth:`KalmanFilter._predict` followed by :meth:`KalmanFilter._correct`
— the same steps and products in the same order, the Joseph-form covariance — written as loops,
because at ``n, p ≈ 10`` each of the numpy path's ~40 calls costs more in overhead than in
flops. The numpy methods stay the reference (they run when numba is absent, and when this
kernel finds ``S`` not positive definite); the two are tested equal.

Everything the step's record holds is written into one float buffer the caller allocates
(``out``, laid out as :class:`secest.filters.records.StepLayout` says: the masks as 0 / 1), which
it then freezes and keeps as the filter's state and the record's source: numba boxes each
returned array at the cost of many arguments (docs/performance.md, the filter's section). The
kernel is self-contained (its own small Cholesky) so that numba's per-file cache stamp covers
all the code it runs.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, types

#: :func:`predict_update`'s code when ``S`` is not positive definite: nothing was computed that
#: the caller keeps; it runs the numpy path (whose solve then falls back to ``np.linalg.solve``)
NOT_DEFINITE = -1


def _array(dtype, ndim, layout):
    return types.Array(dtype, ndim, layout, readonly=True)


@njit(cache=True)
def scratch_size(n: int, p: int) -> int:
    """Length of the scratch that opens :func:`work_buffer`'s buffer."""
    return 3 * n * n + 5 * n * p + 4 * p * p


def work_buffer(A, Q, C, R, B) -> np.ndarray:
    """The one buffer :func:`predict_update` reads the model from and computes in: its scratch
    (:func:`scratch_size`), then ``A``, ``Q`` (n×n), ``C`` (p×n), ``R`` (p×p), ``B`` (n×m),
    each row by row."""
    n, p = A.shape[0], C.shape[0]
    parts = [np.zeros(scratch_size(n, p))] + [np.ravel(M) for M in (A, Q, C, R, B)]
    return np.concatenate(parts).astype(np.float64)


#: :func:`predict_update`'s one signature, compiled when this module is imported (or loaded from
#: numba's cache): read-only arrays accept writable ones and any layout ("A") accepts every
#: array, so no argument's flags or strides compile a second version in the middle of a run;
#: the work buffer, the state and ``out`` are C-contiguous (``out`` fresh and writable)
SIGNATURE = types.UniTuple(types.int64, 2)(
    types.Array(types.float64, 1, "C"), types.int64, _array(types.float64, 1, "C"),
    _array(types.float64, 1, "A"), _array(types.float64, 1, "A"), _array(types.boolean, 1, "A"),
    types.boolean, types.float64, types.boolean, types.Array(types.float64, 1, "C"),
)


@njit(cache=True, fastmath={"reassoc", "contract"})
def _abt(a, bt, out):
    """``out = a btᵀ``: every entry the dot product of two contiguous rows, which reassociation
    lets LLVM vectorise (numpy's BLAS sums in its own order too; the two paths agree to
    rounding)."""
    for i in range(a.shape[0]):
        for j in range(bt.shape[0]):
            s = 0.0
            for k in range(a.shape[1]):
                s += a[i, k] * bt[j, k]
            out[i, j] = s


@njit(cache=True)
def _add_product(a, b, out, sign):
    """``out += sign · a b`` for a short inner dimension (``a``'s columns: the used sensors), as
    sums of scaled rows of ``b``: the inner loop runs over a row's independent entries (a dot
    product of a few terms per entry would cost more in loop overhead than in flops)."""
    for i in range(a.shape[0]):
        for c in range(a.shape[1]):
            s = sign * a[i, c]
            for j in range(b.shape[1]):
                out[i, j] += s * b[c, j]


@njit(cache=True)
def _transpose(a, out):
    for i in range(a.shape[0]):
        for j in range(a.shape[1]):
            out[j, i] = a[i, j]


@njit(cache=True)
def _symmetric(M, out):
    """``out = ½ (M + Mᵀ)`` (exactly symmetric: the two sums of a pair are the same sum)."""
    n = M.shape[0]
    for i in range(n):
        for j in range(n):
            out[i, j] = (M[i, j] + M[j, i]) * 0.5


@njit(cache=True)
def _cholesky_solve(S, X, L):
    """``X ← S⁻¹ X`` for the symmetric ``S`` (k×k) by its Cholesky factor ``L`` (k×k scratch,
    lower triangle written), every column of ``X`` at once; False (``X`` then garbage) if ``S``
    is not positive definite (or holds NaN)."""
    k = S.shape[0]
    for i in range(k):  # row by row (Cholesky–Banachiewicz)
        for j in range(i + 1):
            s = S[i, j]
            for c in range(j):
                s -= L[i, c] * L[j, c]
            if j < i:
                L[i, j] = s / L[j, j]
            elif s > 0.0:
                L[i, i] = math.sqrt(s)
            else:
                return False
    m = X.shape[1]
    for i in range(k):  # L Z = X, row by row
        for c in range(i):
            a = L[i, c]
            for j in range(m):
                X[i, j] -= a * X[c, j]
        for j in range(m):
            X[i, j] /= L[i, i]
    for i in range(k - 1, -1, -1):  # Lᵀ X = Z
        for c in range(i + 1, k):
            a = L[c, i]
            for j in range(m):
                X[i, j] -= a * X[c, j]
        for j in range(m):
            X[i, j] /= L[i, i]
    return True


@njit(SIGNATURE, cache=True)
def predict_update(work, n, state, y, u, flags, drop, gate, predict, out):
    """One step of the filter on validated input, written into ``out``; returns ``(code, lost)``.

    Parameters: ``work``, the model ``A`` (n×n), ``Q``, ``C`` (p×n), ``R``, ``B`` (n×m) after a
    scratch (:func:`work_buffer`); the number of states ``n``; the
    state: ``x``, ``P`` where a step's buffer holds them (``state`` is the last step's ``out``,
    or a buffer laid out alike); the measurement ``y`` (p, NaN = missing); the input ``u`` (m;
    empty: no input); ``flags`` (p bool: the sensors the decoder flagged), left out of the
    update as if missing when ``drop``; ``gate`` (sensor ``i`` rejected when ``|ν_i| > gate ·
    sqrt(S_ii)``; ``inf`` for no gate); ``predict`` (False: update only, the prior is ``x, P``).

    ``out`` receives ``x⁻, P⁻, x, P, ν, std, ỹ, used, missing, rejected`` (the layout of
    :class:`secest.filters.records.StepLayout`, the masks as 0 / 1); ``code`` is the number of
    missing entries, or ``NOT_DEFINITE``; ``lost`` the number of sensors not flagged that the
    gate rejected.
    """
    p = y.shape[0]
    nn = n * n
    m = u.shape[0]
    o = scratch_size(n, p)
    A = work[o : o + nn].reshape((n, n))
    Q = work[o + nn : o + 2 * nn].reshape((n, n))
    C = work[o + 2 * nn : o + 2 * nn + p * n].reshape((p, n))
    o += 2 * nn + p * n
    R = work[o : o + p * p].reshape((p, p))
    B = work[o + p * p : o + p * p + n * m].reshape((n, m))  # (n × 0 without an input)
    f = out
    x = state[n + nn : 2 * n + nn]
    P = state[2 * n + nn : 2 * n + 2 * nn].reshape((n, n))
    xp = f[:n]
    Pp = f[n : n + nn].reshape((n, n))
    xu = f[n + nn : 2 * n + nn]
    Pu = f[2 * n + nn : 2 * n + 2 * nn].reshape((n, n))
    o = 2 * n + 2 * nn
    nu = f[o : o + p]
    std = f[o + p : o + 2 * p]
    yc = f[o + 2 * p : o + 3 * p]
    used = f[o + 3 * p : o + 4 * p]
    missing = f[o + 4 * p : o + 5 * p]
    rejected = f[o + 5 * p :]
    used[:] = 0.0
    missing[:] = 0.0
    rejected[:] = 0.0
    # the scratch, carved up: W, M, Z (n×n), (P⁻ Cᵀ)ᵀ (p×n), S (p×p), then the used sensors'
    # rows (k ≤ p of them): C_u, Kᵀ (k×n), K, K R_u (n×k), R_u, S_u, L (k×k)
    w = work
    W = w[:nn].reshape((n, n))
    M = w[nn : 2 * nn].reshape((n, n))
    Z = w[2 * nn : 3 * nn].reshape((n, n))
    PCtT = w[3 * nn : 3 * nn + n * p].reshape((p, n))
    S = w[3 * nn + n * p : 3 * nn + n * p + p * p].reshape((p, p))
    w = w[3 * nn + n * p + p * p :]

    # -- predict: x⁻ = A x + B u, P⁻ = ½ (M + Mᵀ) with M = (A P) Aᵀ + Q
    if predict:
        for i in range(n):
            s = 0.0
            for j in range(n):
                s += A[i, j] * x[j]
            if m:
                t = 0.0
                for j in range(m):
                    t += B[i, j] * u[j]
                s += t
            xp[i] = s
        _transpose(P, Z)
        _abt(A, Z, W)  # A P
        _abt(W, A, M)  # (A P) Aᵀ
        M += Q
        _symmetric(M, Pp)
    else:
        xp[:] = x
        Pp[:, :] = P

    # -- innovation ν = y − C x⁻, S = C P⁻ Cᵀ + R, std = sqrt(S_ii); the gate and the drops
    _abt(C, Pp, PCtT)  # (P⁻ Cᵀ)ᵀ = C P⁻ᵀ
    _abt(C, PCtT, S)  # C (P⁻ Cᵀ)
    S += R
    n_missing = 0
    lost = 0
    idx = np.empty(p, np.int64)
    k = 0
    for r in range(p):
        s = 0.0
        for j in range(n):
            s += C[r, j] * xp[j]
        yr = y[r]
        if yr != yr:  # NaN: missing, reported as 0
            n_missing += 1
            missing[r] = 1.0
            nu[r] = 0.0
            std[r] = 0.0
            yc[r] = 0.0
            continue
        nu[r] = yr - s
        std[r] = math.sqrt(S[r, r])
        yc[r] = yr
        if abs(nu[r]) > gate * std[r]:
            rejected[r] = 1.0
            if not flags[r]:
                lost += 1
        elif drop and flags[r]:
            rejected[r] = 1.0
        else:
            used[r] = 1.0
            idx[k] = r
            k += 1
    if k == 0:  # nothing to update with: the step keeps the prediction
        xu[:] = xp
        Pu[:, :] = Pp
        return n_missing, lost

    # -- the used sensors' rows: Kᵀ = S_u⁻¹ (P⁻ C_uᵀ)ᵀ by Cholesky
    kk, kn = k * k, k * n
    Cu = w[:kn].reshape((k, n))
    Kt = w[kn : 2 * kn].reshape((k, n))
    K = w[2 * kn : 3 * kn].reshape((n, k))
    KR = w[3 * kn : 4 * kn].reshape((n, k))
    Ru = w[4 * kn : 4 * kn + kk].reshape((k, k))
    Su = w[4 * kn + kk : 4 * kn + 2 * kk].reshape((k, k))
    L = w[4 * kn + 2 * kk : 4 * kn + 3 * kk].reshape((k, k))
    for a in range(k):
        ra = idx[a]
        Cu[a] = C[ra]
        Kt[a] = PCtT[ra]
        for c in range(k):
            Ru[a, c] = R[ra, idx[c]]
            Su[a, c] = S[ra, idx[c]]
    if not _cholesky_solve(Su, Kt, L):  # not positive definite: the numpy path decides
        return NOT_DEFINITE, 0
    _transpose(Kt, K)

    # -- x = x⁻ + K ν; P = ½ (M + Mᵀ), M = ((I − K C) P⁻) (I − K C)ᵀ + (K R) Kᵀ (Joseph form)
    for i in range(n):
        s = 0.0
        for c in range(k):
            s += K[i, c] * nu[idx[c]]
        xu[i] = xp[i] + s
    for i in range(n):  # W = I − K C_u
        for j in range(n):
            W[i, j] = 1.0 if i == j else 0.0
    _add_product(K, Cu, W, -1.0)
    _transpose(Pp, Z)
    _abt(W, Z, Pu)  # (I − K C) P⁻, Pu as scratch
    _abt(Pu, W, M)  # ((I − K C) P⁻) (I − K C)ᵀ
    KR[:, :] = 0.0
    _add_product(K, Ru, KR, 1.0)  # K R_u
    _add_product(KR, Kt, M, 1.0)  # + (K R_u) Kᵀ
    _symmetric(M, Pu)
    return n_missing, lost
