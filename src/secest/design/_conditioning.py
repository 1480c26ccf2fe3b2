"""The sensor-loss problem of the secure design (``objective="conditioning"``), for SLSQP.

Maximise a smooth minimum of ``log σ_S`` (:class:`~.sensor_loss.SensorLoss`: Φ without each set
``S`` of ``q`` sensors) subject to a floor on the support margin (a smooth minimum of the
normalised entries, kept above ``margin_floor``), the cost and gain budgets and the pole
separation. SLSQP's iterates wander in and out of the feasible set, so every point evaluated is
checked against the real requirements and the best feasible one is kept.
"""

from __future__ import annotations

import warnings

import numpy as np
import scipy.optimize as sopt

from ._margin import FAIL, fill_budget_rows
from .sensor_loss import SensorLoss

__all__ = ["ConditioningProblem", "maximise_conditioning"]

#: Temperature of the smooth minimum of ``log σ_S`` (natural-log units).
SIGMA_TAU = 0.05
#: Temperature of the smooth minimum of the entries, in units of ``margin_floor``.
ENTRY_TAU = 0.05
#: Weight of the constraint violation when the screened starts are ranked.
MERIT_WEIGHT = 10.0


class ConditioningProblem:
    """Objective, constraints and their Jacobians over ``z = [δ (n), a (n (m − 1))]``.

    Constraint rows ``g(z) ≥ 0``: the smooth-minimum entry over ``margin_floor`` minus one, the
    cost budget, the gain budget (if any), the pole separations. The optimiser's budgets are
    ``inner`` (a little tighter); ``best`` holds the feasible point with the largest
    ``min σ_S`` met so far against the real ones.
    """

    FAIL = FAIL

    def __init__(self, es, loss: SensorLoss, ref_lqr, *, cost_budget, gain_budget,
                 min_separation, margin_floor, max_shift, inner):
        self.es, self.loss, self.lqr = es, loss, ref_lqr
        self.cost_budget, self.gain_budget = cost_budget, gain_budget
        self.min_sep, self.floor, self.max_shift = min_separation, margin_floor, max_shift
        self.inner = inner
        self.n_rows = 2 + (gain_budget is not None) + (es.n - 1)
        self.best: tuple[float, np.ndarray | None] = (-np.inf, None)
        self._key: bytes | None = None
        self._cache: tuple | None = None

    def reset_best(self) -> None:
        self.best = (-np.inf, None)

    def _compute(self, z: np.ndarray):
        key = z.tobytes()
        if key == self._key and self._cache is not None:
            return self._cache
        es = self.es
        width = z.size
        try:
            with np.errstate(all="ignore"):
                ev = es.evaluate(z, jac=True)
                sig, f, H_A = self.loss.smooth_min(ev["poles"], ev["V"], ev["Vinv"], SIGMA_TAU)
                df = es.gradient(es.B.T @ H_A, ev)  # ∂f/∂G = Bᵀ ∂f/∂A
        except np.linalg.LinAlgError:
            ev = None
        if ev is None or not (np.isfinite(f) and np.isfinite(df).all()):
            out = (self.FAIL, np.zeros(width), np.full(self.n_rows, self.FAIL),
                   np.zeros((self.n_rows, width)))
            self._key, self._cache = key, out
            return out
        vals = np.empty(self.n_rows)
        jac = np.zeros((self.n_rows, width))
        floor = self.floor * (1 + self.inner)
        # smooth minimum of the entries / floor: −τ log Σ exp(−e/τ), below the true minimum
        ent = ev["entries"] / floor
        w = np.exp(-(ent - ent.min()) / ENTRY_TAU)
        vals[0] = ent.min() - ENTRY_TAU * np.log(w.sum()) - 1.0
        w /= w.sum()
        d_ent = np.einsum("ij,ijk->ik", w, ev["d_entries"]) / floor  # per mode (δ_i, a_i)
        jac[0] = es._flatten(d_ent)
        fill_budget_rows(ev, vals, jac, 1, self.lqr, self.cost_budget, self.gain_budget,
                         self.min_sep, shrink=self.inner)
        self._track(z, ev, sig)
        out = (f, df, vals, jac)
        self._key, self._cache = key, out
        return out

    def _track(self, z: np.ndarray, ev: dict, sig: np.ndarray) -> None:
        n = self.es.n
        feasible = (
            np.isfinite(sig).all()
            and ev["entries"].min() >= self.floor
            and ev["cost"] <= self.cost_budget * self.lqr.cost
            and (self.gain_budget is None
                 or ev["gain_norm"] <= self.gain_budget * self.lqr.gain_norm)
            and (n == 1 or np.diff(ev["poles"]).min() >= self.min_sep)
            and np.abs(z[:n]).max() <= self.max_shift
        )
        if feasible and sig.min() > self.best[0]:
            self.best = (float(sig.min()), z.copy())

    def objective(self, z):
        return -self._compute(z)[0]

    def objective_grad(self, z):
        return -self._compute(z)[1]

    def values(self, z):
        return self._compute(z)[2]

    def jacobian(self, z):
        return self._compute(z)[3]

    def merit(self, z) -> float:
        """Smooth-minimum ``log σ`` less ``MERIT_WEIGHT`` × the total constraint violation."""
        f, _, vals, _ = self._compute(z)
        return float(f - MERIT_WEIGHT * np.clip(-vals, 0.0, None).sum())


def maximise_conditioning(problem: ConditioningProblem, gen: np.random.Generator, *,
                          n_starts: int, screen_iters: int, maxiter: int,
                          spread: float = 0.1) -> np.ndarray | None:
    """Screen ``n_starts`` starts for ``screen_iters`` SLSQP iterations, refine the best (by
    merit) for ``maxiter``; return the best feasible point met, or None."""
    es, n = problem.es, problem.es.n
    max_shift = problem.max_shift
    # SLSQP works on y = [δ / max_shift, a] so that every variable is of order one.
    scale = np.ones(es.n_free)
    scale[:n] = max_shift
    bounds = [(-1.0, 1.0)] * n + [(None, None)] * (es.n_free - n)
    constraint = [{"type": "ineq", "fun": lambda y: problem.values(y * scale),
                   "jac": lambda y: problem.jacobian(y * scale) * scale}]

    def run(z0: np.ndarray, iters: int) -> np.ndarray:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            sol = sopt.minimize(lambda y: problem.objective(y * scale), z0 / scale,
                                jac=lambda y: problem.objective_grad(y * scale) * scale,
                                method="SLSQP", bounds=bounds, constraints=constraint,
                                options={"maxiter": iters, "ftol": 1e-10})
        return sol.x * scale

    screened = []
    for _ in range(n_starts):
        z0 = np.concatenate([np.zeros(n), gen.normal(scale=spread, size=es.n_free - n)])
        z = run(z0, screen_iters)
        screened.append((problem.merit(z), z))
    _, z_best = max(screened, key=lambda item: item[0])
    run(z_best, maxiter)
    return problem.best[1]
