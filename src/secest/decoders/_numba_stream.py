"""One ``StreamingDecoder.update`` of a system without known inputs in one compiled call (numba).

:func:`stream_step` is the front end's update for a finite row — ring buffer, the guess from the
warm state (``StreamingDecoder._guess``), the window kernel with its certificate, the warm
state's update (``StreamingDecoder._remember``) and the ``attacked`` flags — with its arguments
packed into a few flat buffers, because numba's dispatch costs ~0.2 µs an argument: the method's
prepared matrices (``prep``, ``iopt``), the stream's state (``sf``, ``si``; layout in
:func:`state_sizes`), the shared workspace of the window kernel, the row and the two outputs.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from . import _numba_cache  # noqa: F401  (before any cached kernel: one joint stamp)
from ._fast_numba import FAILED, SIMPLEX, _next_rows, _propagate, window_kernel
from ._numba_linalg import _TINY, _within

#: stream_step's codes beyond window_kernel's: the caller decodes the (shifted) window itself
NOT_FINITE, GENERAL = -2, -1
#: the int state's header: T, p, rescale_exp, then ws (4)
_HEAD = 7


def state_sizes(T: int, p: int, n: int) -> tuple[int, int]:
    """Lengths of a stream's float and int state.

    Float: the ring buffer Y (T·p), ``xs`` (2·n: the exact-fit track's x0, the previous x0), A
    (n·n), ``tol_abs``, ``tol_rel``, the witness w (T·p), the certificate's figures (6). Int: T,
    p, ``rescale_exp``, ``ws`` (4), ``bs`` (n: the previous generic vertex's basis), the basis
    (n), the start's candidates (n + p).
    """
    m = T * p
    return m + 2 * n + n * n + 2 + m + 6, _HEAD + 3 * n + p


@njit(cache=True)
def stream_step(prep, iopt, sf, si, wf, wi, y, out, attacked):
    """One update: returns (code, pivots, zero_rows); ``out`` = (x0 (n), attack (T·p)).

    ``y`` (p,) enters the ring buffer unless it holds an infinite entry (``NOT_FINITE``,
    nothing changed). If the window then has a missing entry, is all zero or lies beyond
    ``2**±rescale_exp`` the code is ``GENERAL`` and the caller decodes the shifted window
    through the front end. Otherwise the warm state — ``ws = (have_track, have_prev,
    prev_generic, have_basis)``, ``xs = (x_track, x_prev)``, ``bs`` the previous optimal basis
    (a generic vertex's) — is propagated by ``A`` into the guess, exactly as
    ``StreamingDecoder._guess`` does, ``window_kernel`` decodes (its code is returned; FAILED:
    the caller falls back to HiGHS and records that answer), the warm state is updated as
    ``StreamingDecoder._remember`` does, and ``attacked = |attack| > tol`` with ``tol = tol_abs``
    (or ``tol_rel · ‖r‖∞`` when ``tol_abs < 0``).
    """
    T, p, rescale_exp = si[0], si[1], si[2]
    m = T * p
    n = out.shape[0] - m
    # the method's prepared matrices (``prep``, laid out by ``FastLAD.__init__``: Φ, Φᵀ, the
    # perturbation, fopt (3), the column scale)
    Phi = prep[: m * n].reshape(m, n)
    PhiT = prep[m * n : 2 * m * n].reshape(n, m)
    perturb = prep[2 * m * n : 2 * m * n + m]
    fopt = prep[2 * m * n + m : 2 * m * n + m + 3]
    col_scale = prep[2 * m * n + m + 3]
    # the stream's state
    r = sf[:m]
    Yb = r.reshape(T, p)
    xt = sf[m : m + n]
    xp = sf[m + n : m + 2 * n]
    o = m + 2 * n
    A = sf[o : o + n * n].reshape(n, n)
    o += n * n
    tol_abs, tol_rel = sf[o], sf[o + 1]
    w = sf[o + 2 : o + 2 + m]
    figs = sf[o + 2 + m : o + 8 + m]
    ws = si[3:_HEAD]
    bs = si[_HEAD : _HEAD + n]
    basis = si[_HEAD + n : _HEAD + 2 * n]
    pref = si[_HEAD + 2 * n : _HEAD + 3 * n + p]
    x = out[:n]
    attack = out[n:]
    for j in range(p):
        if np.isinf(y[j]):
            return NOT_FINITE, 0, 0
    for k in range(T - 1):
        for j in range(p):
            Yb[k, j] = Yb[k + 1, j]
    for j in range(p):
        Yb[T - 1, j] = y[j]
    s = 0.0
    for i in range(m):
        v = r[i]
        if v != v:
            return GENERAL, 0, 0
        s = max(s, abs(v))
    if s == 0.0:
        return GENERAL, 0, 0
    e = math.frexp(s)[1]
    if e > rescale_exp or e < -rescale_exp:
        return GENERAL, 0, 0
    # the guess (StreamingDecoder._guess): the exact-fit track, and the generic vertex; x is
    # the scratch of the propagation (the kernel overwrites it)
    have_t = ws[0] == 1
    have_p = ws[1] == 1
    generic = ws[2] == 1
    if have_t:
        have_t = _propagate(A, xt, x)
        xt[:] = x
    use_p = False
    if have_p and (not have_t or generic):
        use_p = _propagate(A, xp, x)
        xp[:] = x
    ws[0] = 1 if have_t else 0
    limit = s * 2.0**rescale_exp  # a guess off the data's scale would only overflow
    use_t = have_t and _within(xt, limit)  # (NaN: no guess)
    use_p = use_p and _within(xp, limit)
    npref = _next_rows(bs, p, m, pref) if ws[3] == 1 else 0  # the previous basis one step on
    if use_t:
        code, piv, zeros = window_kernel(Phi, PhiT, perturb, r, xt, True, xp, use_p and generic,
                                         pref[:npref], iopt, fopt, col_scale, x, w, attack,
                                         basis, figs, wf, wi)
    else:
        code, piv, zeros = window_kernel(Phi, PhiT, perturb, r, xp, use_p, xp, False,
                                         pref[:npref], iopt, fopt, col_scale, x, w, attack,
                                         basis, figs, wf, wi)
    if code == FAILED or not (figs[1] <= fopt[2] and figs[2] <= fopt[2] and figs[3] <= fopt[2]):
        return FAILED, piv, zeros
    # the warm state (StreamingDecoder._remember)
    ws[1] = 1
    ws[2] = 0
    ws[3] = 0
    xp[:] = x
    if zeros > n:
        ws[0] = 1
        xt[:] = x
    else:
        ws[2] = 1
        if code == SIMPLEX:
            ws[3] = 1
            bs[:] = basis
    tol = tol_abs if tol_abs >= 0.0 else tol_rel * max(figs[5], _TINY)
    for i in range(m):
        attacked[i] = abs(attack[i]) > tol
    return code, piv, zeros
