"""The checked inputs every design function starts from: the plant ``(A, B[, C])`` and weights.

A plant is given either as arrays or as a system: an :class:`~secest.LTISystem` (its ``A``,
``B``, ``C``) or a python-control ``StateSpace`` (through :func:`secest.systems.as_system`).
"""

from __future__ import annotations

import numpy as np

from .._validation import InputError, as_covariance
from ..systems import plant_matrices as plant  # noqa: F401  (the design functions' name)


def weight(name: str, W: object, size: int, label: str, *, definite: bool) -> np.ndarray:
    """A cost weight: the identity when None, otherwise a checked symmetric 2-D matrix."""
    if W is None:
        return np.eye(size)
    return as_covariance(name, W, size, definite=definite, label=label, matrix_only=True)


def sorted_poles(lam: np.ndarray) -> np.ndarray:
    """Poles sorted by real, then imaginary part."""
    lam = np.asarray(lam, dtype=complex)
    return lam[np.lexsort((lam.imag, lam.real))]


def pole_array(poles: object, n: int) -> np.ndarray:
    """``poles`` as a complex array of shape ``(n,)``, or an InputError naming what came."""
    try:
        arr = np.asarray(poles, dtype=complex)
    except (TypeError, ValueError) as err:
        raise InputError(f"poles must be a numeric array; got {type(poles).__name__}") from err
    if arr.ndim != 1 or arr.size != n:
        raise InputError(f"poles has shape {arr.shape}; expected ({n},) (n_states={n})")
    return arr
