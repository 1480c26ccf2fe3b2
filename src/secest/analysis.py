"""How many attacked sensors a system survives: the eigenvector test of Theorem 1.

``analyze`` computes, for every eigenvector ``v_i`` of ``A``, the numerical support
``|supp(C v_i)|`` and its margin, the largest correctable ``q`` and Theorem 1's horizon ``T``.
``min_support_over_window`` is an exact, combinatorial check of condition (iii) for small systems,
used to validate the eigenvector test.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
from dataclasses import dataclass

import numpy as np

from ._validation import InputError, as_int, freeze_arrays
from .systems import LTISystem, as_system

__all__ = [
    "SUPPORT_RTOL",
    "CorrectabilityReport",
    "analyze",
    "max_correctable",
    "theorem1_horizon",
    "min_support_over_window",
    "SensorLossReport",
    "sensor_loss_conditioning",
    "sensor_losses",
]

#: An entry of ``C v_i`` counts as non-zero when ``|(C v_i)_j| > SUPPORT_RTOL * ‖C v_i‖₂``.
SUPPORT_RTOL = 1e-8
#: Eigenvalues closer than this (relative to ``max|λ|``) count as repeated.
EIG_RTOL = 1e-8


def max_correctable(p: int) -> int:
    """The most attacked sensors per step any design can correct with ``p`` sensors: ⌈p/2 − 1⌉."""
    p = as_int("p", p, low=1)
    return math.ceil(p / 2 - 1)


@dataclass(frozen=True, slots=True)
class CorrectabilityReport:
    """What the eigenvector test says about a system.

    Attributes
    ----------
    eigenvalues : ndarray, shape (n,)
        Eigenvalues of ``A`` (complex dtype), sorted by real part then imaginary part.
    supports : ndarray of int, shape (n,)
        ``|supp(C v_i)|`` for each eigenvector (tolerance ``SUPPORT_RTOL`` relative to
        ``‖C v_i‖₂``).
    margins : ndarray, shape (n,)
        Smallest normalised entry ``min_j |(C v_i)_j| / ‖C v_i‖₂``: 0 when the support is not full,
        and small when a coupling is "full support" on paper but useless under noise.
    max_correctable : int or None
        Largest ``q`` with every support ``> 2q``, when that number is known to be exact: when
        Theorem 1 applies, or when the eigenvector bound is already 0. ``None`` otherwise.
    upper_bound : int
        ``floor((min supports − 1) / 2)``: an upper bound on the correctable ``q`` that holds for
        any ``A`` (an eigenvector whose ``C v`` has support ``≤ 2q`` gives two states that ``q``
        attacked sensors per step cannot be told apart by). ``-1`` when a mode is unobservable.
    q : int or None
        The ``q`` the horizon is for (the argument of :func:`analyze`, default ``max_correctable``).
    horizon : int or None
        Theorem 1's window length for ``q``; ``None`` when the theorem does not apply or ``q``
        exceeds the eigenvector bound.
    theorem_applies : bool
        Whether Theorem 1's hypotheses hold (observable, ``C`` full rank, ``n`` distinct, positive,
        real eigenvalues).
    reasons : tuple of str
        Why the theorem does not apply, or why ``horizon`` is ``None``; empty when all is well.
    n_sensors : int
        ``p``, for reference.
    """

    eigenvalues: np.ndarray
    supports: np.ndarray
    margins: np.ndarray
    max_correctable: int | None
    upper_bound: int
    q: int | None
    horizon: int | None
    theorem_applies: bool
    reasons: tuple[str, ...]
    n_sensors: int

    def __post_init__(self) -> None:
        freeze_arrays(self, "eigenvalues", "supports", "margins")

    def for_q(self, q: int) -> CorrectabilityReport:
        """The same analysis with Theorem 1's horizon for another ``q`` (what
        ``analyze(system, q=q)`` gives, without decomposing ``A`` again: the horizon depends
        on the supports, ``p`` and ``q`` alone).

        Raises
        ------
        InputError
            If ``q`` is not in ``[0, ⌈p/2 − 1⌉]``.
        """
        q = as_int("q", q, low=0, high=max_correctable(self.n_sensors))
        if q == self.q:
            return self
        reasons = self.reasons
        if self.theorem_applies and self.horizon is None:
            reasons = reasons[:-1]  # the last reason is about self.q
        horizon, why = _horizon_for(self.supports, self.n_sensors, self.upper_bound,
                                    self.theorem_applies, q)
        return dataclasses.replace(self, q=q, horizon=horizon,
                                   reasons=reasons if why is None else (*reasons, why))

    def to_dict(self) -> dict:
        """Plain JSON-ready dictionary (complex eigenvalues as ``[re, im]`` pairs)."""
        return {
            "eigenvalues": [[float(z.real), float(z.imag)] for z in self.eigenvalues],
            "supports": [int(s) for s in self.supports],
            "margins": [float(m) for m in self.margins],
            "max_correctable": self.max_correctable,
            "upper_bound": self.upper_bound,
            "q": self.q,
            "horizon": self.horizon,
            "theorem_applies": self.theorem_applies,
            "reasons": list(self.reasons),
            "n_sensors": self.n_sensors,
        }


def unit_scale(M: np.ndarray) -> float:
    """A power of two ``c`` (so ``M·c`` is exact) with ``max |M·c|`` in ``[1/2, 1)``, as far as
    a finite ``c`` reaches (subnormal ``M``); 1 for ``M = 0``."""
    big = float(np.abs(M).max()) if M.size else 0.0
    if big == 0:
        return 1.0
    return math.ldexp(1.0, min(-math.frexp(big)[1], 1000))


def _eigen_supports(A: np.ndarray, C: np.ndarray):
    lam, V = np.linalg.eig(A)
    order = np.lexsort((lam.imag, lam.real))
    lam, V = lam[order], V[:, order]
    # supports and margins are scale-free: C by a power of two near 1 (exact), so C V cannot
    # overflow (C entries of 1e308)
    C = C * unit_scale(C)
    CV = C @ V
    norms = np.linalg.norm(CV, axis=0)
    with np.errstate(invalid="ignore", divide="ignore"):
        normalised = np.where(norms > 0, np.abs(CV) / np.where(norms > 0, norms, 1.0), 0.0)
    scale = max(np.linalg.norm(C, 2), np.finfo(float).tiny)
    observable_mode = norms > SUPPORT_RTOL * scale
    supports = np.where(observable_mode, (normalised > SUPPORT_RTOL).sum(axis=0), 0)
    margins = np.where(observable_mode, normalised.min(axis=0), 0.0)
    return lam, supports.astype(int), margins


def theorem1_horizon(supports: object, n_sensors: int, q: int) -> int:
    """Theorem 1's window length ``T`` for supports ``s_i`` and ``q`` attacked sensors per step.

    For each ``m = 2..n`` the worst ``m``-subset of the supports is a run of ``m`` consecutive
    sorted values; ``T_S = ((m − 2) p + min S) / (max S − 2q)``; ``T_m`` is the smallest integer
    strictly above every ``T_S``; ``T = max(n, T_2, …, T_n)``.

    Raises
    ------
    InputError
        If some support is ``≤ 2q`` (the theorem gives no horizon then).
    """
    s = np.sort(np.asarray(supports, dtype=int))
    n, p = s.size, as_int("n_sensors", n_sensors, low=1)
    q = as_int("q", q, low=0)
    if s.size == 0 or s[0] <= 2 * q:
        raise InputError(
            f"supports must all exceed 2q={2 * q}; got min {s.min() if s.size else None}"
        )
    T = n
    for m in range(2, n + 1):
        # runs of m consecutive sorted supports: min = s[i], max = s[i+m-1]
        ts = ((m - 2) * p + s[: n - m + 1]) / (s[m - 1 :] - 2 * q)
        T = max(T, math.floor(float(ts.max())) + 1)
    return T


def analyze(system: LTISystem, q: int | None = None) -> CorrectabilityReport:
    """Eigenvector test of Theorem 1: supports, margins, correctable ``q`` and horizon.

    Parameters
    ----------
    system : LTISystem or python-control StateSpace
        The closed loop ``A`` and the sensors ``C``.
    q : int, optional
        Attacked sensors per step to give the horizon for; default ``max_correctable`` (or the
        eigenvector bound when that is unknown). Must be in ``[0, ⌈p/2 − 1⌉]``.

    Returns
    -------
    CorrectabilityReport

    Raises
    ------
    InputError
        If ``system`` is neither an LTISystem nor a StateSpace, or ``q`` is out of range.

    Notes
    -----
    Repeated, complex or non-positive eigenvalues void Theorem 1; the report then says so in
    ``reasons`` and gives ``horizon=None`` rather than a number the theorem does not back. The
    supports are still reported: ``floor((min s − 1)/2)`` bounds the correctable ``q`` from above
    in every case.

    References
    ----------
    Chang, Qie et al., "Secure Estimation for Unmanned Aerial Vehicles against Adversarial Cyber
    Attacks", ICAS 2016, Theorem 1 and Proposition 1.
    """
    system = as_system(system)
    A, C = system.A, system.C
    n, p = system.n_states, system.n_sensors
    q_limit = max_correctable(p)
    if q is not None:
        q = as_int("q", q, low=0, high=q_limit)

    lam, supports, margins = _eigen_supports(A, C)
    reasons: list[str] = []
    scale = max(np.abs(lam).max(), np.finfo(float).tiny)
    rank_obs = np.linalg.matrix_rank(system.observability(n))
    observable = rank_obs == n
    if not observable:
        reasons.append(
            f"(A, C) is not observable: rank of the observability matrix is {rank_obs} < n={n}"
        )
    rank_C = np.linalg.matrix_rank(C)
    if rank_C < min(C.shape):
        reasons.append(f"C is not full rank (rank {rank_C} < {min(C.shape)})")
    if np.any(np.abs(lam.imag) > EIG_RTOL * scale):
        reasons.append("A has complex eigenvalues")
    if np.any(lam.real <= EIG_RTOL * scale):
        reasons.append("A has non-positive eigenvalues")
    gaps = np.abs(np.diff(lam))
    if n > 1 and np.any(gaps <= EIG_RTOL * scale):
        reasons.append("A has repeated eigenvalues")
    theorem_applies = not reasons

    upper_bound = -1 if not observable or supports.min() == 0 else int((supports.min() - 1) // 2)
    upper_bound = min(upper_bound, q_limit)
    if theorem_applies or upper_bound == 0:
        max_q: int | None = upper_bound if upper_bound >= 0 else None
    else:
        max_q = None

    q_used = q if q is not None else (max_q if max_q is not None else max(upper_bound, 0))
    if not theorem_applies:
        reasons.append("Theorem 1 does not apply: no horizon is given")
    horizon, why = _horizon_for(supports, p, upper_bound, theorem_applies, q_used)
    if why is not None:
        reasons.append(why)

    return CorrectabilityReport(
        eigenvalues=lam,
        supports=supports,
        margins=margins,
        max_correctable=max_q,
        upper_bound=upper_bound,
        q=q_used,
        horizon=horizon,
        theorem_applies=theorem_applies,
        reasons=tuple(reasons),
        n_sensors=p,
    )


def _horizon_for(supports: np.ndarray, p: int, upper_bound: int, theorem_applies: bool,
                 q: int) -> tuple[int | None, str | None]:
    """Theorem 1's horizon for ``q`` and, when there is none for a reason about ``q``, that
    reason (None, None when the theorem does not apply: :func:`analyze` says why)."""
    if not theorem_applies:
        return None, None
    if q > upper_bound:
        return None, (f"q={q} is not correctable: some support is <= 2q={2 * q} "
                      f"(min support {supports.min()})")
    return theorem1_horizon(supports, p, q), None


def min_support_over_window(system: LTISystem, horizon: int, *, max_subsets: int = 200_000) -> int:
    """Exact ``min_{z ≠ 0} |supp(Φ z)|`` for a small system, by enumeration.

    Condition (iii) of Theorem 1 holds for ``q`` exactly when this exceeds ``2 q T``. A minimiser
    ``z`` vanishes on a set of rows of rank ``n − 1``, so it is the null vector of some ``n − 1``
    linearly independent rows of Φ: the function enumerates those ``C(pT, n − 1)`` subsets. An
    entry counts as zero when ``|Φ_j z| ≤ SUPPORT_RTOL · ‖Φ_j‖ ‖z‖`` (row-relative, so late rows of
    a stable system are not dismissed for being small).

    Raises
    ------
    InputError
        If the enumeration would exceed ``max_subsets`` subsets (the system is too large).
    """
    system = as_system(system)
    T = as_int("horizon", horizon, low=1)
    Phi = system.observability(T)
    rows, n = Phi.shape
    if np.linalg.matrix_rank(Phi) < n:
        return 0  # some z != 0 has Phi z = 0
    if n == 1:
        return int(np.count_nonzero(Phi[:, 0]))  # |Φ_j z| > SUPPORT_RTOL·|Φ_j||z| iff Φ_j ≠ 0
    count = math.comb(rows, n - 1)
    if count > max_subsets:
        raise InputError(
            f"horizon={T} gives {count} row subsets for n={n}; expected at most "
            f"max_subsets={max_subsets} (the exact check is for small systems)"
        )
    row_norms = np.linalg.norm(Phi, axis=1)
    best = rows
    for subset in itertools.combinations(range(rows), n - 1):
        sub = Phi[list(subset)]
        _, sv, vt = np.linalg.svd(sub)
        if sv[-1] <= SUPPORT_RTOL * sv[0]:
            continue  # dependent rows: their null space has dimension > 1, covered elsewhere
        z = vt[-1]
        support = int((np.abs(Phi @ z) > SUPPORT_RTOL * row_norms).sum())
        best = min(best, support)
    return best


@dataclass(frozen=True, slots=True)
class SensorLossReport:
    """How well a window determines ``x0`` when ``q`` sensors are lost for the whole window.

    Attributes
    ----------
    q : int
    horizon : int
    sigma_min : float
        ``min_S σ_min(Φ_{−S})`` over sensor sets ``S`` of size ``q``: with measurement noise of
        standard deviation ``σ`` on the remaining rows, ``x0`` is determined only to about
        ``σ / sigma_min`` along the worst direction, whatever the decoder.
    worst_sensors : tuple of str
        The set ``S`` that attains it.
    worst_direction : ndarray, shape (n_states,)
        The unit state direction seen least by the other sensors.
    """

    q: int
    horizon: int
    sigma_min: float
    worst_sensors: tuple[str, ...]
    worst_direction: np.ndarray

    def __post_init__(self) -> None:
        freeze_arrays(self, "worst_direction")


def sensor_loss_conditioning(system: LTISystem, horizon: int, q: int) -> SensorLossReport:
    """Noise sensitivity of ``x0`` when the attacker holds the same ``q`` sensors all window long.

    Theorem 1's supports say whether ``x0`` is identifiable; this says how well, under noise: an
    attacked sensor carries no information, so what is left is Φ without those sensors' rows.
    A full-support design whose cross-couplings are tiny is secure on paper and blind in practice.

    Raises
    ------
    InputError
        If ``q`` is not in ``[0, n_sensors − 1]`` or ``horizon`` is not a positive integer.
    """
    system = as_system(system)
    q = as_int("q", q, low=0, high=system.n_sensors - 1)
    T = as_int("horizon", horizon, low=1)
    losses = sensor_losses(system, T, q)
    smin, lost, direction = losses[0]
    names = tuple(system.sensor_names[i] for i in lost)  # type: ignore[index]
    return SensorLossReport(q, T, smin, names, direction)


def sensor_losses(system: LTISystem, horizon: int, q: int) -> list[tuple[float, tuple, np.ndarray]]:
    """``(σ_min, lost sensor indices, worst unit direction)`` for every set of ``q`` sensors held
    all window, smallest ``σ_min`` first (ties in the order of ``itertools.combinations``)."""
    system = as_system(system)
    p, n = system.n_sensors, system.n_states
    blocks = system.observability(horizon).reshape(horizon, p, n)
    out = []
    for lost in itertools.combinations(range(p), q):
        keep = [i for i in range(p) if i not in lost]
        M = blocks[:, keep, :].reshape(-1, n)
        # vt[-1]: a null vector. Full vt only with fewer rows than states: the full SVD also
        # builds U, (rows × rows), quadratic in the horizon
        _, sv, vt = np.linalg.svd(M, full_matrices=M.shape[0] < n)
        smin = float(sv[-1]) if sv.size == n else 0.0  # fewer rows than states: rank deficient
        out.append((smin, lost, vt[-1].copy()))
    out.sort(key=lambda item: item[0])
    return out


def certified_budget(system: LTISystem, horizon: int) -> tuple[int, int] | None:
    """The budget form of Theorem 1 at a horizon: ``(q, K = q·T)`` or None.

    The uniqueness argument does not depend on how the attacked entries are spread over the
    window (the paper's remark at the end of Section III): where Theorem 1 gives condition
    (iii), ``|supp(Φz)| > 2qT`` for every ``z ≠ 0``, two explanations of a window with at most
    ``K = qT`` attacked entries each agree on at least ``Tp − 2K`` rows, so their difference is
    0 — any attack with ``Σ_k |supp(e(k))| ≤ qT`` is correctable, bursts of ``2q`` (or more)
    sensors at some steps included. ``q`` is the largest value ``≤ max_correctable`` whose
    Theorem-1 horizon is at most ``horizon``; None when Theorem 1 does not apply (or ``q = 0``).
    For small systems :func:`min_support_over_window` gives the exact support, whose half bounds
    the budget from above.

    Raises
    ------
    InputError
        If ``system`` is neither an LTISystem nor a StateSpace, or ``horizon`` is not a
        positive integer.
    """
    system = as_system(system)
    T = as_int("horizon", horizon, low=1)
    rep = analyze(system)
    if not rep.theorem_applies or not rep.max_correctable:
        return None
    for q in range(rep.max_correctable, 0, -1):
        if theorem1_horizon(rep.supports, system.n_sensors, q) <= T:
            return q, q * T
    return None
