"""What a decoder returns: one ``DecodeResult`` per window, ``BatchDecodeResult`` for many."""

from __future__ import annotations

import enum
from dataclasses import dataclass

import numpy as np

from .._packed import by_init, packed_class
from .._validation import freeze_arrays

__all__ = ["DecodeStatus", "DecodeResult", "BatchDecodeResult", "SUCCESS_STATUSES",
           "PackedDecodeResult"]


class DecodeStatus(enum.StrEnum):
    """Outcome of decoding one window (compares equal to its string value)."""

    #: The answer is the certified optimum of the method's program (for l1 methods: primal and
    #: dual feasible with zero gap to tolerance; for ``l0``: the unique sparsest explanation).
    OPTIMAL = "optimal"
    #: An iterative heuristic (``irl1``, ``group``) converged; no optimality claim is made.
    CONVERGED = "converged"
    #: ``l0``: more than one sparsest explanation fits the window; x0 is not identifiable.
    NOT_UNIQUE = "not_unique"
    #: ``l0``: no x0 explains the window within the residual tolerance and the attack bound.
    NO_EXPLANATION = "no_explanation"
    #: The window's rows (after dropping missing entries) do not determine x0: rank(Φ) < n.
    UNOBSERVABLE = "unobservable"
    #: The solver stopped without an optimal answer (iteration limit, numerical trouble).
    SOLVER_FAILED = "solver_failed"
    #: The solver returned an answer that failed secest's own optimality check.
    UNCERTIFIED = "uncertified"
    #: An iterative heuristic hit its iteration limit.
    MAX_ITER = "max_iter"


SUCCESS_STATUSES = frozenset({DecodeStatus.OPTIMAL, DecodeStatus.CONVERGED})


@dataclass(frozen=True)
class DecodeResult:
    """The decoded window.

    Attributes
    ----------
    x0 : ndarray, shape (n_states,)
        Estimated state at the first step of the window. All NaN when ``status`` is
        ``unobservable`` or ``solver_failed`` (and, for ``l0``, ``not_unique`` or
        ``no_explanation``): there is no
        estimate then, and ``attack`` is zero; check ``success`` before using ``x0``.
    x_end : ndarray, shape (n_states,)
        The decoded state at the window's newest step, ``x(T−1) = A^(T−1) x0 +
        Σ_{j<T−1} A^(T−2−j) B u(j)`` with the window's known inputs: the secure estimate of
        the current state. Computed once, by the decoder that built the result, with its
        ``window_end`` map. NaN where ``x0`` is; infinite where it overflows float64.
    attack : ndarray, shape (T, n_sensors)
        Estimated attack ``Ê = Y − ΓU − Φ x0`` (reshaped); zero at missing entries.
    attacked : ndarray of bool, shape (T, n_sensors)
        Entries judged attacked: ``|Ê| > attack_tol`` (see ``SecureDecoder``).
    objective : float
        ``‖Ê‖₁``.
    success : bool
        Whether ``status`` is ``optimal`` or ``converged``.
    status : DecodeStatus
    message : str
        Human-readable account of the status, with the certificate's figures.
    method : str
        The method that was asked for.
    path : str
        What actually produced the answer (e.g. ``"highs-dual"``, ``"warm-basis"``,
        ``"highs-fallback"``).
    missing : ndarray of bool, shape (T, n_sensors)
        Entries that were NaN in the input and left out of the program.
    gap : float
        Relative duality gap of the certificate (NaN when the method has none).
    """

    x0: np.ndarray
    x_end: np.ndarray
    attack: np.ndarray
    attacked: np.ndarray
    objective: float
    success: bool
    status: DecodeStatus
    message: str
    method: str
    path: str
    missing: np.ndarray
    gap: float = float("nan")

    def __post_init__(self) -> None:
        freeze_arrays(self, "x0", "x_end", "attack", "attacked", "missing")

    __reduce__ = by_init  # pickle, copy: rebuilt by __init__, its arrays read-only (as a packed
    # record's are)

    @property
    def last_attack(self) -> np.ndarray:
        """``ê(T−1)``: the attack estimate at the newest step (what Algorithm 1 subtracts)."""
        return self.attack[-1]

    @property
    def last_attacked(self) -> np.ndarray:
        """``attacked[-1]``: the entries judged attacked at the newest step (what a filter
        drops)."""
        return self.attacked[-1]


