"""The fixed-attack-set decoder of Fawzi, Tabuada & Diggavi (2014), as a baseline.

``min_x Σ_i ‖Y_i − Φ_i x‖₂`` where ``Y_i`` is sensor ``i``'s measurements over the window and
``Φ_i`` its rows of Φ: a group-l1 (sum of norms) program that is exact when the *same* ``q``
sensors are attacked at every step, and not designed for supports that change every step
(then nearly every sensor is attacked somewhere in the window and the program has no reason to
pick the true state).

Algorithm (no SOCP solver needed)
---------------------------------
IRLS (a Weiszfeld iteration): ``x_{t+1} = argmin Σ_i ‖Y_i − Φ_i x‖² / max(‖res_i‖, δ_t)``, solved
as a least-squares problem in the √weight-scaled rows. ``δ_0 = ‖r‖∞``, ``δ_{t+1} = δ_t / 2``,
floored at ``DELTA_RTOL · ‖r‖∞``. Every iteration does not increase the smoothed objective. Stop
when the relative decrease of ``Σ_i ‖res_i‖`` is below ``OBJ_RTOL`` (``CONVERGED``) or after
``max_iter`` (``MAX_ITER``). Then a *polish*: the sensors whose residual norm is below
``POLISH_RTOL · ‖r‖∞`` are refitted by least squares alone when they determine ``x0`` and the
objective does not rise.

Accuracy: the IRLS iterate alone converges only linearly near the optimum, whose clean sensors
have zero residual (a kink); measured on fixed-support windows (n = 10, p = 5, q = 2, attacks 100×
the signal) it reaches ~1e-6 relative and the polish then gives ``x0`` to ~1e-12. Without the
polish (or when the clean sensors are not separated) expect ``1e-6``-level accuracy.
"""

from __future__ import annotations

import numpy as np

from .._validation import as_int
from .base import Guess, Method, Solution, Window, register_method
from .result import DecodeStatus

__all__ = ["GroupL1", "DELTA_RTOL", "OBJ_RTOL", "POLISH_RTOL", "MAX_ITER"]

DELTA_RTOL = 1e-12
OBJ_RTOL = 1e-12
POLISH_RTOL = 1e-6
MAX_ITER = 300
_TINY = np.finfo(float).tiny


@register_method
class GroupL1(Method):
    """``method="group"``: ``min_x Σ_i ‖Y_i − Φ_i x‖₂`` (fixed attack set) by IRLS + polish.

    Options
    -------
    max_iter : int
        Most IRLS iterations (default ``MAX_ITER`` = 300).
    """

    name = "group"
    options = ("max_iter",)

    def __init__(self, window: Window, max_iter: object = MAX_ITER) -> None:
        super().__init__(window)
        self.max_iter = as_int("max_iter", max_iter, low=1)
        sensors = window.sensors
        self._sensor = sensors
        self._groups = [np.flatnonzero(sensors == i) for i in range(window.n_sensors)]
        self._groups = [g for g in self._groups if g.size]
        self._label = np.empty(sensors.size, dtype=np.intp)
        for j, g in enumerate(self._groups):
            self._label[g] = j

    def _norms(self, res: np.ndarray) -> np.ndarray:
        return np.sqrt(np.bincount(self._label, weights=res * res, minlength=len(self._groups)))

    def solve(self, r: np.ndarray, guess: Guess | None = None) -> Solution:
        Phi = self.window.Phi
        n = self.window.n_states
        scale = max(float(np.abs(r).max(initial=0.0)), _TINY)
        x = np.linalg.lstsq(Phi, r, rcond=None)[0]
        norms = self._norms(r - Phi @ x)
        obj = float(norms.sum())
        delta = scale
        status = DecodeStatus.MAX_ITER
        it = 0
        for _ in range(self.max_iter):
            it += 1
            w = 1.0 / np.maximum(norms, delta)  # Weiszfeld weights 1 / max(‖res_i‖, δ)
            sw = np.sqrt(w)[self._label]
            x_new = np.linalg.lstsq(Phi * sw[:, None], r * sw, rcond=None)[0]
            norms_new = self._norms(r - Phi @ x_new)
            obj_new = float(norms_new.sum())
            delta = max(delta / 2, DELTA_RTOL * scale)
            small_step = abs(obj - obj_new) <= OBJ_RTOL * max(obj, _TINY)
            at_floor = delta <= DELTA_RTOL * scale
            x, norms, obj = x_new, norms_new, obj_new
            if small_step and at_floor:
                status = DecodeStatus.CONVERGED
                break
        # polish: least squares on the sensors that already fit
        fit = norms <= POLISH_RTOL * scale
        path = "group-irls"
        if fit.any():
            rows = np.concatenate([self._groups[j] for j in np.flatnonzero(fit)])
            x_p, _, rank, _ = np.linalg.lstsq(Phi[rows], r[rows], rcond=None)
            if rank == n:
                obj_p = float(self._norms(r - Phi @ x_p).sum())
                if obj_p <= obj * (1 + 1e-12):
                    x, obj, path = x_p, obj_p, "group-irls-polish"
        verb = "converged" if status == DecodeStatus.CONVERGED else "stopped at max_iter"
        return Solution(
            x0=x, status=status, path=path,
            message=f"{verb} after {it} IRLS iterations; Σ_i ‖res_i‖₂ = {obj:.6g}",
        )
