"""How much of Theorem 1's security survives noise: conditioning of the window under attack.

:func:`analyze` says whether ``x0`` is identifiable with ``q`` attacked sensors per step; this
says how well, with sensor noise, and which decoder is safe. ``robustness`` reports

- the worst persistent loss of ``q`` sensors (their rows gone all window) and the noise it
  leaves on ``x0`` (``noise_std / σ_min``), whatever the decoder;
- the radius within which the l0 answer is unique, ``2·tol·√rows / σ`` (the l0 decoder's
  bound; ``σ`` the smallest singular value of ``(p − 2q)T`` rows left clean by two
  explanations): exact over persistent losses of ``2q`` sensors, sampled over row sets that
  change every step (a lower bound on the radius);
- an l1 indicator: a lower bound on ``max_z Σ_k top_q(|(Φz)_k|) / ‖Φz‖₁``, with its witness.
  At ``≥ 1/2`` the attack ``e = −(Φz)`` on each step's ``q`` largest entries makes
  ``x0 − z`` explain the window at least as cheaply in l1 as ``x0``: l1 (``method="lad"``) is
  defeated, whatever the scale of ``z``.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np
import scipy.optimize as sopt

from ._validation import InputError, as_int, as_positive_float, as_rng, freeze_arrays
from .analysis import max_correctable, sensor_losses, unit_scale
from .systems import LTISystem, as_system

__all__ = ["L0_TOL_PER_NOISE", "L1_BREAK_RATIO", "MAX_WINDOW_ROWS", "RobustnessReport",
           "robustness"]

#: The l0 decoder's consistency threshold per unit of sensor noise std (``tol ≈ 4σ``).
L0_TOL_PER_NOISE = 4.0
#: The l1 ratio at which some ``q``-per-step attack defeats l1 decoding.
L1_BREAK_RATIO = 0.5
#: The longest window :func:`robustness` takes, in rows ``horizon · n_sensors``: its work grows
#: with the rows (a linear program over them per ascent step, a descent over the steps), to
#: several seconds at this size; Theorem 1's horizons are tens of steps.
MAX_WINDOW_ROWS = 10_000
_ASCENT_ITERS = 30
_TINY = np.finfo(float).tiny


@dataclass(frozen=True, slots=True)
class RobustnessReport:
    """Noise robustness of secure estimation on one window (see :func:`robustness`).

    Attributes
    ----------
    q, horizon : int
        Attacked sensors per step and window length.
    noise_std : float
        Sensor noise standard deviation the figures are for.
    loss_sigma_min : float
        ``min_S σ_min(Φ without the rows of S)`` over sets ``S`` of ``q`` sensors.
    loss_sensors : tuple of str
        The worst such ``S``.
    x0_noise : float
        ``noise_std / loss_sigma_min``: the standard deviation of the least-squares ``x0`` along
        its worst direction when the attacker holds ``loss_sensors`` all window (no decoder
        does better on that set).
    l0_tol : float
        ``L0_TOL_PER_NOISE · noise_std``, the l0 threshold the radii are for.
    l0_rows : int
        ``(p − 2q) T``: rows two explanations both call clean.
    l0_sigma_persistent : float
        ``σ_min`` of the worst persistent loss of ``2q`` sensors (exact over those sets).
    l0_sensors_persistent : tuple of str
        That set of ``2q`` sensors.
    l0_sigma_sampled : float
        The smallest ``σ_min`` found over row sets losing ``2q`` sensors that change every step
        (coordinate descent from the persistent sets and random ones): an upper bound on the
        true minimum, so the radius it gives is a lower bound on the worst radius.
    l0_radius_persistent, l0_radius : float
        ``2·l0_tol·√l0_rows / σ`` for the persistent and for the smallest σ found: the l0 answer
        is unique up to ``l0_radius`` (state norm; metres on positions) at this noise.
    l1_ratio : float
        A lower bound (multistart ascent) on ``max_z Σ_k top_q |(Φz)_k| / ‖Φz‖₁``.
    l1_witness : ndarray, shape (n_states,)
        The ``z`` that attains it (``‖Φz‖₁ = 1``).
    l1_defeated : bool
        ``l1_ratio ≥ L1_BREAK_RATIO``: the coordinated attack of :meth:`l1_attack` defeats l1.
    l1_support : ndarray of bool, shape (horizon, n_sensors)
        The attacked entries of that attack (the ``q`` largest ``|(Φz)_k|`` of each step).
    l1_sensors : tuple of str
        The sensors the attack uses, most used first.
    sensor_names : tuple of str
    """

    q: int
    horizon: int
    noise_std: float
    loss_sigma_min: float
    loss_sensors: tuple[str, ...]
    x0_noise: float
    l0_tol: float
    l0_rows: int
    l0_sigma_persistent: float
    l0_sensors_persistent: tuple[str, ...]
    l0_sigma_sampled: float
    l0_radius_persistent: float
    l0_radius: float
    l1_ratio: float
    l1_witness: np.ndarray
    l1_defeated: bool
    l1_support: np.ndarray
    l1_sensors: tuple[str, ...]
    sensor_names: tuple[str, ...]

    def __post_init__(self) -> None:
        freeze_arrays(self, "l1_witness", "l1_support")

    def l1_attack(self, system: LTISystem, scale: float = 1.0) -> np.ndarray:
        """The coordinated attack ``E`` (shape (horizon, n_sensors)) built from the witness.

        ``E = −scale·(Φz)`` on :attr:`l1_support`, zero elsewhere: ``Φx0 + E`` equals
        ``Φ(x0 − scale·z)`` plus ``scale·(Φz)`` off the support, whose l1 norm is not larger
        than ``‖E‖₁`` when :attr:`l1_defeated`.
        """
        system = as_system(system)
        w = (system.observability(self.horizon) @ self.l1_witness).reshape(self.horizon, -1)
        return np.where(self.l1_support, -scale * w, 0.0)

    def to_dict(self) -> dict:
        """Plain JSON-ready dictionary (an infinite figure as ``None``: JSON has no infinity)."""
        def finite(v: float) -> float | None:
            return v if math.isfinite(v) else None

        return {
            "q": self.q,
            "horizon": self.horizon,
            "noise_std": self.noise_std,
            "loss_sigma_min": self.loss_sigma_min,
            "loss_sensors": list(self.loss_sensors),
            "x0_noise": finite(self.x0_noise),
            "l0_tol": self.l0_tol,
            "l0_rows": self.l0_rows,
            "l0_sigma_persistent": self.l0_sigma_persistent,
            "l0_sensors_persistent": list(self.l0_sensors_persistent),
            "l0_sigma_sampled": self.l0_sigma_sampled,
            "l0_radius_persistent": finite(self.l0_radius_persistent),
            "l0_radius": finite(self.l0_radius),
            "l1_ratio": self.l1_ratio,
            "l1_witness": self.l1_witness.tolist(),
            "l1_defeated": self.l1_defeated,
            "l1_sensors": list(self.l1_sensors),
        }

    def summary(self) -> str:
        """A few lines for people: the three figures and what they mean."""
        lost = ", ".join(self.loss_sensors) or "none"
        lines = [
            f"robustness at q={self.q}, T={self.horizon}, noise std {self.noise_std:g}:",
            f"  worst persistent loss of {self.q} ({lost}): sigma_min {self.loss_sigma_min:.3g}"
            f" -> x0 noise {self.x0_noise:.3g}",
        ]
        l0_lost = ", ".join(self.l0_sensors_persistent) or "none"
        if math.isinf(self.l0_radius):
            lines.append(
                f"  l0 not unique at any noise: losing {l0_lost} all window (or a per-step "
                f"set) leaves rows of rank < n at working precision (tol {self.l0_tol:g})")
        else:
            lines.append(
                f"  l0 unique up to {self.l0_radius:.3g} (tol {self.l0_tol:g}; sigma_min "
                f"{self.l0_sigma_persistent:.3g} losing {l0_lost} all window, "
                f"{self.l0_sigma_sampled:.3g} over per-step sets)")
        verdict = (f"defeated by a {self.q}-per-step attack on {', '.join(self.l1_sensors)}"
                   if self.l1_defeated else f"not shown defeated (< {L1_BREAK_RATIO:g})")
        lines.append(f"  l1 ratio >= {self.l1_ratio:.3f}: l1 {verdict}")
        return "\n".join(lines)


def robustness(
    system: LTISystem,
    horizon: int,
    q: int,
    *,
    noise_std: float = 0.01,
    n_samples: int = 8,
    n_starts: int = 8,
    n_ascents: int = 4,
    rng: object = 0,
) -> RobustnessReport:
    """Noise robustness of secure estimation over a window of ``horizon`` steps.

    Parameters
    ----------
    system : LTISystem or python-control StateSpace
        The closed loop ``A`` and sensors ``C`` the decoder sees.
    horizon : int
        Window length ``T``, at most ``MAX_WINDOW_ROWS / n_sensors``.
    q : int
        Attacked sensors per step, in ``[0, ⌈p/2 − 1⌉]``.
    noise_std : float
        Sensor noise standard deviation (the x0 noise and the l0 radius scale with it).
    n_samples : int
        Random starts of the search over per-step row sets (besides the persistent ones).
    n_starts : int
        Random starts of the l1 ascent, besides the worst directions of every persistent loss
        of ``q`` sensors.
    n_ascents : int
        The ascent runs from this many starts, those with the largest ratio (each run is a
        few linear programs).
    rng : Generator, int or None
        Seed of the random starts; deterministic for a given seed.

    Returns
    -------
    RobustnessReport

    Raises
    ------
    InputError
        If ``system`` is neither an LTISystem nor a StateSpace, or ``horizon``, ``q``,
        ``noise_std`` or the counts are out of range.

    Notes
    -----
    The l1 ratio is maximised by successive linearisation: at ``z`` the numerator
    ``Σ_k top_q |(Φz)_k|`` is convex, its linearisation ``cᵀz`` (``c`` the signed rows of the
    current top entries) is a minorant, and ``max cᵀz`` over ``‖Φz‖₁ ≤ 1`` (a linear program)
    gives a vertex with a ratio at least as large; the maximum of a convex function over that
    polytope is at a vertex, so on small systems the ascent reaches it.
    """
    system = as_system(system)
    p, n = system.n_sensors, system.n_states
    T = as_int("horizon", horizon, low=1)
    if T * p > MAX_WINDOW_ROWS:
        raise InputError(
            f"horizon={T} gives a window of {T * p} rows on {p} sensors; expected at most "
            f"MAX_WINDOW_ROWS={MAX_WINDOW_ROWS} (horizon <= {MAX_WINDOW_ROWS // p})"
        )
    q = as_int("q", q, low=0, high=max_correctable(p))
    noise_std = as_positive_float("noise_std", noise_std)
    n_samples = as_int("n_samples", n_samples, low=0)
    n_starts = as_int("n_starts", n_starts, low=0)
    n_ascents = as_int("n_ascents", n_ascents, low=1)
    gen = as_rng(rng)
    names = tuple(system.sensor_names)  # type: ignore[arg-type]
    Phi = system.observability(T)
    blocks = Phi.reshape(T, p, n)

    losses = sensor_losses(system, T, q)
    loss_sigma, loss_lost, _ = losses[0]
    x0_noise = noise_std / loss_sigma if loss_sigma > 0 else math.inf

    rows = (p - 2 * q) * T
    # on Φ·c (c below: a power of two bringing max |Φ| near 1), where the descent's Gram
    # matrices neither overflow (C ~ 1e300) nor underflow to 0 (C ~ 1e-300); σ(Φ) = σ(Φ·c) / c
    c = unit_scale(Phi)
    sig_persistent, lost_persistent, sig_sampled = _l0_sigmas(blocks * c, 2 * q, n_samples, gen)
    sig_persistent, sig_sampled = sig_persistent / c, sig_sampled / c
    tol = L0_TOL_PER_NOISE * noise_std

    def radius(sigma: float) -> float:
        return 2.0 * tol * math.sqrt(rows) / sigma if sigma > 0 else math.inf

    # starts of the l1 ascent: the directions the other sensors see least, one per lost set
    directions = [d for _, _, d in losses]
    # the ratio does not change with the scale of Φ, the LP solver's tolerances do (absolute:
    # at C ~ 1e-300 every step looked optimal): the ascent runs on Φ·c too, and
    # ‖(Φ·c) z‖₁ = 1 gives the witness c·z
    ratio, z, support = _l1_ratio(Phi * c, T, p, q, directions, n_starts, n_ascents, gen)
    with np.errstate(over="ignore"):
        z = z * c
    if not np.isfinite(z).all():  # ‖Φz‖₁ = 1 needs |z| ~ 1 / max |Φ|
        raise InputError(
            f"the window's Φ is too small for the l1 witness (max |C A^k| = "
            f"{float(np.abs(Phi).max()):.3g}: z with ‖Φz‖₁ = 1 exceeds the float range); "
            "expected a model whose outputs are above ~1e-300: rescale the sensors"
        )
    counts = support.sum(axis=0)
    used = tuple(names[i] for i in np.argsort(-counts, kind="stable") if counts[i] > 0)
    return RobustnessReport(
        q=q,
        horizon=T,
        noise_std=noise_std,
        loss_sigma_min=loss_sigma,
        loss_sensors=tuple(names[i] for i in loss_lost),
        x0_noise=x0_noise,
        l0_tol=tol,
        l0_rows=rows,
        l0_sigma_persistent=sig_persistent,
        l0_sensors_persistent=tuple(names[i] for i in lost_persistent),
        l0_sigma_sampled=sig_sampled,
        l0_radius_persistent=radius(sig_persistent),
        l0_radius=radius(min(sig_persistent, sig_sampled)),
        l1_ratio=ratio,
        l1_witness=z,
        l1_defeated=ratio >= L1_BREAK_RATIO,
        l1_support=support,
        l1_sensors=used,
        sensor_names=names,
    )


# ----------------------------------------------------------------------------------------- l0
def _sigma_min(M: np.ndarray, n: int) -> float:
    """Smallest of the ``n`` singular values of ``M``; 0 below the rank tolerance
    ``σ_max · max(M.shape) · ε`` (NumPy's ``matrix_rank``), where the computed value is only
    rounding and would give a radius that changes with the BLAS."""
    sv = np.linalg.svd(M, compute_uv=False)
    if sv.size < n:
        return 0.0
    return float(sv[-1]) if sv[-1] > sv[0] * max(M.shape) * np.finfo(float).eps else 0.0


def _l0_sigmas(blocks: np.ndarray, lost: int, n_samples: int, gen: np.random.Generator):
    """(σ of the worst persistent loss, its sensors, smallest σ found over per-step losses)."""
    T, p, n = blocks.shape
    sets = [tuple(s) for s in itertools.combinations(range(p), lost)]
    keeps = [np.array([i for i in range(p) if i not in s], dtype=int) for s in sets]

    def stacked(choice) -> np.ndarray:
        return np.concatenate([blocks[k, keeps[c]] for k, c in enumerate(choice)])

    persistent = [_sigma_min(stacked([c] * T), n) for c in range(len(sets))]
    worst = int(np.argmin(persistent))
    if lost == 0 or len(sets) == 1:
        return persistent[worst], sets[worst], persistent[worst]
    # Coordinate descent on the Gram matrix Σ_k Φ_kᵀΦ_k over the clean rows of each step:
    # at each step, the lost set that lowers λ_min the most (the final σ recomputed by SVD).
    grams = np.einsum("kcri,kcrj->kcij",
                      np.stack([blocks[:, kp] for kp in keeps], axis=1),
                      np.stack([blocks[:, kp] for kp in keeps], axis=1))  # (T, sets, n, n)
    starts = [[c] * T for c in np.argsort(persistent)[:3]]
    starts += [list(gen.integers(len(sets), size=T)) for _ in range(n_samples)]
    best = persistent[worst]
    for choice in starts:
        total = grams[np.arange(T), choice].sum(axis=0)
        for _ in range(4):
            changed = False
            for k in range(T):
                base = total - grams[k, choice[k]]
                vals = np.linalg.eigvalsh(base[None] + grams[k])[:, 0]
                c = int(np.argmin(vals))
                if c != choice[k] and vals[c] < vals[choice[k]] - 1e-15 * abs(vals[choice[k]]):
                    choice[k], total, changed = c, base + grams[k, c], True
            if not changed:
                break
        best = min(best, _sigma_min(stacked(choice), n))
    return persistent[worst], sets[worst], best


# ----------------------------------------------------------------------------------------- l1
def _top_q_mask(w: np.ndarray, q: int) -> np.ndarray:
    """Boolean mask of the ``q`` largest ``|w|`` entries of each row (ties by index)."""
    mask = np.zeros(w.shape, dtype=bool)
    if q > 0:
        idx = np.argsort(-np.abs(w), axis=1, kind="stable")[:, :q]
        np.put_along_axis(mask, idx, True, axis=1)
    return mask


def _ratio(Phi: np.ndarray, z: np.ndarray, T: int, p: int, q: int) -> tuple[float, np.ndarray]:
    w = (Phi @ z).reshape(T, p)
    total = float(np.abs(w).sum())
    mask = _top_q_mask(w, q)
    return (float(np.abs(w[mask]).sum()) / total if total > 0 else 0.0), mask


def _l1_ratio(Phi, T, p, q, directions, n_starts, n_ascents, gen):
    """Multistart ascent on ``Σ_k top_q |(Φz)_k| / ‖Φz‖₁`` (see :func:`robustness`)."""
    R, n = Phi.shape
    if q == 0:
        z = np.asarray(directions[0], dtype=float)
        return 0.0, z / max(np.abs(Phi @ z).sum(), _TINY), np.zeros((T, p), dtype=bool)
    starts = []
    for z in [np.asarray(d, dtype=float) for d in directions] + [
            gen.normal(size=n) for _ in range(n_starts)]:
        norm = np.abs(Phi @ z).sum()
        if np.isfinite(norm) and norm > _TINY:
            starts.append((*_ratio(Phi, z / norm, T, p, q), z / norm))
    starts.sort(key=lambda s: -s[0])
    best = (-1.0, np.zeros((T, p), dtype=bool), np.zeros(n))
    for value, mask, z in starts[:n_ascents]:
        for _ in range(_ASCENT_ITERS):
            w = (Phi @ z).reshape(T, p)
            c = (np.sign(w) * mask).reshape(-1) @ Phi
            z_lp = _max_over_l1_ball(Phi, c)
            if z_lp is None:
                break
            norm = np.abs(Phi @ z_lp).sum()
            if norm <= _TINY:
                break
            z_new = z_lp / norm
            new_value, new_mask = _ratio(Phi, z_new, T, p, q)
            if new_value <= value + 1e-12:
                break
            z, value, mask = z_new, new_value, new_mask
        if value > best[0]:
            best = (value, mask, z)
    return best[0], best[2], best[1]


def _max_over_l1_ball(Phi: np.ndarray, c: np.ndarray) -> np.ndarray | None:
    """A maximiser of ``cᵀz`` over ``‖Φz‖₁ ≤ 1`` (up to a positive scale), or None when the
    solver has no answer.

    Solved as its dual, ``max μ  s.t.  Φᵀλ = μ c,  −1 ≤ λ ≤ 1``: ``n`` equality rows over the
    ``R = T·p`` box-bounded ``λ``, where the primal form (``Φz ≤ t``, ``−Φz ≤ t``, ``Σt ≤ 1``)
    has ``2R + 1`` rows over ``n + R`` columns, a dense matrix and a solve time that grow
    with ``R²``. The dual's equality multipliers are the ``z`` of
    ``min ‖Φz‖₁  s.t.  cᵀz = 1``, the same direction as the primal's maximiser.
    """
    R, n = Phi.shape
    sol = sopt.linprog(np.concatenate([np.zeros(R), [-1.0]]),  # minimise −μ
                       A_eq=np.hstack([Phi.T, -c[:, None]]), b_eq=np.zeros(n),
                       bounds=[(-1.0, 1.0)] * R + [(None, None)], method="highs")
    if sol.status != 0 or not -sol.fun > 0:
        return None
    z = np.asarray(sol.eqlin.marginals, dtype=float)
    side = float(c @ z)
    return z / side if side != 0 else None
