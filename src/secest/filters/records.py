"""The records a filter returns: one :class:`Estimate` per step, a :class:`FilterTrace` per run,
and the :class:`SteadyState` of the Riccati equation."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from .._validation import freeze_arrays

__all__ = ["Estimate", "FilterTrace", "SteadyState"]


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
        # one Estimate per filter step: the fields are read directly (freeze_arrays' getattr
        # and isinstance per name add microseconds to every step)
        for arr in (self.x, self.P, self.x_prior, self.P_prior, self.innovation,
                    self.innovation_std, self.used, self.missing, self.rejected,
                    self.attack_estimate, self.flagged, self.corrected):
            arr.setflags(write=False)
        if self.x_secure is not None:
            self.x_secure.setflags(write=False)


# The slots of Estimate, set directly by _readonly_estimate (a frozen dataclass's __init__ goes
# through object.__setattr__ once per field)
(_k, _x, _P, _x_prior, _P_prior, _innovation, _innovation_std, _used, _missing, _rejected,
 _attack_estimate, _flagged, _corrected, _decoded, _decode_status, _x_secure) = (
    Estimate.__dict__[name].__set__ for name in Estimate.__dataclass_fields__)


def _readonly_estimate(k, x, P, x_prior, P_prior, innovation, innovation_std, used, missing,
                       rejected, attack_estimate, flagged, corrected, decoded, decode_status,
                       x_secure) -> Estimate:
    """An :class:`Estimate` of arrays that are already read-only (the compiled filter step's
    frozen buffers, the decoder's frozen result): the same record as ``Estimate(...)``, without
    its per-field ``object.__setattr__`` and ``setflags`` calls (a large part of a step's cost).
    The caller guarantees that every array is read-only."""
    est = _new(Estimate)
    _k(est, k)
    _x(est, x)
    _P(est, P)
    _x_prior(est, x_prior)
    _P_prior(est, P_prior)
    _innovation(est, innovation)
    _innovation_std(est, innovation_std)
    _used(est, used)
    _missing(est, missing)
    _rejected(est, rejected)
    _attack_estimate(est, attack_estimate)
    _flagged(est, flagged)
    _corrected(est, corrected)
    _decoded(est, decoded)
    _decode_status(est, decode_status)
    _x_secure(est, x_secure)
    return est


_new = object.__new__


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
    attack_estimate: np.ndarray
    corrected: np.ndarray
    used: np.ndarray
    missing: np.ndarray
    rejected: np.ndarray
    flagged: np.ndarray
    decoded: np.ndarray
    decode_status: tuple[str | None, ...]
    x_secure: np.ndarray

    def __post_init__(self) -> None:
        freeze_arrays(
            self, "x", "P", "innovation", "innovation_std", "attack_estimate", "corrected",
            "used", "missing", "rejected", "flagged", "decoded", "x_secure",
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
