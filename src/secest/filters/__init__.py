"""Kalman filters: the plain time-varying filter, an innovation-gated one, and KF+SE.

``kalman`` holds :class:`KalmanFilter` (filterpy's ``predict`` / ``update`` split), ``gated``
:class:`GatedKalmanFilter`; ``secure`` holds :class:`SecureKalmanFilter`, built on their
predict / update behind one secure decoder; ``fusion`` what it does with a decoded window beyond
``ê(k)`` (the window fit, the fusion of exact windows); ``records`` the :class:`Estimate` /
:class:`FilterTrace` they return; ``steady`` the Riccati steady state; ``batch`` a run over a
whole record. All share the streaming interface ``step(y, u) -> Estimate`` and the batch
convenience ``filter(Ys, Us) -> FilterTrace``.
"""

from .._validation import PSD_RTOL, SYMMETRY_RTOL, as_covariance  # noqa: F401 - re-exported
from .gated import DEFAULT_GATE, GatedKalmanFilter
from .kalman import KalmanFilter
from .records import Estimate, FilterTrace, SteadyState
from .secure import ATTACK_SIGMAS, CORRECTIONS, SecureKalmanFilter

__all__ = [
    "ATTACK_SIGMAS",
    "CORRECTIONS",
    "DEFAULT_GATE",
    "Estimate",
    "FilterTrace",
    "GatedKalmanFilter",
    "KalmanFilter",
    "SecureKalmanFilter",
    "SteadyState",
    "as_covariance",
]
