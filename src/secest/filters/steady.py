"""The filter's limit for constant, complete measurements: the steady state of the Riccati
equation (:meth:`KalmanFilter.steady_state`, :meth:`SecureKalmanFilter.steady_state`)."""

from __future__ import annotations

import numpy as np
from scipy.linalg import cho_factor, cho_solve, solve_discrete_are

from .._validation import InputError
from ..systems import LTISystem
from .records import SteadyState

__all__ = ["steady_state"]


def steady_state(system: LTISystem, Q: np.ndarray, R: np.ndarray) -> SteadyState:
    """Steady-state gain and covariances of the filter ``(system, Q, R)`` from the discrete
    algebraic Riccati equation (``Q``, ``R`` checked matrices).

    Raises
    ------
    InputError
        If the DARE has no stabilising solution (``(A, C)`` not detectable, or ``(A, Q^½)``
        with an unreachable mode on the unit circle).
    """
    A, C = system.A, system.C
    try:
        # P⁻ = A P⁻ Aᵀ − A P⁻ Cᵀ (C P⁻ Cᵀ + R)⁻¹ C P⁻ Aᵀ + Q   (the filter DARE = dual of LQR)
        P_prior = solve_discrete_are(A.T, C.T, Q, R)
    except (np.linalg.LinAlgError, ValueError) as err:
        raise InputError(
            f"the filter's Riccati equation has no stabilising solution ({err}); expected "
            "(A, C) detectable and no unreachable mode of (A, Q) on the unit circle"
        ) from err
    P_prior = 0.5 * (P_prior + P_prior.T)
    S = C @ P_prior @ C.T + R  # S = C P⁻ Cᵀ + R
    K = cho_solve(cho_factor(S), C @ P_prior).T  # K = P⁻ Cᵀ S⁻¹
    I_KC = np.eye(system.n_states) - K @ C
    P = I_KC @ P_prior @ I_KC.T + K @ R @ K.T  # Joseph form
    return SteadyState(gain=K, P_prior=P_prior, P=0.5 * (P + P.T))
