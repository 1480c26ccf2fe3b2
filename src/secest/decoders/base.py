"""The one interface every decoding method implements, and the registry of methods.

A method is prepared once per window shape (``Window``: the observed rows of Φ) and then solves
``min ‖r − Φ x‖`` -type programs for many residual vectors ``r = vec(Y − ΓU)``. The public front
end, :class:`secest.SecureDecoder`, validates input, handles missing entries and known inputs,
and turns a method's ``Solution`` into a :class:`DecodeResult`.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from .result import DecodeStatus

__all__ = ["Window", "Solution", "Method", "METHODS", "register_method", "solver_failed"]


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
class Solution:
    """A method's answer on the observed rows (internal; the front end builds the result).

    ``attack`` is ``None`` when it is ``r − Φ x0`` by construction (LAD-type methods).
    """

    x0: np.ndarray
    status: DecodeStatus
    message: str
    path: str
    attack: np.ndarray | None = None
    gap: float = float("nan")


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


class Method(ABC):
    """A decoding method: prepared once for a ``Window``, then ``solve``\\ d for many ``r``.

    Subclasses set ``name`` (the string users pass as ``method=``) and ``exact_l1`` (True when
    answers are certified optima of the l1 program, so all such methods must agree).
    """

    name: ClassVar[str]
    exact_l1: ClassVar[bool] = False
    #: options a user may pass through ``SecureDecoder(..., **options)``
    options: ClassVar[tuple[str, ...]] = ()

    def __init__(self, window: Window, **options: object) -> None:
        self.window = window

    @abstractmethod
    def solve(self, r: np.ndarray) -> Solution:
        """Decode one residual vector ``r`` (length ``len(window.rows)``)."""

    def solve_many(self, R: np.ndarray) -> list[Solution]:
        """Decode rows of ``R`` (N, len(rows)); methods override this to vectorise."""
        return [self.solve(r) for r in R]


METHODS: dict[str, type[Method]] = {}


def register_method(cls: type[Method]) -> type[Method]:
    """Class decorator adding ``cls`` to ``METHODS`` under ``cls.name``."""
    METHODS[cls.name] = cls
    return cls
