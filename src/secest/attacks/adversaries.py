"""Adversaries built from the system: attacked entries that agree with the trajectory of
another initial state ``x0 + z`` (``e = Φ z`` on the support), per step (:func:`stealthy`) or on a
window budget (:func:`budget_adversary`)."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from .._validation import InputError, as_array, as_int, as_positive_float, as_rng
from ..systems import LTISystem, as_system
from ._support import sensor_indices
from .attack import Attack


def stealthy(
    system: LTISystem,
    n_steps: int,
    q: int,
    *,
    z: object = None,
    scale: float = 1.0,
    sensors: int | Sequence[int] | None = None,
    rng: object = None,
    Phi: object = None,
) -> Attack:
    """Make ``q`` sensors per step agree with the trajectory from ``x0 + z`` instead of ``x0``.

    At step ``k`` the attack is ``e_i(k) = (C A^k z)_i`` on the ``q`` sensors (among ``sensors``)
    where ``|C A^k z|`` is largest, so on its support it equals ``Φ z`` of any window: the attacked
    rows tell a consistent story of a different initial state. Above the correctable bound
    (``q ≥ |supp(Φ z)| / 2``) no decoder can tell the two apart; at the bound it defeats the l1
    decoder on most windows though ``x0`` stays the unique sparsest explanation (see the
    design notes). Known inputs do not change ``e``: both trajectories receive them.

    Parameters
    ----------
    system : LTISystem or python-control StateSpace
    n_steps : int
    q : int
        Sensors attacked per step, ``1 <= q <= len(sensors)``.
    z : array_like, shape (n_states,), optional
        The state offset; default a random direction of norm ``scale``.
    scale : float, optional
        Norm of the random ``z`` (ignored when ``z`` is given).
    sensors : int or sequence of int, optional
        Sensors the attacker may use; default all.
    rng : Generator, int or None
        For the random ``z``.
    Phi : array_like, shape (n_steps * n_sensors, n_states), optional
        The window's observability matrix ``system.observability(n_steps)``, when the caller
        has it already (a sweep builds it once for all its windows); default built here.

    Raises
    ------
    InputError
        For a bad system, sizes, ``q``, ``z``, ``scale``, sensors, ``rng`` or ``Phi``'s shape.
    """
    system, N, idx, Phi = _window(system, n_steps, sensors, Phi)
    q = as_int("q", q, low=1, high=idx.size)
    return _agree_on_largest(Phi, N, idx, _direction(z, scale, rng, system.n_states),
                             cap=q, budget=q * N)


def budget_adversary(
    system: LTISystem,
    n_steps: int,
    budget: int,
    *,
    max_per_step: int | None = None,
    z: object = None,
    scale: float = 1.0,
    sensors: int | Sequence[int] | None = None,
    rng: object = None,
    Phi: object = None,
) -> Attack:
    """The coordinated attack on a window budget: ``budget`` entries agree with ``x0 + z``.

    The attacked entries are the ``budget`` entries of ``Φ z`` (over the window, among
    ``sensors``) where ``|Φ z|`` is largest — at most ``max_per_step`` at one step — and there
    ``e = Φ z``: the data then tell the story of ``x0 + z`` on as much of the window's
    ``|Φ z|`` as the budget buys. With ``max_per_step = q`` and ``budget = qT`` this is
    :func:`stealthy`. Inside Theorem 1's budget (``budget ≤ qT``, condition (iii):
    ``|supp(Φz)| > 2qT``) ``x0 + z`` still needs more attacked entries than ``x0``, so ``x0``
    stays the unique sparsest explanation; plain l1 is defeated when the attacked part of
    ``|Φ z|`` outweighs the rest.

    Parameters
    ----------
    system : LTISystem or python-control StateSpace
    n_steps : int
    budget : int
        Attacked entries in the window, ``1 <= budget <= n_steps · len(sensors)``.
    max_per_step : int, optional
        Most attacked sensors at one step; default all of ``sensors``.
    z, scale, sensors, rng, Phi
        As for :func:`stealthy`.

    Raises
    ------
    InputError
        For a bad system, sizes, budget, ``max_per_step``, ``z``, ``scale``, sensors, ``rng`` or
        ``Phi``'s shape, or a budget above ``n_steps · max_per_step``.
    """
    system, N, idx, Phi = _window(system, n_steps, sensors, Phi)
    cap = idx.size if max_per_step is None else as_int(
        "max_per_step", max_per_step, low=1, high=idx.size)
    budget = as_int("budget", budget, low=1, high=N * idx.size)
    if budget > N * cap:
        raise InputError(
            f"budget={budget} exceeds n_steps * max_per_step = {N * cap}; expected at most that"
        )
    return _agree_on_largest(Phi, N, idx, _direction(z, scale, rng, system.n_states),
                             cap=cap, budget=budget)


def _window(system: object, n_steps: object, sensors: object,
            Phi: object) -> tuple[LTISystem, int, np.ndarray, np.ndarray]:
    """``(system, N, sensor indices, Φ)`` of an adversary's window, checked (the system may be a
    python-control StateSpace; ``Φ`` the caller's, or built)."""
    system = as_system(system)
    N = as_int("n_steps", n_steps, low=1)
    idx = sensor_indices(sensors, system.n_sensors, all_if_none=True)
    n, p = system.n_states, system.n_sensors
    if Phi is None:
        return system, N, idx, system.observability(N)
    Phi = as_array("Phi", Phi, 2, (N * p, n), labels=(f"n_steps*n_sensors={N * p}",
                                                       f"n_states={n}"))
    return system, N, idx, Phi


def _agree_on_largest(Phi: np.ndarray, N: int, idx: np.ndarray, z: np.ndarray, *,
                      cap: int, budget: int) -> Attack:
    """``e = Φ z`` on the ``budget`` entries (among sensors ``idx``) where ``|Φ z|`` is largest,
    at most ``cap`` at one step; zero elsewhere."""
    p = Phi.shape[0] // N
    with np.errstate(over="ignore", invalid="ignore"):
        out = (Phi @ z).reshape(N, p)  # Φ z, step by step
    if not np.isfinite(out).all():
        raise InputError(f"Φ z overflows float64 (max |z| = {np.abs(z).max():.3g}); expected a "
                         "smaller z or scale")
    values = np.zeros((N, p))
    mask = np.zeros((N, p), dtype=bool)
    # entries by decreasing |Φz| (stable: ties by step, then sensor), greedily under the cap;
    # with budget = cap · N every step gets its cap largest entries
    flat = np.argsort(-np.abs(out[:, idx]).ravel(), kind="stable")
    used = np.zeros(N, dtype=int)
    left = budget
    for f in flat:
        k, j = divmod(int(f), idx.size)
        if used[k] < cap:
            used[k] += 1
            mask[k, idx[j]] = True
            values[k, idx[j]] = out[k, idx[j]]
            left -= 1
            if left == 0:
                break
    return Attack(values, mask)


def _direction(z: object, scale: object, rng: object, n: int) -> np.ndarray:
    """The attacker's state offset ``z``: as given (non-zero), else random of norm ``scale``."""
    if z is None:
        scale = as_positive_float("scale", scale)
        v = as_rng(rng).normal(size=n)
        return scale * v / np.linalg.norm(v)
    z = as_array("z", z, 1, (n,), labels=(f"n_states={n}",))
    if not np.any(z):
        raise InputError("z must be non-zero; got the zero vector")
    return z
