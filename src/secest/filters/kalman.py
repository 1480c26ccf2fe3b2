"""The time-varying Kalman filter with filterpy's ``predict`` / ``update`` split (its
innovation-gated variant is :mod:`secest.filters.gated`, its steady state
:mod:`secest.filters.steady`, its runs over a record :mod:`secest.filters.batch`).

It has the streaming interface ``step(y, u) -> Estimate`` (predict with ``u(k−1)`` except at
step 0, then update with ``y(k)``) and the batch convenience ``filter(Ys, Us) -> FilterTrace``.
"""

from __future__ import annotations

import functools

import numpy as np
from scipy.linalg.lapack import dposv as _dposv

from .._compiled import entry_point
from .._packed import pack
from .._validation import InputError, as_array, as_covariance, as_row, readonly
from ..systems import LTISystem, as_system
from .batch import run_batch
from .records import (
    Estimate,
    FilterTrace,
    PackedEstimate,
    SteadyState,
    StepLayout,
    decoder_fields,
)
from .steady import steady_state

__all__ = ["KalmanFilter"]

_INF = float("inf")  # the compiled step's gate when there is none


@functools.cache
def _compiled():
    """The compiled predict + update's module, or None when numba is not installed (numpy then
    runs)."""
    try:
        from . import _numba_kalman
    except ImportError:
        return None
    return _numba_kalman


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

    A step's predict and update run in one compiled call when numba is installed (the optional
    extra ``secest[fast]``); without it, the same algebra in numpy (tested equal).

    Examples
    --------
    >>> import numpy as np, secest
    >>> sys = secest.LTISystem(np.array([[1.0]]), np.array([[1.0]]))
    >>> kf = secest.KalmanFilter(sys, Q=0.0, R=1.0, P0=1.0)
    >>> [round(float(kf.step([2.0]).x[0]), 6) for _ in range(2)]   # running mean of 2.0 and 2.0
    [1.0, 1.333333]
    """

    #: innovation gate in standard deviations (:class:`GatedKalmanFilter`); None: no gate
    gate: float | None = None

    def __init__(self, system: LTISystem, Q: object, R: object, *, x0: object = None,
                 P0: object = None) -> None:
        system = as_system(system)  # an LTISystem, or a python-control StateSpace converted
        n, p = system.n_states, system.n_sensors
        self.system = system
        self.Q = _frozen_copy(as_covariance("Q", Q, n, definite=False))
        self.R = _frozen_copy(as_covariance("R", R, p, definite=True))
        if x0 is None:
            x0 = np.zeros(n)
        self.x0 = _frozen_copy(as_array("x0", x0, 1, (n,), labels=(f"n_states={n}",)))
        self.P0 = _frozen_copy(
            np.eye(n) if P0 is None else as_covariance("P0", P0, n, definite=False)
        )
        # fixed per filter, so made once here rather than at every reset
        self._eye = np.eye(n)
        # views: the same products as C.T, A.T each step, one attribute lookup
        self._Ct, self._At = system.C.T, system.A.T
        self._zeros = _frozen_copy(np.zeros(p))  # shared by the records of plain updates
        self._none = np.zeros(p, dtype=bool)
        self._none.setflags(write=False)
        self._plain = (None, self._none, self._zeros)  # a plain step's record: no decode
        # the compiled step, its one buffer of the model and scratch, and the empty input
        compiled = _compiled()
        #: its compiled entry point (:func:`secest._compiled.entry_point`: no dispatch): every
        #: call passes SIGNATURE's types (the filter's buffers; ``y`` and ``u`` checked float64
        #: vectors, ``flags`` a boolean one: see ``_advance``)
        self._kernel = None if compiled is None else entry_point(compiled.predict_update,
                                                                 compiled.SIGNATURE.args)
        self._n = n
        self._work = None if compiled is None else compiled.work_buffer(
            system.A, self.Q, system.C, self.R,
            np.zeros((n, 0)) if system.B is None else system.B,
        )
        self._no_u = _frozen_copy(np.zeros(0))
        #: where a step's buffer holds its arrays; the state is the last compiled step's buffer,
        #: or the pair (x, P) after a numpy step, a restart or a fusion
        self._layout = StepLayout(n, p, self._none)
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
        self._set_state(self.x0, self.P0)  # read-only

    def restart(self, x: object, P: object) -> None:
        """Continue from the estimate ``x`` with covariance ``P`` (e.g. another estimator's);
        the step counter is kept.

        Raises
        ------
        InputError
            If ``x`` or ``P`` has the wrong shape, or ``P`` is not symmetric positive
            semi-definite.
        """
        n = self.system.n_states
        x = as_array("x", x, 1, (n,), labels=(f"n_states={n}",))
        P = np.array(as_covariance("P", P, n, definite=False), dtype=float)
        # both checked first: a bad P changes nothing
        self._set_state(_frozen_copy(x), _frozen_copy(0.5 * (P + P.T)))

    def _set_state(self, x: np.ndarray, P: np.ndarray) -> None:
        """Continue from ``x``, ``P`` (checked, and not changed after: the records share them)."""
        self._state = (x, P)

    def _state_buffer(self) -> np.ndarray:
        """The state ``(x, P)`` as the compiled step reads it, a step buffer (the last compiled
        step's is one already; this packs the pair a numpy step, a restart or a fusion set)."""
        x, P = self._state
        lay = self._layout
        buf = np.zeros(lay.size)
        buf[lay.x] = x
        buf[lay.P] = P.ravel()
        buf.setflags(write=False)
        self._state = buf
        return buf

    @property
    def _x(self) -> np.ndarray:
        """The estimate (read-only once a record holds it)."""
        state = self._state
        return state[0] if type(state) is tuple else state[self._layout.x]

    @property
    def _P(self) -> np.ndarray:
        """The covariance (read-only once a record holds it)."""
        state = self._state
        if type(state) is tuple:
            return state[1]
        lay = self._layout
        return state[lay.P].reshape(lay.n, lay.n)

    @property
    def x(self) -> np.ndarray:
        """Current estimate (the last update's, or the prior before the first step); a copy."""
        return np.array(self._x)

    @property
    def P(self) -> np.ndarray:
        """Current covariance; a copy."""
        return np.array(self._P)

    # -- steady state -------------------------------------------------------------------------
    def steady_state(self) -> SteadyState:
        """Steady-state gain and covariances from the discrete algebraic Riccati equation.

        Raises
        ------
        InputError
            If the DARE has no stabilising solution (``(A, C)`` not detectable, or
            ``(A, Q^½)`` with an unreachable mode on the unit circle).
        """
        return steady_state(self.system, self.Q, self.R)

    def steady_state_gain(self) -> np.ndarray:
        """The steady-state Kalman gain ``K`` (n_states × n_sensors); see :meth:`steady_state`."""
        return self.steady_state().gain

    # -- streaming ------------------------------------------------------------------------------
    def _check_y(self, y: object) -> np.ndarray:
        return as_row("y", y, self._layout.p)

    def _check_u(self, u: object) -> np.ndarray | None:
        if u is None:  # (first: the common case reads nothing else)
            return None
        m = self.system.n_inputs
        if m == 0:
            raise InputError("u was given but the system has no input matrix B; pass u=None")
        return as_array("u", u, 1, (m,), labels=(f"n_inputs={m}",))

    def _check_drop(self, drop: object) -> np.ndarray | None:
        if drop is None:
            return None
        p = self.system.n_sensors
        arr = np.asarray(drop)
        if arr.shape != (p,) or arr.dtype != bool:
            raise InputError(
                f"drop must be a boolean array of shape (n_sensors,)=({p},); got "
                f"{arr.dtype} of shape {arr.shape}"
            )
        return arr

    def predict(self, u: object = None) -> None:
        """Time update: ``x⁻ = A x + B u``, ``P⁻ = A P Aᵀ + Q``.

        Parameters
        ----------
        u : array_like, shape (n_inputs,), optional
            The input applied since the last update; None means zero.

        Raises
        ------
        InputError
            If ``u`` has the wrong shape or non-finite entries, or is given without ``B``.
        """
        self._predict(self._check_u(u))

    def _predict(self, u: np.ndarray | None) -> None:
        """:meth:`predict` on a validated ``u``."""
        A = self.system.A
        x = A @ self._x  # x⁻ = A x (+ B u)
        if u is not None:
            x = x + self.system.B @ u
        P = A @ self._P @ self._At
        P += self.Q  # P⁻ = A P Aᵀ + Q
        P += P.T  # in place, as on a copy (numpy's overlap rule): ½ (P + Pᵀ)
        P *= 0.5
        self._set_state(x, P)

    def update(self, y: object, drop: object = None) -> Estimate:
        """Measurement update with ``y(k)``; the step counter ``k`` then advances.

        Parameters
        ----------
        y : array_like, shape (n_sensors,)
            Measurement; NaN entries are missing and left out.
        drop : array_like of bool, shape (n_sensors,), optional
            Sensors to leave out as if missing (reported in ``Estimate.rejected``).

        Returns
        -------
        Estimate
            The update's record; its prior (``x_prior``, ``P_prior``) is the state before it.

        Raises
        ------
        InputError
            If ``y`` has the wrong shape or infinite entries, or ``drop`` is not a boolean
            array of shape (n_sensors,).
        """
        drop = self._check_drop(drop)
        return self._advance(self._check_y(y), None, self._none if drop is None else drop, True,
                             None, False)[0]

    def _advance(self, y: np.ndarray, u: np.ndarray | None, flags: np.ndarray, drop: bool,
                 record: tuple | None, predict: bool) -> tuple[Estimate, int, int]:
        """One step on validated input (``y`` a float64 vector of ``n_sensors`` entries, ``u``
        one of ``n_inputs`` or None, ``flags`` a boolean one of ``n_sensors``: the compiled
        entry point takes them unchecked): :meth:`predict` with ``u`` if ``predict``, then
        :meth:`update` with ``y``, leaving out the sensors ``flags`` marks if ``drop``; the step
        counter then advances. Returns the record, the number of missing entries and the number
        of sensors the gate rejected that ``flags`` does not mark.

        ``record`` is what the Estimate's decoder fields are made of, ``(res, flagged, zeros)``
        (:func:`secest.filters.records.decoder_fields`: :class:`SecureKalmanFilter` passes the
        window's result, read for the record only when the record's fields are); None for a
        plain step. With numba the step is one
        compiled call (:func:`secest.filters._numba_kalman.predict_update`) writing one buffer
        which, frozen, is the new state and the source of a :class:`PackedEstimate` (its arrays
        are made when read); otherwise, and if that call finds ``S`` not positive definite,
        :meth:`_predict` and :meth:`_update_numpy`.
        """
        kernel = self._kernel
        if kernel is not None:
            gate = self.gate
            state = self._state
            if type(state) is tuple:
                state = self._state_buffer()
            out = np.empty(self._layout.size)
            n_missing, lost = kernel(
                self._work, self._n, state, y, self._no_u if u is None else u, flags, drop,
                _INF if gate is None else gate, predict, out,
            )
            if n_missing >= 0:
                out.setflags(False)  # (write=False: positional, half the cost of the keyword)
                self._state = out
                est = pack(PackedEstimate, (out, self._layout, self.k,
                                            self._plain if record is None else record,
                                            n_missing))
                self.k += 1
                return est, n_missing, lost
        if predict:
            self._predict(u)
        est = self._update_numpy(y, flags if drop else None, record)
        return (est, int(np.count_nonzero(est.missing)),
                int(np.count_nonzero(est.rejected > flags)))

    def _update_numpy(self, y: np.ndarray, drop: np.ndarray | None, record: tuple | None
                      ) -> Estimate:
        """The update and its record in numpy (the reference of the compiled step).

        The per-step cost is numpy call overhead, not flops (n, p ≈ 10): the common case (every
        sensor reported) indexes nothing, subsets are taken with ``take`` (not ``np.ix_``), and
        ``K`` comes from LAPACK's Cholesky solve ``dposv`` directly (no finiteness scan, no
        error-state context: the inputs are validated and ``S`` is positive definite).
        """
        x_prior, P_prior = self._x, self._P
        innovation, std, used, missing, rejected = self._correct(y, drop)
        fields = decoder_fields(self._plain if record is None else record)
        # x, P, x_prior, P_prior are never changed in place (each step makes new arrays), so the
        # read-only record shares them
        est = Estimate(
            self.k, self._x, self._P, x_prior, P_prior, innovation, std, used, missing,
            rejected, fields[0], fields[1],
            # corrected: a copy (y may be the caller's array), 0 where missing
            y.copy() if missing is self._none else np.where(missing, 0.0, y),
            *fields[2:],
        )
        self.k += 1
        return est

    def _correct(self, y: np.ndarray, drop: np.ndarray | None):
        """The update's algebra on validated input: sets ``x``, ``P`` (the step counter is the
        caller's) and returns ``(innovation, std, used, missing, rejected)`` for the record.

        Each line is one numpy call on arrays of size n, p ≈ 10, so the count of calls is the
        cost: the common case (every sensor reported) builds no availability mask, and the
        in-place forms below give the same numbers as the plain ones (``S += R`` is
        ``C P⁻ Cᵀ + R``; ``P += P.T`` is computed as if on a copy, numpy's overlap rule)."""
        C = self.system.C
        x_prior, P_prior = self._x, self._P
        PCt = P_prior @ self._Ct  # P⁻ Cᵀ, every sensor (p is small: cheaper than indexing first)
        S_full = C @ PCt
        S_full += self.R  # S = C P⁻ Cᵀ + R
        innovation = y - C @ x_prior  # ν = y − C x⁻
        std = np.sqrt(S_full.diagonal())
        missing = np.isnan(y)
        gate = self.gate
        if np.count_nonzero(missing):  # (a third of ndarray.any's cost)
            available = ~missing
            innovation[missing] = 0.0  # reported as 0 where missing
            std[missing] = 0.0
            # the gate, among the sensors that reported: |ν_i| > gate · sqrt(S_ii)
            rejected = (self._none if gate is None
                        else available & (np.abs(innovation) > gate * std))
            if drop is not None:
                rejected = rejected | (drop & available)
            used = available & ~rejected
        else:  # the common case: every sensor reported
            missing = self._none  # the record shares the read-only "none"
            rejected = self._none if gate is None else np.abs(innovation) > gate * std
            if drop is not None:
                rejected = rejected | drop
            used = ~rejected
        idx = used.nonzero()[0]  # (np.flatnonzero's wrapper costs more than the call)
        if idx.size == used.size:
            S, PCt_u, C_u, R_u, nu = S_full, PCt, C, self.R, innovation
        else:
            S = S_full.take(idx, 0).take(idx, 1)
            PCt_u, C_u = PCt.take(idx, 1), C.take(idx, 0)
            R_u, nu = self.R.take(idx, 0).take(idx, 1), innovation.take(idx)
        if nu.size:
            K = _gain(S, PCt_u)  # K = P⁻ Cᵀ S⁻¹
            x = x_prior + K @ nu  # x = x⁻ + K ν
            I_KC = self._eye - K @ C_u
            # Joseph form P = (I − K C) P⁻ (I − K C)ᵀ + K R Kᵀ: stays symmetric PSD
            P = I_KC @ P_prior @ I_KC.T
            P += K @ R_u @ K.T
            P += P.T
            P *= 0.5  # ½ (P + Pᵀ)
            self._set_state(x, P)
        return innovation, std, used, missing, rejected

    def step(self, y: object, u: object = None) -> Estimate:
        """Advance one step: :meth:`predict` with ``u(k−1)`` (not at step 0), then
        :meth:`update` with ``y(k)``.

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
            The step's record: the prediction (``x_prior``, ``P_prior``) and the update.

        Raises
        ------
        InputError
            If ``y`` or ``u`` has the wrong shape or infinite entries, or ``u`` is given for a
            system without ``B``.
        """
        return self._step(self._check_y(y), self._check_u(u))

    def _step(self, y: np.ndarray, u: np.ndarray | None) -> Estimate:
        """:meth:`step` on validated input (a batch run validates once, not per row)."""
        return self._advance(y, u, self._none, False, None, self.k > 0)[0]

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
        return run_batch(self, Ys, Us)


def _gain(S: np.ndarray, PCt: np.ndarray) -> np.ndarray:
    """``K = P⁻ Cᵀ S⁻¹`` by Cholesky (``S`` symmetric positive definite: ``R`` is, and
    ``C P⁻ Cᵀ`` is PSD); ``np.linalg.solve`` only if LAPACK reports ``S`` not positive definite
    (rounding in a nearly singular ``S``)."""
    _, Kt, info = _dposv(S, PCt.T)  # S Kᵀ = C P⁻ (S = Sᵀ)
    if info != 0:
        return np.linalg.solve(S, PCt.T).T
    return Kt.T


def _frozen_copy(arr: object) -> np.ndarray:
    """A read-only float64 copy (the filter's own: a caller's array is never frozen)."""
    return readonly(np.array(arr, dtype=float))
