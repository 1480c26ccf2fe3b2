"""The l0 decoder's streaming update in one compiled call, where the warm start answers.

In a stream under Theorem 1 nearly every window is answered by the warm start (``l0-guess``:
the previous ``x0`` propagated and refitted on the rows it explains, polished with a user
``tol``), and the compiled refit is then a fraction of the update: the rest was the front end's
Python (the guess, its scale check, the method's checks, the result's flags and ``x_end``).
:class:`L0Step` does all of it in one call of
:func:`secest.decoders._numba_l0_step.stream_guess`, the update :meth:`L0.stepper
<secest.decoders.l0.L0.stepper>` hands ``StreamingDecoder`` (numba engine, Theorem 1, per-step
bound). A window the warm start does not answer (no guess, a guess that is no explanation, a
missing entry, a zero window or one far off scale, a stack the kernel cannot certify) is
handed back as ``GENERAL`` with the warm state untouched, and the front end decodes it as it
would have (the search): the answers are the front end's (tested equal, window by window; the
guess is propagated by the kernel's loop rather than numpy's product, the same to rounding,
and the refit's least squares does not depend on where it starts but through the rows it
selects).
"""

from __future__ import annotations

import numpy as np

from .._compiled import EntryPointCall
from ._numba_layout import answer_layout
from .base import StepAnswer
from .fast import StepOutcome
from .l0_tree import TINY

__all__ = ["L0Step", "single_message"]

_PATH = "l0-guess"
#: a stream's messages repeat (its counts and, with a user ``tol``, its tolerance): each step
#: keeps those it wrote, up to this many, rather than format the same text every window
_MESSAGES = 256


def single_message(total: int, worst: int, what: str, theorem: str | None, tol: float) -> str:
    """The message of an answer found under Theorem 1 (``L0._single`` and the step's)."""
    return (
        f"sparsest explanation: {total} attacked entries, at most {worst} per step, from "
        f"{what}; unique by Theorem 1 ({theorem}) up to the residual tolerance {tol:.3g}"
    )


class L0Step(EntryPointCall):
    """One ``StreamingDecoder.update`` of an l0 stream (no known inputs) in one compiled call.

    Owns the stream's state (``state``: views ``(Y, ws, xs, bs)``, the ring buffer and warm
    state ``StreamingDecoder`` uses) packed, with ``A``, the decoder's ``A^(T−1)``, the step
    starts and the thresholds, into two flat buffers. ``step(y)`` returns None when ``y`` has
    an infinite entry (nothing changed), the warm start's answer as a
    :data:`~secest.decoders.base.StepAnswer` (path ``l0-guess``), else a
    :class:`~secest.decoders.fast.StepOutcome` whose code is ``GENERAL``: the caller must
    decode the shifted window through the front end (see the module notes).
    """

    #: the kernel's code for a window the front end decodes (``_numba_l0_step.GENERAL``: this module
    #: imports no numba; a test checks they agree)
    GENERAL = -1

    __slots__ = ("state", "_run", "_kernel", "_args", "_size", "_m", "_theorem", "_messages")

    def __init__(self, method, A: np.ndarray, decoder, *, refit_iters: int, polish_rounds: int,
                 cert: float, l0_rtol: float) -> None:
        """``method``: the :class:`~secest.decoders.l0.L0` of the complete window (its ``q``,
        ``tol``, ``theorem``, Φᵀ and step starts); ``decoder``: the ``SecureDecoder`` (its
        ``attack_tol`` and ``window_end``); the limits and thresholds are the method's."""
        from . import _numba_l0_step as k
        from .secure import ATTACK_RTOL  # (the front end's threshold, as fast's step reads it)

        win = method.window
        T, p, n = win.horizon, win.n_sensors, win.n_states
        m = T * p
        o_xs, o_a, o_pw, o_opt, nf, o_ws, o_bs, o_st = k.step_layout(m, n)
        sf = np.zeros(nf)
        si = np.zeros(o_st + T, np.int64)
        sf[:m] = np.nan  # the ring buffer starts all NaN
        sf[o_a:o_pw] = np.asarray(A, dtype=float).T.ravel()
        sf[o_pw:o_opt] = decoder.window_end.power.T.ravel()
        sf[o_opt:nf] = (
            -1.0 if method.tol is None else method.tol, l0_rtol,
            -1.0 if decoder.attack_tol is None else float(decoder.attack_tol), ATTACK_RTOL,
            cert, TINY, 1.0,
        )
        within = method.q if method.tol is not None else -1  # polished with a user tol
        si[:o_ws] = (T, p, method.rescale_beyond, method.q, within, refit_iters, polish_rounds)
        si[o_st:] = method._starts64
        #: the stream's ring buffer and warm state (views into the packed buffers)
        self.state = (sf[:m].reshape(T, p), si[o_ws:o_bs], sf[o_xs:o_a].reshape(2, n),
                      si[o_bs:o_st])
        #: the compiled call: numba's dispatcher the first time, its entry point after
        #: (:class:`secest._compiled.EntryPointCall`; the row as CompiledStep's)
        self._kernel = k.stream_guess
        self._run = self._first_call
        self._args = (method._PhiT, sf, si)
        self._size = answer_layout(m, n)[-1]  # the answer's buffer: the result's arrays
        self._m = method  # whose decodes these are (as CompiledStep's)
        self._theorem = method.theorem
        #: (total, worst, tol) -> the answer's (path, message)
        self._messages: dict[tuple, tuple[str, str]] = {}

    def __call__(self, y: np.ndarray) -> StepAnswer | StepOutcome | None:
        out = np.empty(self._size)
        code, worst, total, tol = self._run(*self._args, y, out)
        if code < 0:
            return None if code != self.GENERAL else StepOutcome(code, None, False)
        # read-only before the views are taken: the result's arrays are born frozen
        out.setflags(False)
        key = (total, worst, tol)
        answer = self._messages.get(key)
        if answer is None:
            if len(self._messages) >= _MESSAGES:
                self._messages.clear()
            answer = self._messages[key] = (_PATH, single_message(
                total, worst, "the guessed x0 (refitted)", self._theorem, tol))
        return out, answer
