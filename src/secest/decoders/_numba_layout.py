"""Where each array sits in the flat buffers the compiled streaming step takes (pure Python).

:func:`secest.decoders._numba_stream.stream_step` takes a few flat buffers, not one argument an
array, because numba's dispatch costs time for every argument. Their layouts are written here
once: :class:`~secest.decoders.fast.FastLAD` (the prepared buffer), ``CompiledStep`` (the
stream's state) and the compiled step (the same functions compiled) all read them from here.
Plain Python, so that the numpy engine needs no numba.
"""

from __future__ import annotations

#: the int state's header: T, p, rescale_exp, n
INT_HEAD = 4


def prep_layout(m: int, n: int) -> tuple[int, int, int, int, int, int]:
    """The method's prepared buffer for m rows, n columns: Φ (m × n) from 0, then Φᵀ (n × m),
    the perturbation (m), ``fopt`` (3: zero_rtol, bound_tol, cert_rtol), the column scale and
    the rows' inverse norms (m).

    Returns the offsets ``(PhiT, perturb, fopt, col_scale, rinv)`` and the length.
    """
    o_phit = m * n
    o_pert = 2 * m * n
    o_fopt = o_pert + m
    o_cs = o_fopt + 3
    o_rinv = o_cs + 1
    return o_phit, o_pert, o_fopt, o_cs, o_rinv, o_rinv + m


def float_state_layout(m: int, n: int) -> tuple[int, int, int, int, int, int]:
    """A stream's float state: the ring buffer (m = T·p) from 0, then ``xs`` (2 × n: the
    exact-fit track's x0, the previous x0), A (n × n), ``A^(T−1)`` (n × n: the decoder's
    ``window_end.power``, for ``x_end``), ``tol_abs``, ``tol_rel`` and the witness w (m).

    Returns the offsets ``(xs, A, power, tol, w)`` and the length.
    """
    o_xs = m
    o_a = o_xs + 2 * n
    o_pw = o_a + n * n
    o_tol = o_pw + n * n
    o_w = o_tol + 2
    return o_xs, o_a, o_pw, o_tol, o_w, o_w + m


#: where an answer's figures (:func:`answer_layout`) hold its duality gap and ``‖Ê‖₁``
FIG_GAP, FIG_OBJECTIVE = 3, 4


def answer_layout(m: int, n: int) -> tuple[int, int, int, int, int]:
    """A compiled streaming step's answer (``fast``'s and ``l0``'s: its one output buffer,
    whose views are the result's arrays): ``x0`` (n) from 0, ``x_end`` (n), the attack (m =
    T·p), the certificate's figures (6: the window kernel's, the gap at ``FIG_GAP`` and
    ``‖Ê‖₁`` at ``FIG_OBJECTIVE``), then the ``attacked`` flags, one byte each (m bytes, in
    ⌈m/8⌉ floats).

    Returns the offsets ``(x_end, attack, figs, flags)`` and the length (in floats).
    """
    o_xe = n
    o_at = 2 * n
    o_figs = o_at + m
    o_flags = o_figs + 6
    return o_xe, o_at, o_figs, o_flags, o_flags + (m + 7) // 8


def int_state_layout(n: int) -> tuple[int, int, int, int, int]:
    """A stream's int state: the header (T, p, rescale_exp, n) from 0, then ``ws`` (4: have the
    track, have the previous x0, it was a generic vertex, its basis is known), ``bs`` (n: that
    vertex's basis), the basis of this window (n) and the start's candidates (n: that basis
    one step on).

    Returns the offsets ``(ws, bs, basis, pref)`` and the length.
    """
    o_ws = INT_HEAD
    o_bs = o_ws + 4
    o_basis = o_bs + n
    o_pref = o_basis + n
    return o_ws, o_bs, o_basis, o_pref, o_pref + n
