"""One ``StreamingDecoder.update`` of a system without known inputs in one compiled call (numba).

:func:`stream_step` is the front end's update for a finite row — ring buffer, the guess from the
warm state (``StreamingDecoder._guess``), the window kernel with its certificate, the warm
state's update (``StreamingDecoder._remember``), the ``attacked`` flags and ``x_end`` — with its
arguments packed into a few flat buffers, because numba's dispatch costs time for every
argument: the method's prepared matrices (``prep``, ``iopt``), the stream's state (``sf``,
``si``), the shared workspace of the window kernel, the row and the two outputs (layouts:
:mod:`._numba_layout`).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from . import _numba_cache  # noqa: F401  (before any cached kernel: one joint stamp)
from ._fast_numba import FAILED, SIMPLEX, _next_rows, _propagate, window_kernel
from ._numba_layout import answer_layout, float_state_layout, int_state_layout, prep_layout
from ._numba_linalg import _TINY, _within

#: stream_step's codes beyond window_kernel's: the caller decodes the (shifted) window itself
NOT_FINITE, GENERAL = -2, -1

# the layouts of the packed buffers (:mod:`._numba_layout`), compiled for the step
_prep_layout = njit(cache=True)(prep_layout)
_float_state_layout = njit(cache=True)(float_state_layout)
_int_state_layout = njit(cache=True)(int_state_layout)
_answer_layout = njit(cache=True)(answer_layout)


@njit(cache=True)
def answer_views(out, m, n):
    """The views of a compiled streaming step's answer buffer ``out``
    (:func:`._numba_layout.answer_layout`): ``(x0, x_end, attack, figs, attacked)``, the flags
    as bools (m flags, then the bytes of the last float)."""
    o_xe, o_at, o_figs, o_flags, _ = _answer_layout(m, n)
    return (out[:o_xe], out[o_xe:o_at], out[o_at:o_figs], out[o_figs:o_flags],
            out[o_flags:].view(np.bool_))


@njit(cache=True)
def push_row(y, r, T, p, rescale_exp):
    """The front of a compiled streaming step (``fast``'s and ``l0``'s): ``y`` (p,) into the
    ring ``r`` (the window's T·p entries, oldest step first) unless it holds an infinite
    entry (``NOT_FINITE``, nothing changed); then ``GENERAL`` where the window has a missing
    entry, is all zero or has its scale ``s = ‖r‖∞`` beyond ``2**±rescale_exp`` (the front end
    decodes it), else 0. Returns ``(code, s)``."""
    for j in range(p):
        if np.isinf(y[j]):
            return NOT_FINITE, 0.0
    Yb = r.reshape(T, p)
    for k in range(T - 1):
        for j in range(p):
            Yb[k, j] = Yb[k + 1, j]
    for j in range(p):
        Yb[T - 1, j] = y[j]
    s = 0.0
    for i in range(T * p):
        v = r[i]
        if v != v:
            return GENERAL, s
        s = max(s, abs(v))
    if s == 0.0:
        return GENERAL, s
    e = math.frexp(s)[1]
    if e > rescale_exp or e < -rescale_exp:
        return GENERAL, s
    return 0, s


@njit(cache=True)
def stream_step(prep, iopt, sf, si, wf, wi, y, out):
    """One update: returns the code; ``out`` (:func:`._numba_layout.answer_layout`: x0, x_end,
    the attack, the certificate's figures, the ``attacked`` flags as bytes), ``x_end =
    A^(T−1) x0`` (the decoder's ``window_end`` without inputs; infinite where it overflows),
    filled with an answer the kernel certified.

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
    T, p, rescale_exp, n = si[0], si[1], si[2], si[3]
    m = T * p
    # the method's prepared matrices (``prep``: :func:`._numba_layout.prep_layout`)
    o_phit, o_pert, o_fopt, o_cs, o_rinv, o_end = _prep_layout(m, n)
    Phi = prep[:o_phit].reshape(m, n)
    PhiT = prep[o_phit:o_pert].reshape(n, m)
    perturb = prep[o_pert:o_fopt]
    fopt = prep[o_fopt:o_cs]
    col_scale = prep[o_cs]
    rinv = prep[o_rinv:o_end]
    # the stream's state (:func:`._numba_layout.float_state_layout`, ``int_state_layout``)
    o_xs, o_a, o_pw, o_tol, o_w, nf = _float_state_layout(m, n)
    r = sf[:m]
    xt = sf[o_xs : o_xs + n]
    xp = sf[o_xs + n : o_a]
    A = sf[o_a:o_pw].reshape(n, n)
    power = sf[o_pw:o_tol].reshape(n, n)
    tol_abs, tol_rel = sf[o_tol], sf[o_tol + 1]
    w = sf[o_w:nf]
    o_ws, o_bs, o_basis, o_pref, ni = _int_state_layout(n)
    ws = si[o_ws:o_bs]
    bs = si[o_bs:o_basis]
    basis = si[o_basis:o_pref]
    pref = si[o_pref:ni]
    x, x_end, attack, figs, attacked = answer_views(out, m, n)
    code, s = push_row(y, r, T, p, rescale_exp)
    if code != 0:
        return code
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
    npref = _next_rows(bs, p, pref) if ws[3] == 1 else 0  # the previous basis one step on
    if use_t:
        code, piv, zeros = window_kernel(Phi, PhiT, perturb, r, xt, True, xp, use_p and generic,
                                         pref[:npref], iopt, fopt, col_scale, x, w, attack,
                                         basis, figs, wf, wi, rinv)
    else:
        code, piv, zeros = window_kernel(Phi, PhiT, perturb, r, xp, use_p, xp, False,
                                         pref[:npref], iopt, fopt, col_scale, x, w, attack,
                                         basis, figs, wf, wi, rinv)
    if code == FAILED or not (figs[1] <= fopt[2] and figs[2] <= fopt[2] and figs[3] <= fopt[2]):
        return FAILED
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
    _propagate(power, x, x_end)  # (an overflow is the answer's: infinite, as in the front end)
    return code
