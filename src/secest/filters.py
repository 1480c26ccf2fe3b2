"""Kalman filters: the plain time-varying filter, an innovation-gated one, and KF+SE.

``SecureKalmanFilter`` is Algorithm 1 of the paper: a secure decoder over the last ``T``
measurements estimates the attack at the newest step, which is removed from the measurement
before an ordinary Kalman update. All three filters share the streaming interface
``step(y, u) -> Estimate`` and the batch convenience ``filter(Ys, Us) -> FilterTrace``.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from scipy.linalg import cho_factor, cho_solve, solve_discrete_are

from ._validation import (  # noqa: F401 - SYMMETRY_RTOL, PSD_RTOL re-exported with as_covariance
    PSD_RTOL,
    SYMMETRY_RTOL,
    InputError,
    as_array,
    as_covariance,
    as_positive_float,
    freeze_arrays,
)
from ._validation import as_float_array as _as_float_array
from .decoders import DEFAULT_METHOD, DecodeResult, StreamingDecoder
from .systems import LTISystem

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

#: Default innovation gate in standard deviations (PX4 EKF2's default GPS position gate).
DEFAULT_GATE = 5.0
#: Default threshold of :class:`SecureKalmanFilter`: ``|ê_i(k)| > ATTACK_SIGMAS · sqrt(R_ii)``
#: flags sensor ``i`` as attacked at step ``k``.
ATTACK_SIGMAS = 4.0
#: What :class:`SecureKalmanFilter` does with the decoded attack ``ê(k)`` (see its Notes).
CORRECTIONS = ("drop-flagged", "subtract-flagged", "subtract-all")
@dataclass(frozen=True, slots=True)
class SteadyState:
    """The filter's limit for constant, complete measurements (from the DARE).

    Attributes
    ----------
    gain : ndarray, shape (n_states, n_sensors)
        Steady-state Kalman gain ``K = P⁻ Cᵀ (C P⁻ Cᵀ + R)⁻¹``.
    P_prior : ndarray, shape (n_states, n_states)
        Predicted covariance ``P⁻``, the stabilising solution of the DARE.
    P : ndarray, shape (n_states, n_states)
        Updated covariance ``(I − K C) P⁻``.
    """

    gain: np.ndarray
    P_prior: np.ndarray
    P: np.ndarray

    def __post_init__(self) -> None:
        freeze_arrays(self, "gain", "P_prior", "P")


@dataclass(frozen=True, slots=True)
class Estimate:
    """One step of a filter: the updated estimate and what went into it.

    Attributes
    ----------
    k : int
        Step index (0 for the first measurement).
    x : ndarray, shape (n_states,)
        Updated estimate ``x̂(k|k)``.
    P : ndarray, shape (n_states, n_states)
        Its covariance ``P(k|k)``.
    x_prior, P_prior : ndarray
        Predicted estimate ``x̂(k|k−1)`` and covariance (``x0``, ``P0`` at ``k = 0``).
    innovation : ndarray, shape (n_sensors,)
        ``ν = ỹ − C x̂(k|k−1)`` for every sensor that reported (including gated-out ones); 0 where
        ``missing``. ``ỹ`` is the measurement after the attack correction (``y`` for plain KFs).
    innovation_std : ndarray, shape (n_sensors,)
        ``sqrt(S_ii)`` with ``S = C P⁻ Cᵀ + R``, so ``ν_i / innovation_std_i`` is the normalised
        innovation.
    used : ndarray of bool, shape (n_sensors,)
        Sensors whose measurement entered the update.
    missing : ndarray of bool, shape (n_sensors,)
        Sensors whose measurement was NaN.
    rejected : ndarray of bool, shape (n_sensors,)
        Sensors that reported but were left out: by the innovation gate
        (:class:`GatedKalmanFilter`) or because the decoder flagged them
        (:class:`SecureKalmanFilter` with ``correction="drop-flagged"``).
    attack_estimate : ndarray, shape (n_sensors,)
        ``ê(k)`` from the decoder (0 when it did not run, and for plain KFs).
    flagged : ndarray of bool, shape (n_sensors,)
        Sensors the decoder judged attacked at ``k``.
    corrected : ndarray, shape (n_sensors,)
        ``ỹ(k)``: the measurement the update saw (0 where ``missing``).
    decoded : bool
        Whether the secure decoder ran at this step (window full).
    decode_status : str or None
        The decoder's status (``"optimal"``, ``"unobservable"``, …); None when it did not run.
    x_secure : ndarray, shape (n_states,) or None
        The secure estimator's own estimate of ``x(k)`` (the window's ``x0`` propagated to its
        last step) when the decoder ran and succeeded; the paper's "SE" estimate.
    """

    k: int
    x: np.ndarray
    P: np.ndarray
    x_prior: np.ndarray
    P_prior: np.ndarray
    innovation: np.ndarray
    innovation_std: np.ndarray
    used: np.ndarray
    missing: np.ndarray
    rejected: np.ndarray
    attack_estimate: np.ndarray
    flagged: np.ndarray
    corrected: np.ndarray
    decoded: bool = False
    decode_status: str | None = None
    x_secure: np.ndarray | None = None

    def __post_init__(self) -> None:
        freeze_arrays(
            self, "x", "P", "x_prior", "P_prior", "innovation", "innovation_std", "used",
            "missing", "rejected", "attack_estimate", "flagged", "corrected", "x_secure",
        )


@dataclass(frozen=True, slots=True)
class FilterTrace:
    """A filter's estimates over ``N`` steps, stacked on axis 0 (see :class:`Estimate`).

    Attributes
    ----------
    x : ndarray, shape (N, n_states)
    P : ndarray, shape (N, n_states, n_states)
    innovation, innovation_std, attack_estimate, corrected : ndarray, shape (N, n_sensors)
    used, missing, rejected, flagged : ndarray of bool, shape (N, n_sensors)
    decoded : ndarray of bool, shape (N,)
    decode_status : tuple of (str or None), length N
    x_secure : ndarray, shape (N, n_states)
        The secure estimator's own estimate; NaN rows where ``decoded`` is False or the decoder
        failed (there is no such estimate then; plotting libraries skip NaN).
    """

    x: np.ndarray
    P: np.ndarray
    innovation: np.ndarray
    innovation_std: np.ndarray
    used: np.ndarray
    missing: np.ndarray
    rejected: np.ndarray
    attack_estimate: np.ndarray
    flagged: np.ndarray
    corrected: np.ndarray
    decoded: np.ndarray
    decode_status: tuple[str | None, ...]
    x_secure: np.ndarray

    def __post_init__(self) -> None:
        freeze_arrays(
            self, "x", "P", "innovation", "innovation_std", "used", "missing", "rejected",
            "attack_estimate", "flagged", "corrected", "decoded", "x_secure",
        )

    def __len__(self) -> int:
        return self.x.shape[0]

    @classmethod
    def from_estimates(cls, estimates: Sequence[Estimate], n_states: int, n_sensors: int):
        """Stack a sequence of :class:`Estimate` (possibly empty)."""
        N, n, p = len(estimates), n_states, n_sensors

        def stack(attr: str, shape: tuple[int, ...], dtype=float) -> np.ndarray:
            if not N:
                return np.zeros((0, *shape), dtype=dtype)
            return np.array([getattr(e, attr) for e in estimates], dtype=dtype).reshape(N, *shape)

        x_secure = np.full((N, n), np.nan)
        for i, e in enumerate(estimates):
            if e.x_secure is not None:
                x_secure[i] = e.x_secure
        return cls(
            x=stack("x", (n,)),
            P=stack("P", (n, n)),
            innovation=stack("innovation", (p,)),
            innovation_std=stack("innovation_std", (p,)),
            used=stack("used", (p,), bool),
            missing=stack("missing", (p,), bool),
            rejected=stack("rejected", (p,), bool),
            attack_estimate=stack("attack_estimate", (p,)),
            flagged=stack("flagged", (p,), bool),
            corrected=stack("corrected", (p,)),
            decoded=np.array([e.decoded for e in estimates], dtype=bool).reshape(N),
            decode_status=tuple(e.decode_status for e in estimates),
            x_secure=x_secure,
        )


class KalmanFilter:
    """Time-varying Kalman filter for ``x(k+1) = A x(k) + B u(k) + w``, ``y = C x + v``.

    Parameters
    ----------
    system : LTISystem
        The model ``(A, C, B)``. A constant (affine) term ``c`` in the dynamics, such as gravity,
        is passed as an extra column ``c`` of ``B`` with a constant input 1.
    Q : array_like, shape (n_states, n_states), (n_states,) or scalar
        Process-noise covariance (positive semi-definite); a vector is its diagonal, a scalar
        ``Q · I``.
    R : array_like, shape (n_sensors, n_sensors), (n_sensors,) or scalar
        Measurement-noise covariance (positive definite).
    x0 : array_like, shape (n_states,), optional
        Prior mean of ``x(0)``; default zero.
    P0 : array_like, shape (n_states, n_states), (n_states,) or scalar, optional
        Prior covariance of ``x(0)``; default the identity.

    Raises
    ------
    InputError
        If ``system`` is not an LTISystem or a covariance has the wrong shape or is not
        symmetric positive (semi-)definite.

    Notes
    -----
    :meth:`step` takes ``y(k)`` and the input ``u(k−1)`` applied since the previous step. It
    predicts (except at the first step, where ``x0, P0`` are the prior of ``x(0)``) and then
    updates with the entries of ``y(k)`` that are not NaN; missing entries are dropped from the
    update (their rows of ``C`` and rows/columns of ``R``). The covariance update is in Joseph
    form, which keeps ``P`` symmetric positive semi-definite for any gain.

    Examples
    --------
    >>> import numpy as np, secest
    >>> sys = secest.LTISystem(np.array([[1.0]]), np.array([[1.0]]))
    >>> kf = secest.KalmanFilter(sys, Q=0.0, R=1.0, P0=1.0)
    >>> [round(float(kf.step([2.0]).x[0]), 6) for _ in range(2)]   # running mean of 2.0 and 2.0
    [1.0, 1.333333]
    """

    def __init__(
        self,
        system: LTISystem,
        Q: object,
        R: object,
        *,
        x0: object = None,
        P0: object = None,
    ) -> None:
        if not isinstance(system, LTISystem):
            raise InputError(f"system must be an LTISystem; got {type(system).__name__}")
        n, p = system.n_states, system.n_sensors
        self.system = system
        self.Q = _readonly(as_covariance("Q", Q, n, definite=False))
        self.R = _readonly(as_covariance("R", R, p, definite=True))
        if x0 is None:
            x0 = np.zeros(n)
        self.x0 = _readonly(as_array("x0", x0, 1, (n,), labels=(f"n_states={n}",)))
        self.P0 = _readonly(
            np.eye(n) if P0 is None else as_covariance("P0", P0, n, definite=False)
        )
        self.reset()

    def __repr__(self) -> str:
        s = self.system
        return (
            f"{type(self).__name__}(n_states={s.n_states}, n_sensors={s.n_sensors}, "
            f"n_inputs={s.n_inputs}, k={self.k})"
        )

    # -- state --------------------------------------------------------------------------------
    def reset(self) -> None:
        """Return to the prior ``(x0, P0)``; the next :meth:`step` is step 0."""
        self.k = 0
        self._x = self.x0.copy()
        self._P = self.P0.copy()

    @property
    def x(self) -> np.ndarray:
        """Current estimate (the last update's, or the prior before the first step); a copy."""
        return self._x.copy()

    @property
    def P(self) -> np.ndarray:
        """Current covariance; a copy."""
        return self._P.copy()

    # -- steady state -------------------------------------------------------------------------
    def steady_state(self) -> SteadyState:
        """Steady-state gain and covariances from the discrete algebraic Riccati equation.

        Raises
        ------
        InputError
            If the DARE has no stabilising solution (``(A, C)`` not detectable, or
            ``(A, Q^½)`` with an unreachable mode on the unit circle).
        """
        A, C, Q, R = self.system.A, self.system.C, self.Q, self.R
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
        I_KC = np.eye(self.system.n_states) - K @ C
        P = I_KC @ P_prior @ I_KC.T + K @ R @ K.T  # Joseph form
        return SteadyState(gain=K, P_prior=P_prior, P=0.5 * (P + P.T))

    def steady_state_gain(self) -> np.ndarray:
        """The steady-state Kalman gain ``K`` (n_states × n_sensors); see :meth:`steady_state`."""
        return self.steady_state().gain

    # -- streaming ------------------------------------------------------------------------------
    def _check_y(self, y: object) -> np.ndarray:
        p = self.system.n_sensors
        return as_array("y", y, 1, (p,), allow_nan=True, labels=(f"n_sensors={p}",))

    def _check_u(self, u: object) -> np.ndarray | None:
        m = self.system.n_inputs
        if u is None:
            return None
        if m == 0:
            raise InputError("u was given but the system has no input matrix B; pass u=None")
        return as_array("u", u, 1, (m,), labels=(f"n_inputs={m}",))

    def _predict(self, u: np.ndarray | None) -> None:
        A, B = self.system.A, self.system.B
        x = A @ self._x  # x⁻ = A x (+ B u)
        if u is not None:
            x = x + B @ u
        self._x = x
        P = A @ self._P @ A.T + self.Q  # P⁻ = A P Aᵀ + Q
        self._P = 0.5 * (P + P.T)

    def _reject(self, nu: np.ndarray, std: np.ndarray, available: np.ndarray) -> np.ndarray:
        """Sensors to leave out of this update, among ``available`` (none for the plain KF)."""
        return np.zeros_like(available)

    def _update(
        self,
        y: np.ndarray,
        *,
        drop: np.ndarray | None = None,
        attack_estimate: np.ndarray | None = None,
        flagged: np.ndarray | None = None,
        decoded: bool = False,
        decode_status: str | None = None,
        x_secure: np.ndarray | None = None,
    ) -> Estimate:
        C, R = self.system.C, self.R
        n, p = self.system.n_states, self.system.n_sensors
        x_prior, P_prior = self._x, self._P
        missing = np.isnan(y)
        available = ~missing
        a = np.flatnonzero(available)
        innovation = np.zeros(p)
        std = np.zeros(p)
        S_a = C[a] @ P_prior @ C[a].T + R[np.ix_(a, a)]  # S = C P⁻ Cᵀ + R (reported sensors)
        innovation[a] = y[a] - C[a] @ x_prior  # ν = ỹ − C x⁻
        std[a] = np.sqrt(np.diag(S_a))
        rejected = self._reject(innovation, std, available)
        if drop is not None:
            rejected = rejected | (drop & available)
        used = available & ~rejected
        keep = used[a]  # positions within a
        u_idx = a[keep]
        if u_idx.size:
            S = S_a[np.ix_(keep, keep)]
            C_u = C[u_idx]
            K = cho_solve(cho_factor(S), C_u @ P_prior).T  # K = P⁻ Cᵀ S⁻¹
            x = x_prior + K @ innovation[u_idx]  # x = x⁻ + K ν
            I_KC = np.eye(n) - K @ C_u
            # Joseph form P = (I − K C) P⁻ (I − K C)ᵀ + K R Kᵀ: stays symmetric PSD
            P = I_KC @ P_prior @ I_KC.T + K @ R[np.ix_(u_idx, u_idx)] @ K.T
            P = 0.5 * (P + P.T)
        else:
            x, P = x_prior.copy(), P_prior.copy()
        self._x, self._P = x, P
        est = Estimate(
            k=self.k,
            x=x.copy(),
            P=P.copy(),
            x_prior=x_prior.copy(),
            P_prior=P_prior.copy(),
            innovation=innovation,
            innovation_std=std,
            used=used,
            missing=missing,
            rejected=rejected,
            attack_estimate=np.zeros(p) if attack_estimate is None else attack_estimate,
            flagged=np.zeros(p, dtype=bool) if flagged is None else flagged,
            corrected=np.where(missing, 0.0, y),
            decoded=decoded,
            decode_status=decode_status,
            x_secure=x_secure,
        )
        self.k += 1
        return est

    def step(self, y: object, u: object = None) -> Estimate:
        """Advance one step: predict with ``u(k−1)`` (not at step 0), update with ``y(k)``.

        Parameters
        ----------
        y : array_like, shape (n_sensors,)
            Measurement ``y(k)``; NaN entries are missing and dropped from the update.
        u : array_like, shape (n_inputs,), optional
            Input ``u(k−1)`` applied since the previous step; None means zero. Ignored at step
            0, whose prior is ``(x0, P0)``.

        Returns
        -------
        Estimate

        Raises
        ------
        InputError
            If ``y`` or ``u`` has the wrong shape or infinite entries, or ``u`` is given for a
            system without ``B``.
        """
        y = self._check_y(y)
        u = self._check_u(u)
        if self.k > 0:
            self._predict(u)
        return self._update(y)

    def filter(self, Ys: object, Us: object = None) -> FilterTrace:
        """Reset, then run :meth:`step` over a batch of measurements.

        Parameters
        ----------
        Ys : array_like, shape (N, n_sensors)
            Row ``k`` is ``y(k)``; NaN entries are missing.
        Us : array_like, shape (N, n_inputs) or (N − 1, n_inputs), optional
            Row ``k`` is ``u(k)``, applied between steps ``k`` and ``k+1`` (the decoder's
            convention); a last row is accepted and not used.

        Returns
        -------
        FilterTrace

        Raises
        ------
        InputError
            If ``Ys`` or ``Us`` has the wrong shape, or ``Us`` is given without ``B``.
        """
        return _run_batch(self, Ys, Us)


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

    def __init__(
        self,
        system: LTISystem,
        Q: object,
        R: object,
        *,
        x0: object = None,
        P0: object = None,
        gate: float = DEFAULT_GATE,
    ) -> None:
        self.gate = as_positive_float("gate", gate)
        super().__init__(system, Q, R, x0=x0, P0=P0)

    def _reject(self, nu: np.ndarray, std: np.ndarray, available: np.ndarray) -> np.ndarray:
        # |ν_i| > gate · sqrt(S_ii), only among the sensors that reported
        return available & (np.abs(nu) > self.gate * std)


class SecureKalmanFilter:
    """Kalman filter behind a secure decoder: Algorithm 1 of the paper (KF+SE).

    Each :meth:`step` appends ``y(k)`` (and ``u(k−1)``) to a window of the last ``horizon``
    steps. Once the window is full it is decoded (by a :class:`secest.StreamingDecoder`, which
    warm-starts each window from the last); the newest row of the attack estimate, ``ê(k)``,
    corrects ``y(k)``, and an ordinary Kalman step follows.

    Parameters
    ----------
    system : LTISystem
        The model ``(A, C, B)`` of both the decoder's window and the Kalman filter: the window is
        ``Y = Φ x(k−T+1) + Γ U + E`` with the known inputs ``U``. For the paper's autonomous
        closed loop pass ``A = A0 + B G`` and no ``B``; for a reference-tracking loop either the
        closed loop ``(A0 + BG, C, B)`` with the input ``−G x_r`` or the open loop
        ``(A0, C, B)`` with the applied inputs (see :func:`secest.simulate.simulate_tracking`).
    Q, R, x0, P0
        As for :class:`KalmanFilter`.
    horizon : int
        Window length ``T`` (e.g. Theorem 1's, from :func:`secest.analyze`).
    method : str, optional
        Decoding method; default the decoder's default (the fastest exact l1 method).
    correction : {"drop-flagged", "subtract-flagged", "subtract-all"}, optional
        What to do with ``ê(k)`` (see Notes). Default ``"drop-flagged"``.
    attack_tol : float or array_like of shape (n_sensors,), optional
        Sensor ``i`` is flagged attacked at ``k`` when ``|ê_i(k)| > attack_tol_i``. Default
        ``ATTACK_SIGMAS · sqrt(R_ii)`` (4 σ of the sensor's noise).
    gate : float, optional
        If given, the inner filter is a :class:`GatedKalmanFilter` with this gate, applied to
        the corrected measurements (a second line of defence against the decoder's spontaneous
        errors). Default None: a plain Kalman filter, as in the paper.
    decoder_options : mapping, optional
        Options of the decoding method, passed to :class:`secest.StreamingDecoder` (e.g.
        ``{"tol": 4 * sigma}`` for ``method="l0"`` under noise).

    Raises
    ------
    InputError
        For a bad model or covariance, an unknown ``method`` or ``correction``, a bad
        ``attack_tol``, or a ``horizon`` with which Φ has rank < n.

    Notes
    -----
    *Step convention.* Steps count from 0; the decoder runs from ``k = T − 1`` on, the first step
    at which the window ``y(k−T+1) … y(k)`` is full. (The paper writes "``k ≥ T``", counting from
    1; the meaning, "the decoder always has ``T`` measurements", is the same.) Before that
    ``ê(k) = 0``, so the filter is the plain Kalman filter, and an attack already on during
    those first steps reaches it unopposed (with a small ``Q`` the filter is slow to forget it).

    *What is done with ê(k).* With noise the decoded ``ê(k)`` is ``e(k)`` plus noise on the
    attacked sensors and the window fit's residual (noise-sized, not zero) on the others. A
    sensor is *flagged* when ``|ê_i(k)| > attack_tol_i``.

    - ``"drop-flagged"`` (default): leave the flagged sensors out of the update, as if missing;
      the others reach the filter untouched.
    - ``"subtract-flagged"``: ``ỹ_i = y_i − ê_i`` where flagged, ``y_i`` elsewhere. A flagged
      sensor is thereby replaced by the window's fit ``C_i x̂_SE(k)``, which is built from the
      other sensors' data and errs by the secure estimate's error, correlated in time; the filter
      trusts it as a fresh measurement of noise ``R_ii``, which it is not.
    - ``"subtract-all"``: the paper's literal ``ỹ = y − ê``: every sensor replaced by the fit.

    Without noise all three agree on the attacked sensors' information; with no attack and no
    false alarm, the two flagged variants are exactly the Kalman filter. Measured with
    ``.venv/bin/python bench/bench_kfse_correction.py 10`` (random 3-state, 5-sensor systems,
    ramp on sensor 0 plus 20 σ noise on one random other sensor per step, σ = 0.05, T from
    Theorem 1 at q = 2; median state RMSE after the window fills, relative to
    ``"subtract-flagged"``): ``"drop-flagged"`` 0.69, ``"subtract-all"`` 1.22, plain KF 18.7.
    ``attack_tol`` of 3 / 4 / 5 σ gave 0.73 / 0.69 / 0.62 with ``"drop-flagged"`` and
    1.03 / 1.00 / 0.99 with ``"subtract-flagged"`` (one run of 10 seeds; a higher threshold
    trades false alarms for missed small attacks, which this attack hardly has). On such
    sensor-rich systems an innovation gate is a strong baseline (``GatedKalmanFilter`` 0.47,
    and ``"drop-flagged"`` with ``gate=5`` 0.45): the decoder's spontaneous errors at the
    correctable bound are what the gate then catches. Gating alone fails where one sensor alone
    sees a mode (the quadrotor's GPS axes), since a slow ramp drags the estimate inside the gate.

    A window whose decode fails (unobservable after dropping missing entries, solver failure)
    gives ``ê(k) = 0``; the step's ``decode_status`` says why. NaN entries are missing in both
    the window's program and the update.
    """

    def __init__(
        self,
        system: LTISystem,
        Q: object,
        R: object,
        horizon: int,
        *,
        x0: object = None,
        P0: object = None,
        method: str = DEFAULT_METHOD,
        correction: str = "drop-flagged",
        attack_tol: object = None,
        gate: float | None = None,
        decoder_options: Mapping[str, object] | None = None,
    ) -> None:
        if gate is None:
            self.kf: KalmanFilter = KalmanFilter(system, Q, R, x0=x0, P0=P0)
        else:
            self.kf = GatedKalmanFilter(system, Q, R, x0=x0, P0=P0, gate=gate)
        self.system = system
        if correction not in CORRECTIONS:
            raise InputError(f"correction must be one of {list(CORRECTIONS)}; got {correction!r}")
        self.correction = correction
        p = system.n_sensors
        if attack_tol is None:
            tol = ATTACK_SIGMAS * np.sqrt(np.diag(self.kf.R))
        else:
            arr = _as_float_array("attack_tol", attack_tol)
            if arr.ndim == 0:
                tol = np.full(p, float(as_array("attack_tol", arr.reshape(1), 1)[0]))
            else:
                tol = as_array("attack_tol", attack_tol, 1, (p,), labels=(f"n_sensors={p}",))
            if np.any(tol < 0):
                raise InputError(f"attack_tol must be >= 0; got {attack_tol!r}")
        self.attack_tol = _readonly(tol)
        self.decoder = self._make_decoder(system, horizon, method, dict(decoder_options or {}))
        self.horizon = self.decoder.horizon
        self.method = method
        self.reset()

    def __repr__(self) -> str:
        s = self.system
        return (
            f"SecureKalmanFilter(n_states={s.n_states}, n_sensors={s.n_sensors}, "
            f"horizon={self.horizon}, method={self.method!r}, correction={self.correction!r}, "
            f"k={self.k})"
        )

    # The one place that knows which decoder runs the window: a StreamingDecoder, which keeps
    # the window and warm-starts each decode from the previous one (same answers as decode).
    @staticmethod
    def _make_decoder(
        system: LTISystem, horizon: int, method: str, options: dict
    ) -> StreamingDecoder:
        return StreamingDecoder(system, horizon=horizon, method=method, **options)

    def _decode_window(self, y: np.ndarray, u_prev: np.ndarray | None) -> DecodeResult | None:
        return self.decoder.update(y, u_prev=u_prev)

    # -- state --------------------------------------------------------------------------------
    @property
    def k(self) -> int:
        return self.kf.k

    @property
    def x(self) -> np.ndarray:
        return self.kf.x

    @property
    def P(self) -> np.ndarray:
        return self.kf.P

    def reset(self) -> None:
        """Return to the prior and empty the window."""
        self.kf.reset()
        self.decoder.reset()
        T = self.horizon
        self._Y: deque[np.ndarray] = deque(maxlen=T)
        self._U: deque[np.ndarray] = deque(maxlen=T)

    def steady_state(self) -> SteadyState:
        """The inner Kalman filter's steady state (see :meth:`KalmanFilter.steady_state`)."""
        return self.kf.steady_state()

    def steady_state_gain(self) -> np.ndarray:
        """The inner Kalman filter's steady-state gain."""
        return self.kf.steady_state_gain()

    # -- streaming ------------------------------------------------------------------------------
    def step(self, y: object, u: object = None) -> Estimate:
        """Advance one step of Algorithm 1 (see the class Notes for the conventions).

        Parameters
        ----------
        y : array_like, shape (n_sensors,)
            Measurement ``y(k)``; NaN entries are missing.
        u : array_like, shape (n_inputs,), optional
            Input ``u(k−1)`` applied since the previous step; None means zero.

        Returns
        -------
        Estimate
            With ``attack_estimate`` = ``ê(k)``, ``flagged``, ``decoded``, ``decode_status`` and
            ``x_secure`` filled in.

        Raises
        ------
        InputError
            If ``y`` or ``u`` has the wrong shape or infinite entries, or ``u`` is given for a
            system without ``B``.
        """
        kf = self.kf
        y = kf._check_y(y)
        u = kf._check_u(u)
        m, p, T = self.system.n_inputs, self.system.n_sensors, self.horizon
        u_prev = None
        if m:
            if self._Y:  # u(k−1) belongs to the previous row of the window
                self._U.append(np.zeros(m) if u is None else u.copy())
                u_prev = self._U[-1]
        self._Y.append(y.copy())  # the caller may reuse its buffer
        streamed = self._decode_window(y, u_prev)
        if kf.k > 0:
            kf._predict(u)
        e_hat = np.zeros(p)
        flagged = np.zeros(p, dtype=bool)
        decoded, status, x_secure = False, None, None
        if len(self._Y) == T:
            U = None
            if m:
                U = np.zeros((T, m))  # last row (u(k)) is not known yet and does not matter
                for j, u_j in enumerate(list(self._U)[len(self._U) - (T - 1) :]):
                    U[j] = u_j  # u(k−T+1) … u(k−1)
            res = streamed
            decoded, status = True, str(res.status)
            if res.success:
                e_hat = np.where(np.isnan(y), 0.0, res.last_attack)
                flagged = np.abs(e_hat) > self.attack_tol
                x_secure = self._propagate(res.x0, U)
        if self.correction == "subtract-all":
            y_tilde = y - e_hat  # ỹ = y − ê
            drop = None
        elif self.correction == "subtract-flagged":
            y_tilde = y - np.where(flagged, e_hat, 0.0)  # ỹ_i = y_i − ê_i where flagged
            drop = None
        else:  # drop-flagged
            y_tilde, drop = y, flagged
        return kf._update(
            y_tilde,
            drop=drop,
            attack_estimate=e_hat,
            flagged=flagged,
            decoded=decoded,
            decode_status=status,
            x_secure=x_secure,
        )

    def _propagate(self, x0: np.ndarray, U: np.ndarray | None) -> np.ndarray:
        """The window's ``x0`` carried to its last step: the secure estimate of ``x(k)``."""
        A, B = self.system.A, self.system.B
        x = x0
        for j in range(self.horizon - 1):
            x = A @ x  # x(j+1) = A x(j) + B u(j)
            if U is not None:
                x = x + B @ U[j]
        return x

    def filter(self, Ys: object, Us: object = None) -> FilterTrace:
        """Reset, then run :meth:`step` over a batch (as :meth:`KalmanFilter.filter`)."""
        return _run_batch(self, Ys, Us)


def _readonly(arr: np.ndarray) -> np.ndarray:
    arr = np.array(arr, dtype=float)
    arr.setflags(write=False)
    return arr


def _check_batch(system: LTISystem, Ys: object, Us: object):
    """Validated ``Ys`` (N, p) and ``Us`` (N or N−1, m) of a batch run."""
    p, m = system.n_sensors, system.n_inputs
    Ys = as_array("Ys", Ys, 2, (None, p), allow_nan=True, labels=(None, f"n_sensors={p}"))
    N = Ys.shape[0]
    if Us is not None:
        if m == 0:
            raise InputError("Us was given but the system has no input matrix B; pass Us=None")
        Us = as_array("Us", Us, 2, (None, m), labels=(None, f"n_inputs={m}"))
        if Us.shape[0] not in (N, max(N - 1, 0)):
            raise InputError(
                f"Us has {Us.shape[0]} rows; expected N={N} or N-1={max(N - 1, 0)} "
                "(row k is u(k), applied between steps k and k+1)"
            )
    return Ys, Us


def _run_batch(filt, Ys: object, Us: object) -> FilterTrace:
    Ys, Us = _check_batch(filt.system, Ys, Us)
    filt.reset()
    out = [filt.step(Ys[k], None if Us is None or k == 0 else Us[k - 1]) for k in range(len(Ys))]
    return FilterTrace.from_estimates(out, filt.system.n_states, filt.system.n_sensors)
