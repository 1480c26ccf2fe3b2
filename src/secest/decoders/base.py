"""The one interface every decoding method implements, and the registry of methods.

A method is prepared once per window shape (``Window``: the observed rows of Φ) and then solves
``min ‖r − Φ x‖`` -type programs for many residual vectors ``r = vec(Y − ΓU)``. What a method can
do beyond ``solve(r)`` it declares in class attributes, and front ends use nothing else:

``warm_start``
    ``solve(r, guess)`` uses a :class:`Guess` from the previous window (``StreamingDecoder``
    builds it from the previous :class:`Solution`'s ``x0``, ``basis`` and ``fitted``).
``batch``
    ``solve_batch(R)`` decodes many residual vectors at once faster than one by one.
``stepper``
    A method may offer a compiled streaming update (ring buffer, guess, decode, warm state and
    flags in one call); ``StreamingDecoder`` uses it where it applies.
``scale_free``
    The answer for ``c·r`` is ``c`` times the answer for ``r`` (every tolerance relative to the
    data's scale): the front end then solves ``r / ‖r‖∞``, so no method meets 1e-300 or 1e300.

The public front end, :class:`secest.SecureDecoder`, validates input, handles missing entries
and known inputs, and turns a method's ``Solution`` into a :class:`DecodeResult`.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from .result import DecodeStatus

__all__ = [
    "Window", "Guess", "Solution", "StepAnswer", "BatchSolution", "Method", "METHODS",
    "register_method", "solver_failed", "next_rows",
]


@dataclass(frozen=True, slots=True)
class Window:
    """The decoding problem's fixed part: the observed rows of Φ for a window.

    Attributes
    ----------
    Phi : ndarray, shape (len(rows), n_states)
        Rows of the stacked observability matrix that were observed (not NaN).
    rows : ndarray of int
        Their indices into the full ``horizon * n_sensors`` stack (row ``k*p + i`` is sensor
        ``i`` at step ``k``).
    horizon, n_sensors : int
    """

    Phi: np.ndarray
    rows: np.ndarray
    horizon: int
    n_sensors: int

    @property
    def n_states(self) -> int:
        return self.Phi.shape[1]

    @property
    def steps(self) -> np.ndarray:
        """Time step of each observed row."""
        return self.rows // self.n_sensors

    @property
    def sensors(self) -> np.ndarray:
        """Sensor index of each observed row."""
        return self.rows % self.n_sensors


@dataclass(frozen=True, slots=True)
class Guess:
    """What a warm-started method may use from the previous window; it only steers the search.

    Attributes
    ----------
    x0 : ndarray, shape (n_states,), optional
        A predicted ``x0`` expected to fit many rows exactly (the last exact fit, propagated).
    x_alt : ndarray, shape (n_states,), optional
        The previous window's ``x0`` when that was a generic vertex, propagated: the rows
        nearest it (distance from each row's hyperplane) are a start basis for a simplex.
    basis : ndarray of int, optional
        Rows of this window (indices into ``Window.rows``) a start basis takes first: the
        previous window's optimal basis one step on, and the rows of the step that entered.
    """

    x0: np.ndarray | None = None
    x_alt: np.ndarray | None = None
    basis: np.ndarray | None = None


def next_rows(basis: np.ndarray, block: int) -> np.ndarray:
    """The start-basis candidates of the next window from this window's optimal ``basis``:
    its rows one step on (``b − block`` for ``b ≥ block``; the first step's rows leave). The
    step that enters is not among them: offered first, its attacked rows took places in the
    start that the window's best-scored rows fill better (18.03 → 17.44 pivots a simplex window
    without them: docs/performance.md, "The start's candidates")."""
    return (basis[basis >= block] - block).astype(np.int64)


@dataclass(frozen=True, slots=True)
class Solution:
    """A method's answer on the observed rows (internal; the front end builds the result).

    ``attack`` is ``None`` when it is ``r − Φ x0`` by construction. ``basis`` (indices into the
    window's rows) and ``fitted`` (rows fitted exactly; −1 when not counted) are what a
    warm-started method reports for the next window's :class:`Guess`; ``objective`` is
    ``‖attack‖₁`` when the method computed it (NaN otherwise).
    """

    x0: np.ndarray
    status: DecodeStatus
    message: str
    path: str
    attack: np.ndarray | None = None
    gap: float = float("nan")
    basis: np.ndarray | None = None
    fitted: int = -1
    objective: float = float("nan")
    #: ``|attack| > threshold`` when a compiled step computed it with the front end's threshold
    attacked: np.ndarray | None = None
    #: ``x0`` carried to the window's newest step, when a compiled step computed it with the
    #: decoder's ``window_end`` (no known inputs)
    x_end: np.ndarray | None = None


#: A compiled streaming step's certified answer as its call wrote it (internal, the stepped
#: path's ``Solution``): the plain tuple ``(out, (path, message))``, the cheapest record Python
#: builds (its class tells it from a ``StepOutcome`` or None). ``out`` is the call's read-only
#: output buffer (:func:`secest.decoders._numba_layout.answer_layout`): ``x0`` (n), ``x_end``
#: (n: ``x0`` carried by the decoder's ``window_end``), the attack (``T·p``, a complete
#: window's), the figures (the gap, ``‖Ê‖₁``) and the ``attacked`` flags with the front end's
#: threshold, one byte each; the status is ``OPTIMAL``. :meth:`SecureDecoder.result
#: <secest.decoders.secure.SecureDecoder.result>` makes of it a ``PackedDecodeResult`` whose
#: fields are made when read (views of the buffer), with nothing re-validated and no
#: ``Solution`` between.
StepAnswer = tuple


@dataclass(frozen=True, slots=True)
class BatchSolution:
    """Many windows' answers on the same rows (axis 0 indexes the window)."""

    x0: np.ndarray
    attack: np.ndarray
    status: tuple[DecodeStatus, ...]
    path: tuple[str, ...]
    message: tuple[str, ...]
    gap: np.ndarray
    #: ``‖attack_i‖₁`` per window when the method computed it (None: the front end does)
    objective: np.ndarray | None = None

    @classmethod
    def stack(cls, Phi: np.ndarray, R: np.ndarray, sols: list[Solution]) -> BatchSolution:
        """Single answers for the rows of ``R`` as one batch (attack ``r − Φx0`` where None)."""
        N, rows = R.shape
        X = np.array([s.x0 for s in sols], dtype=float).reshape(N, Phi.shape[1])
        E = np.empty((N, rows))
        for i, s in enumerate(sols):
            E[i] = s.attack if s.attack is not None else R[i] - Phi @ s.x0
        return cls(X, E, tuple(s.status for s in sols), tuple(s.path for s in sols),
                   tuple(s.message for s in sols), np.array([s.gap for s in sols], dtype=float))


def solver_failed(window: Window, n_rows: int, message: str, path: str) -> Solution:
    """The answer of a method whose solver found no optimum: ``x0`` all NaN, no attack
    estimated (zeros on the ``n_rows`` observed rows), status ``SOLVER_FAILED``."""
    return Solution(
        x0=np.full(window.n_states, np.nan),
        status=DecodeStatus.SOLVER_FAILED,
        message=message,
        path=path,
        attack=np.zeros(n_rows),
    )


#: Data whose largest entry is outside ``2**±RESCALE_EXP`` is scaled by a power of two (exact)
#: before a ``scale_free`` method sees it: inside, such scaling changes no bit of the answer.
RESCALE_EXP = 64


class Method(ABC):
    """A decoding method: prepared once for a ``Window``, then ``solve``\\ d for many ``r``.

    Subclasses set ``name`` (the string users pass as ``method=``), ``exact_l1`` (True when
    answers are certified optima of the l1 program, so all such methods must agree), and the
    capabilities ``warm_start``, ``batch`` and ``scale_free`` (see the module notes).
    """

    name: ClassVar[str]
    exact_l1: ClassVar[bool] = False
    #: options a user may pass through ``SecureDecoder(..., **options)``
    options: ClassVar[tuple[str, ...]] = ()
    #: ``solve(r, guess)`` uses the guess (others ignore it)
    warm_start: ClassVar[bool] = False
    #: ``solve_batch`` is vectorised (others loop over ``solve``)
    batch: ClassVar[bool] = False
    #: the answer scales with ``r``: the front end solves ``r / ‖r‖∞`` (a method whose options
    #: hold absolute tolerances says False, for an instance, as a property)
    scale_free: bool = True
    #: a scale-free method is handed data rescaled by a power of two when its largest entry is
    #: outside ``2**±rescale_beyond``; HiGHS's tolerances are absolute, so the HiGHS-backed
    #: methods ask for a narrower band than the default
    rescale_beyond: ClassVar[int] = RESCALE_EXP

    def __init__(self, window: Window, **options: object) -> None:
        self.window = window

    @abstractmethod
    def solve(self, r: np.ndarray, guess: Guess | None = None) -> Solution:
        """Decode one residual vector ``r`` (length ``len(window.rows)``)."""

    def solve_batch(self, R: np.ndarray) -> BatchSolution:
        """Decode the rows of ``R`` (N, len(rows)); ``batch`` methods vectorise this."""
        return BatchSolution.stack(self.window.Phi, R, [self.solve(r) for r in R])

    def stepper(self, A: np.ndarray, decoder: object) -> object | None:
        """A compiled streaming update for this (complete) window of a system ``x⁺ = A x``
        without known inputs, or None (the default: ``StreamingDecoder`` then goes through
        ``decoder``'s front end). The step holds the stream's ring buffer and warm state
        (``step.state = (Y, ws, xs, bs)``); ``step(y)`` does in one call what
        ``StreamingDecoder.update`` does for a finite row and returns its certified answer (a
        :data:`StepAnswer`), a ``StepOutcome``
        where it did not answer itself (``GENERAL``: the front end decodes the shifted window;
        HiGHS's fallback), or None for a row with an infinite entry (nothing changed); see
        :class:`secest.decoders.fast.CompiledStep` and :class:`secest.decoders.l0_step.L0Step`.
        """
        return None


METHODS: dict[str, type[Method]] = {}


def register_method(cls: type[Method]) -> type[Method]:
    """Class decorator adding ``cls`` to ``METHODS`` under ``cls.name``."""
    METHODS[cls.name] = cls
    return cls
