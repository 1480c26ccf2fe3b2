"""The l0 decoder's streaming update compiled (numba): :func:`stream_guess`, the kernel of
:class:`secest.decoders.l0_step.L0Step`.

One call per update where the warm start answers under Theorem 1: the ring buffer, the guess,
the refit and polish of :mod:`secest.decoders._numba_l0` (its helpers, on their workspace),
the attack, the flags, ``x_end`` and the warm state, the arguments packed into two flat
buffers (:func:`step_layout`) because numba's dispatch costs time for every argument.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from . import _numba_cache  # noqa: F401  (before any cached kernel: one joint stamp)
from ._numba_l0 import OK, _polish, _predict, _refit, _workspace
from ._numba_layout import FIG_GAP, FIG_OBJECTIVE
from ._numba_stream import GENERAL, NOT_FINITE, answer_views, push_row

__all__ = ["GENERAL", "NOT_FINITE", "STEP_HEAD", "STEP_OPTS", "step_layout", "stream_guess"]

#: ``stream_guess``'s codes beyond ``OK``: ``y`` has an infinite entry (nothing changed), or
#: the front end decodes the (shifted) window itself
#: the int state's header: T, p, rescale_exp, q, polish_within, max_iters, rounds
STEP_HEAD = 7
#: the float options: tol (< 0: relative), L0_RTOL, attack_tol (< 0: relative), ATTACK_RTOL,
#: the rank certificate's ratio, the smallest normal float, the refit's one cut (1.0)
STEP_OPTS = 7


def step_layout(m, n):
    """A stream's state for ``m = T·p`` rows of ``n`` states. Float buffer: the ring (m) from 0,
    ``xs`` (2 × n: the track's x0, the previous x0), ``Aᵀ`` and ``(A^(T−1))ᵀ`` (n × n each),
    the options (``STEP_OPTS``). Int buffer: the header (``STEP_HEAD``), ``ws`` (4), ``bs``
    (n), the steps' first rows (T = m / p). Returns ``(xs, A, power, opts, float length, ws,
    bs, starts)`` offsets."""
    o_xs = m
    o_a = o_xs + 2 * n
    o_pw = o_a + n * n
    o_opt = o_pw + n * n
    o_ws = STEP_HEAD
    o_bs = o_ws + 4
    o_st = o_bs + n
    return o_xs, o_a, o_pw, o_opt, o_opt + STEP_OPTS, o_ws, o_bs, o_st


_step_layout = njit(cache=True)(step_layout)


@njit(cache=True)
def stream_guess(PhiT, sf, si, y, out):
    """One streaming update of a complete window answered by the warm start under Theorem 1:
    returns ``(code, worst, total, tol)``; with ``OK``, ``out`` holds the answer
    (:func:`._numba_layout.answer_layout`: x0, x_end, the attack, the figures — ``‖Ê‖₁``, no
    gap: NaN — and the ``attacked`` flags as bytes).

    ``y`` (p,) enters the ring buffer unless it holds an infinite entry (``NOT_FINITE``,
    nothing changed). Then, as the front end would: the guess is the exact-fit track
    ``xs[0]`` propagated by ``A`` (``StreamingDecoder._guess``; l0 reports no generic vertex),
    kept where within ``2**rescale_exp`` of the data's scale (``_on_scale``); ``tol`` is the
    option or ``L0_RTOL · ‖r‖∞``; the refit of :func:`guess` and, with a user ``tol``, its
    polish (``L0.solve_guess``, ``L0._single``). ``GENERAL`` — the front end decodes the
    shifted window, from the warm state this call left as it was — where the window has a
    missing entry, is zero or lies beyond ``2**±rescale_exp``, there is no guess, the refit
    is not an explanation with at most ``q`` inconsistent rows per step (the search then
    runs), or a stack is not certified. With an answer: ``attack = r − Φx0``, ``attacked =
    |attack| > attack_tol`` (or ``ATTACK_RTOL · ‖r‖∞``), ``objective = ‖attack‖₁``, ``x_end =
    A^(T−1) x0`` and the warm state as ``StreamingDecoder._remember`` leaves it (both tracks
    at ``x0``).
    """
    n, m = PhiT.shape
    T, p, rescale_exp, q = si[0], si[1], si[2], si[3]
    within, max_iters, rounds = si[4], si[5], si[6]
    o_xs, o_a, o_pw, o_opt, nf, o_ws, o_bs, o_st = _step_layout(m, n)
    r = sf[:m]
    xs = sf[o_xs:o_a].reshape(2, n)
    At = sf[o_a:o_pw].reshape(n, n)
    PwT = sf[o_pw:o_opt].reshape(n, n)
    opts = sf[o_opt:nf]
    tol_user, l0_rtol, attack_tol, attack_rtol, cert, tiny = (
        opts[0], opts[1], opts[2], opts[3], opts[4], opts[5])
    schedule = opts[6:7]
    ws = si[o_ws:o_bs]
    starts = si[o_st : o_st + T]
    code, s = push_row(y, r, T, p, rescale_exp)
    if code != 0:
        return code, 0, 0, 0.0
    # the guess, in scratch: the warm state changes only with an answer. The track alone: l0
    # keeps the previous x0 only beside an equal track (both set by an answer, the previous
    # dropped by a failure), so where the track overflows, so does the previous x0
    g = np.empty(n)
    if ws[0] != 1 or not _propagate(At, xs[0], g):
        return GENERAL, 0, 0, 0.0
    limit = s * 2.0**rescale_exp  # (``_on_scale``: a guess beyond it would only overflow)
    for j in range(n):
        if not abs(g[j]) <= limit:
            return GENERAL, 0, 0, 0.0
    tol = tol_user if tol_user >= 0.0 else l0_rtol * max(s, tiny)
    x, x_end, attack, figs, attacked = answer_views(out, m, n)  # attack: Φx0, then r − Φx0
    clean = np.empty(m, np.bool_)
    counts = np.empty(2, np.int64)
    good, rows, AT, bt, R, Rinv, xn = _workspace(n, m)
    code, factored = _refit(PhiT, r, g, tol, schedule, max_iters, cert, starts, x, attack,
                            clean, counts, good, rows, AT, bt, R, Rinv, xn)
    if code != OK or counts[0] > q:
        return GENERAL, 0, 0, 0.0
    if within >= 0 and _polish(PhiT, r, tol, rounds, cert, starts, x, attack, clean, counts,
                               factored, rows, AT, bt, R, Rinv, xn) != OK:
        return GENERAL, 0, 0, 0.0
    atol = attack_tol if attack_tol >= 0.0 else attack_rtol * max(s, tiny)
    objective = 0.0
    for i in range(m):
        a = r[i] - attack[i]
        attack[i] = a
        attacked[i] = abs(a) > atol
        objective += abs(a)
    figs[FIG_GAP] = np.nan  # (l0 has no duality gap)
    figs[FIG_OBJECTIVE] = objective
    _predict(PwT, x, x_end)  # (an overflow is the answer's: infinite, as in the front end)
    ws[0] = 1
    ws[1] = 1
    ws[2] = 0
    ws[3] = 0
    for j in range(n):
        xs[0, j] = x[j]
        xs[1, j] = x[j]
    return OK, counts[0], counts[1], tol


@njit(cache=True)
def _propagate(At, x, out):
    """``out = A x`` (``At`` = Aᵀ); False when it overflowed (then it is no guess)."""
    _predict(At, x, out)
    for j in range(out.shape[0]):
        if not np.isfinite(out[j]):
            return False
    return True