_BOOL = np.dtype(np.bool_)

# how a PackedDecodeResult makes each field from its source ``(answer, fixed)``: the step's
# StepAnswer ``(out, (path, message))``, ``out`` its read-only answer buffer
# (:func:`secest.decoders._numba_layout.answer_layout`), and the decoder's fixed fields
# (``SecureDecoder._step_fields``: the method, the shared ``missing``, then where ``out`` holds
# x0, x_end, the attack, its shape (T, p), the gap, ‖Ê‖₁, and the flags: which bytes of it, one
# a flag, and which hold the newest step's)
_MAKE = {
    "x0": lambda s: s[0][0][s[1][2]],
    "x_end": lambda s: s[0][0][s[1][3]],
    "attack": lambda s: s[0][0][s[1][4]].reshape(s[1][5]),
    "attacked": lambda s: s[0][0].view(_BOOL)[s[1][8]].reshape(s[1][5]),
    "objective": lambda s: s[0][0].item(s[1][7]),  # (‖Ê‖₁ as both steps write it)
    "message": lambda s: s[0][1][1],
    "method": lambda s: s[1][0],
    "path": lambda s: s[0][1][0],
    "missing": lambda s: s[1][1],
    "gap": lambda s: s[0][0].item(s[1][6]),
}

PackedDecodeResult = packed_class(DecodeResult, _MAKE, constants={
    "success": True, "status": DecodeStatus.OPTIMAL}, name="PackedDecodeResult", doc="""
    A :class:`DecodeResult` of a compiled streaming step (a certified optimum), made with one
    write: its source (the step's :data:`~secest.decoders.base.StepAnswer` and the decoder's
    fixed fields) waits until a field is read, which makes that field alone (the arrays are
    views of the step's read-only output buffer, read-only before any view was taken);
    printing, comparing, pickling or copying it makes the rest and turns it into a plain
    ``DecodeResult`` (:mod:`secest._packed`). Made only by :meth:`SecureDecoder.result
    <secest.decoders.secure.SecureDecoder.result>` (a stream's result is often not read, or in
    part: a filter reads a few fields, a monitor the status).""")


def _last_attacked(self) -> np.ndarray:
    try:
        (out, _), fixed = self._source
    except AttributeError:  # filled meanwhile (another thread), as a packed field falls back
        return self.attacked[-1]
    return out.view(_BOOL)[fixed[9]]  # (attacked[-1] without the whole (T, p) view first)


PackedDecodeResult.last_attacked = property(_last_attacked, doc=DecodeResult.last_attacked.__doc__)


@dataclass(frozen=True, slots=True)
class BatchDecodeResult:
    """Many windows decoded at once; axis 0 indexes the window.

    Attributes
    ----------
    x0 : ndarray, shape (N, n_states)
        Row ``i`` is all NaN when ``status[i]`` is not a success with an estimate (see
        :class:`DecodeResult`).
    x_end : ndarray, shape (N, n_states)
        Each window's decoded state at its newest step (see :class:`DecodeResult`).
    attack : ndarray, shape (N, T, n_sensors)
    attacked : ndarray of bool, shape (N, T, n_sensors)
    objective : ndarray, shape (N,)
    success : ndarray of bool, shape (N,)
    status : tuple of DecodeStatus, length N
    path : tuple of str, length N
    method : str
    """

    x0: np.ndarray
    x_end: np.ndarray
    attack: np.ndarray
    attacked: np.ndarray
    objective: np.ndarray
    success: np.ndarray
    status: tuple[DecodeStatus, ...]
    path: tuple[str, ...]
    method: str

    def __post_init__(self) -> None:
        freeze_arrays(self, "x0", "x_end", "attack", "attacked", "objective", "success")

    def __len__(self) -> int:
        return self.x0.shape[0]
