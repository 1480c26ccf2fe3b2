"""What the two HiGHS-backed exact methods share: one LP per window, then its answer certified.

:class:`HighsProgram` runs scipy's ``linprog`` (HiGHS) on the program a subclass builds, turns a
solver failure into a ``solver_failed`` answer, reads ``(x0, Ê, w)`` back through the subclass,
and sets the status from the l1 certificate (:func:`~secest.decoders.certificate.certify_l1`):
optimal when it passes, uncertified otherwise — never a silent wrong answer.
"""

from __future__ import annotations

from abc import abstractmethod
from typing import ClassVar

import numpy as np
from scipy.optimize import OptimizeResult

from .base import Guess, Method, Solution, solver_failed
from .certificate import certify_l1
from .result import DecodeStatus

__all__ = ["HighsProgram"]


class HighsProgram(Method):
    """An exact l1 method that is one HiGHS LP a window (``lad``, ``qr-lp``)."""

    exact_l1 = True
    rescale_beyond = 16  # HiGHS's feasibility tolerances are absolute (1e-7)
    #: ``Solution.path`` of this method's answers
    path: ClassVar[str]

    @abstractmethod
    def _linprog(self, r: np.ndarray) -> OptimizeResult:
        """HiGHS on this method's program for the residual vector ``r``."""

    @abstractmethod
    def _read(
        self, r: np.ndarray, res: OptimizeResult
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(x0, Ê, w)`` from HiGHS's optimum: the estimate, the attack, the dual witness."""

    def solve(self, r: np.ndarray, guess: Guess | None = None) -> Solution:
        res = self._linprog(r)
        if res.status != 0 or res.x is None:
            message = f"HiGHS status {res.status}: {res.message}"
            return solver_failed(self.window, r.size, message, self.path)
        x0, attack, w = self._read(r, res)
        cert = certify_l1(self.window.Phi, r, x0, attack, w)
        return Solution(
            x0=x0,
            status=DecodeStatus.OPTIMAL if cert.ok else DecodeStatus.UNCERTIFIED,
            message=cert.message,
            path=self.path,
            attack=attack,
            gap=cert.gap,
        )
