"""What the l0 decoder's searches share: an explanation of a window, the refit schedule that
verifies one, and the result of a window no explanation decides.

Used by :mod:`secest.decoders.l0` (the per-step search) and :mod:`secest.decoders.l0_budget`
(the window-budget search); it imports neither.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .base import Solution
from .result import DecodeStatus

__all__ = ["REFIT_SCHEDULE", "Explanation", "failed_solution"]

#: Thresholds of the refit, in multiples of ``tol`` (the last one repeats until the set settles).
REFIT_SCHEDULE = (25.0, 8.0, 3.0, 1.0)


@dataclass(frozen=True, slots=True)
class Explanation:
    """An ``x0`` with at most ``level`` inconsistent rows per step (internal)."""

    x: np.ndarray
    pred: np.ndarray  # Φ x
    clean: np.ndarray  # bool per row: |r − Φx| ≤ tol
    worst: int  # most inconsistent rows at one step
    total: int  # inconsistent rows in all


def failed_solution(n: int, r: np.ndarray, status: DecodeStatus, message: str) -> Solution:
    """No ``x0``: NaN state, zero attack, ``status`` and ``message`` saying why."""
    return Solution(
        x0=np.full(n, np.nan), status=status, message=message, path="l0", attack=np.zeros(r.size)
    )
