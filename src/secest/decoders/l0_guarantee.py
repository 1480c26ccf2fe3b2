"""When Theorem 1 makes the l0 decoder's answer unique: the window's system read back from Φ.

:func:`theorem1` says why any explanation with at most ``q`` attacked sensors per step is
unique (or None), :func:`budget_form` gives Theorem 1's budget form; both rebuild
``LTISystem(A, C)`` from a complete window (:func:`_window_system`).
"""

from __future__ import annotations

import numpy as np

from .._validation import InputError
from .base import Window
from .l0_tree import TINY, full_rank

__all__ = ["theorem1", "budget_form"]


def theorem1(window: Window, q: int) -> str | None:
    """Why Theorem 1 makes any explanation with ≤ q attacks per step unique, or None.

    Only for complete windows (missing rows void condition (iii) as stated); ``A`` and ``C`` are
    read back from Φ: ``C`` is its first block row and ``Φ[:-p] A = Φ[p:]``.
    """
    from ..analysis import analyze, max_correctable

    T, p = window.horizon, window.n_sensors
    if q > max_correctable(p):
        return None
    system = _window_system(window)
    if system is None:
        return None
    try:
        rep = analyze(system, q)
    except InputError:
        return None
    if not rep.theorem_applies or rep.horizon is None or rep.max_correctable is None:
        return None
    if q > rep.max_correctable or T < rep.horizon:
        return None
    return f"q={q} <= max_correctable={rep.max_correctable}, T={T} >= horizon={rep.horizon}"


def _window_system(window: Window):
    """``LTISystem(A, C)`` read back from a complete window's Φ, or None.

    Only complete windows (missing rows void condition (iii) as stated): ``C`` is Φ's first
    block row and ``Φ[:-p] A = Φ[p:]``.
    """
    from ..systems import LTISystem

    T, p, n = window.horizon, window.n_sensors, window.n_states
    if window.rows.size != T * p or T < 2:
        return None
    Phi = window.Phi
    top = Phi[:-p]
    if not full_rank(top, n):
        return None
    A = np.linalg.lstsq(top, Phi[p:], rcond=None)[0]
    if np.abs(top @ A - Phi[p:]).max() > 1e-9 * max(float(np.abs(Phi).max()), TINY):
        return None
    try:
        return LTISystem(A, Phi[:p])
    except InputError:
        return None


def budget_form(window: Window) -> tuple[int, int] | None:
    """Theorem 1's budget form for the window's system and horizon (see ``certified_budget``)."""
    from ..analysis import certified_budget

    system = _window_system(window)
    if system is None:
        return None
    try:
        return certified_budget(system, window.horizon)
    except InputError:
        return None
