"""The innovation-gated Kalman filter (PX4 EKF2's per-measurement test): the baseline a secure
filter is compared with, and the gate :class:`SecureKalmanFilter` applies by default."""

from __future__ import annotations

from .._validation import as_positive_float
from ..systems import LTISystem
from .kalman import KalmanFilter

__all__ = ["DEFAULT_GATE", "GatedKalmanFilter"]

#: Default innovation gate in standard deviations (PX4 EKF2's default GPS position gate).
DEFAULT_GATE = 5.0


class GatedKalmanFilter(KalmanFilter):
    """Kalman filter that drops measurements whose normalised innovation exceeds a gate.

    Sensor ``i`` is rejected at step ``k`` when ``|ν_i| / sqrt(S_ii) > gate``, with ``S`` the
    innovation covariance of the sensors that reported; the update then uses the others.
    This is the per-measurement innovation test of PX4's EKF2 (test ratio
    ``ν² / (gate² S) > 1``; its GPS position gate defaults to 5 σ).

    Parameters
    ----------
    system, Q, R, x0, P0
        As for :class:`KalmanFilter`.
    gate : float, optional
        Gate in standard deviations; default ``DEFAULT_GATE`` (5).

    Raises
    ------
    InputError
        As for :class:`KalmanFilter`, and if ``gate`` is not a positive number.

    Notes
    -----
    The gate rejects outliers (a spike, a jump), not slow drifts: a ramp that grows by less
    than a gate's width per step pulls the estimate along with it, each innovation staying
    inside the gate. That is the known weakness of innovation gating that PX4 users meet with
    slowly drifting GPS spoofing. PX4 also resets to the measurement after a rejection timeout;
    this filter does not.
    """

    def __init__(self, system: LTISystem, Q: object, R: object, *, x0: object = None,
                 P0: object = None, gate: float = DEFAULT_GATE) -> None:
        self.gate = as_positive_float("gate", gate)
        super().__init__(system, Q, R, x0=x0, P0=P0)
