"""Feedback gains: discrete LQR, pole placement, and a gain designed for secure estimation.

All gains use the convention ``u = G x`` (closed loop ``A0 + B G``); python-control's ``lqr``,
``dlqr`` and ``place`` return ``K`` of ``u = −K x``, so ``G = −K``. Every design function takes
the plant as arrays or as a system (:class:`~secest.LTISystem` with ``B``, or a python-control
``StateSpace``).

- :mod:`.classic`: :func:`lqr`, :func:`place`, :func:`quadratic_cost`.
- :mod:`.poles`: :func:`reference_poles` (distinct positive real poles near a design's).
- :mod:`.eigenstructure`: the real-pole eigenstructure parametrisation and its derivatives.
- :mod:`.secure`: :func:`design_secure_gain` and its :class:`SecureDesign`.
"""

from .classic import DARE_RTOL, LQRResult, PlacementResult, lqr, place, quadratic_cost
from .poles import reference_poles
from .secure import BUDGET_RTOL, POLISH_MARGIN, SecureDesign, design_secure_gain

__all__ = [
    "BUDGET_RTOL",
    "DARE_RTOL",
    "LQRResult",
    "POLISH_MARGIN",
    "PlacementResult",
    "SecureDesign",
    "design_secure_gain",
    "lqr",
    "place",
    "quadratic_cost",
    "reference_poles",
]
