"""What a decoder returns: one ``DecodeResult`` per window, ``BatchDecodeResult`` for many."""

from __future__ import annotations

import enum
from dataclasses import dataclass

import numpy as np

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


@dataclass(frozen=True, slots=True)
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

    @property
    def last_attack(self) -> np.ndarray:
        """``ê(T−1)``: the attack estimate at the newest step (what Algorithm 1 subtracts)."""
        return self.attack[-1]


_SLOT = {name: DecodeResult.__dict__[name] for name in DecodeResult.__dataclass_fields__}
_source = _SLOT["x0"].__get__  # a packed result keeps its source in x0's slot until filled
(_set_x0, _set_x_end, _set_attack, _set_attacked, _set_objective, _set_success, _set_status,
 _set_message, _set_method, _set_path, _set_missing, _set_gap) = (
    _SLOT[name].__set__ for name in (
        "x0", "x_end", "attack", "attacked", "objective", "success", "status", "message",
        "method", "path", "missing", "gap"))
_set_class = object.__setattr__  # (past the frozen __setattr__)


class _Field:
    """A field of a :class:`PackedDecodeResult`: reading any fills them all (see there)."""

    __slots__ = ("get",)

    def __init__(self, name: str) -> None:
        self.get = _SLOT[name].__get__

    def __get__(self, obj, cls=None):
        if obj is None:
            return self
        _fill(obj)
        return self.get(obj)


class PackedDecodeResult(DecodeResult):
    """A :class:`DecodeResult` of a compiled streaming step, made with one slot write: its
    source (the step's :class:`~secest.decoders.base.StepAnswer` and the decoder's fixed
    fields) waits in a slot until a field is first read (or the result is printed, compared,
    pickled or copied), which sets every field — the arrays as views of the step's read-only
    output buffer — and turns the object into a plain ``DecodeResult`` (the same layout: no
    slot of its own), so that later reads cost nothing more. Made only by
    :meth:`SecureDecoder.result <secest.decoders.secure.SecureDecoder.result>` (a stream's
    result is often not read: a filter reads some fields, a monitor the status)."""

    __slots__ = ()

    def __repr__(self) -> str:
        _fill(self)
        return repr(self)

    def __eq__(self, other: object) -> bool:
        _fill(self)
        return self == other

    def __hash__(self) -> int:
        _fill(self)
        return hash(self)

    def __reduce_ex__(self, protocol):
        _fill(self)
        return self.__reduce_ex__(protocol)


for _name in _SLOT:
    setattr(PackedDecodeResult, _name, _Field(_name))
_OPTIMAL = DecodeStatus.OPTIMAL


def _fill(obj: DecodeResult) -> None:
    """Every field of a :class:`PackedDecodeResult` from its source; it is then a plain
    :class:`DecodeResult` (a no-op on one already filled, whose class is that)."""
    if obj.__class__ is not PackedDecodeResult:
        return
    answer, (method, missing, n, n2, shape) = _source(obj)
    _, out, attacked, path, gap, objective, message = answer
    attack = out[n2:].reshape(shape)
    if objective != objective:  # NaN: not computed by the step (‖Ê‖₁, infinite on overflow)
        with np.errstate(over="ignore"):
            objective = float(np.abs(attack).sum())
    _set_x0(obj, out[:n])
    _set_x_end(obj, out[n:n2])
    _set_attack(obj, attack)
    _set_attacked(obj, attacked.reshape(shape))
    _set_objective(obj, objective)
    _set_success(obj, True)
    _set_status(obj, _OPTIMAL)
    _set_message(obj, message)
    _set_method(obj, method)
    _set_path(obj, path)
    _set_missing(obj, missing)
    _set_gap(obj, gap)
    _set_class(obj, "__class__", DecodeResult)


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
