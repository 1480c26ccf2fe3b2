"""The records a filter returns: one :class:`Estimate` per step, a :class:`FilterTrace` per run,
and the :class:`SteadyState` of the Riccati equation."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from .._packed import by_init, packed_class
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


@dataclass(frozen=True)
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
            arr.setflags(False)  # (write: positional, half the keyword's cost)
        if self.x_secure is not None:
            self.x_secure.setflags(False)

    __reduce__ = by_init  # pickle, copy: rebuilt by __init__, its arrays read-only (as a packed
    # record's are)


class StepLayout:
    """Where one filter step's float buffer holds the step's arrays (the compiled step writes it,
    :func:`secest.filters._numba_kalman.predict_update`; its last one is the filter's state):
    ``x⁻`` (n), ``P⁻`` (n²), ``x`` (n), ``P`` (n²), ``ν``, ``sqrt(S_ii)``, ``ỹ``, then the masks
    ``used``, ``missing``, ``rejected`` as 0 / 1 (p each)."""

    __slots__ = ("n", "p", "size", "x_prior", "P_prior", "x", "P", "innovation",
                 "innovation_std", "corrected", "used", "missing", "rejected", "none")

    def __init__(self, n: int, p: int, none: np.ndarray) -> None:
        self.n, self.p = n, p
        bounds = np.cumsum([0, n, n * n, n, n * n, p, p, p, p, p, p])
        (self.x_prior, self.P_prior, self.x, self.P, self.innovation, self.innovation_std,
         self.corrected, self.used, self.missing, self.rejected) = (
            slice(int(a), int(b)) for a, b in zip(bounds[:-1], bounds[1:], strict=True))
        self.size = int(bounds[-1])
        self.none = none  # the read-only all-False mask (a step with no missing entry shares it)


def _mask(f: np.ndarray, where: slice) -> np.ndarray:
    arr = f[where] != 0.0
    arr.setflags(False)  # (write=False)
    return arr


def _square(f: np.ndarray, where: slice, n: int) -> np.ndarray:
    return f[where].reshape(n, n)


def decoder_fields(record: tuple) -> tuple:
    """An Estimate's decoder fields ``(attack_estimate, flagged, decoded, decode_status,
    x_secure)`` from a step's ``record``: ``(res, flagged, zeros)``, the window's
    ``DecodeResult`` (None: no decode), the read-only flags the step acted on and the read-only
    zeros of a step without an attack estimate. Read only when a record's field is (a
    :class:`PackedEstimate`'s are made when read), so that a step reads from the result only
    what it acts on."""
    res, flagged, zeros = record
    if res is None:
        return zeros, flagged, False, None, None
    if res.success:
        return res.last_attack, flagged, True, str(res.status), res.x_end
    return zeros, flagged, True, str(res.status), None


# how a PackedEstimate makes each field from its source (f, layout, k, record, n_missing); the
# record is the step's (res, flagged, zeros) (:func:`decoder_fields`)
_MAKE = {
    "k": lambda s: s[2],
    "x": lambda s: s[0][s[1].x],
    "P": lambda s: _square(s[0], s[1].P, s[1].n),
    "x_prior": lambda s: s[0][s[1].x_prior],
    "P_prior": lambda s: _square(s[0], s[1].P_prior, s[1].n),
    "innovation": lambda s: s[0][s[1].innovation],
    "innovation_std": lambda s: s[0][s[1].innovation_std],
    "used": lambda s: _mask(s[0], s[1].used),
    "missing": lambda s: _mask(s[0], s[1].missing) if s[4] else s[1].none,
    "rejected": lambda s: _mask(s[0], s[1].rejected),
    "attack_estimate": lambda s: decoder_fields(s[3])[0],
    "flagged": lambda s: s[3][1],
    "corrected": lambda s: s[0][s[1].corrected],
    "decoded": lambda s: s[3][0] is not None,
    "decode_status": lambda s: decoder_fields(s[3])[3],
    "x_secure": lambda s: decoder_fields(s[3])[4],
}


PackedEstimate = packed_class(Estimate, _MAKE, name="PackedEstimate", doc="""
    An :class:`Estimate` whose fields are made when first read, from the compiled filter
    step's frozen float buffer (read-only views; the masks read-only bool arrays): the same
    values as the eager record, at the cost of one write per step instead of ten views and
    sixteen fields (the step's record is mostly not read; :mod:`secest._packed`). Made by
    :meth:`KalmanFilter._advance <secest.filters.kalman.KalmanFilter._advance>`: ``pack`` of
    the source ``(f, layout, k, record, n_missing)``, step ``k``'s frozen buffer, its
    :class:`StepLayout`, its record (:func:`decoder_fields`) and its count of missing
    entries.""")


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
