"""The checked inputs every design function starts from: the plant ``(A, B[, C])`` and weights.

A plant is given either as arrays or as a system: an :class:`~secest.LTISystem` (its ``A``,
``B``, ``C``) or a python-control ``StateSpace`` (through :func:`secest.systems.as_system`).
"""

from __future__ import annotations

import numpy as np

from .._validation import InputError, as_array, as_covariance
from ..systems import as_system, is_system


def plant(A: object, B: object, C: object = None, *, need_C: bool = False,
          after: str = "Q, R") -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """Checked ``(A, B, C)`` from arrays or from a system given as ``A``.

    With a system, ``B`` and ``C`` come from it and must not be given again (the other arguments
    ``after`` are then passed by keyword). ``C`` is checked when given or ``need_C``.

    Raises
    ------
    InputError
        If a matrix has the wrong shape or is not finite, a system has no ``B``, or ``B``/``C``
        are given beside a system.
    """
    system = as_system(A) if is_system(A) else None
    if system is not None:
        if B is not None or C is not None:
            raise InputError(
                f"B and C come from the system given as the first argument; got them again "
                f"(pass {after} by keyword)"
            )
        if system.B is None:
            raise InputError(
                "the system has no input matrix B; expected one (LTISystem(A, C, B=B))"
            )
        A, B, C = system.A, system.B, system.C
    A = as_array("A", A, 2)
    if A.shape[0] != A.shape[1] or A.shape[0] == 0:
        raise InputError(f"A must be a non-empty square matrix; got shape {A.shape}")
    n = A.shape[0]
    if B is None:
        raise InputError("B is required (the input matrix, shape (n_states, n_inputs)); got None")
    B = as_array("B", B, 2, (n, None), labels=(f"n_states={n}", None))
    if B.shape[1] == 0:
        raise InputError("B must have at least one column (input); got 0 columns")
    if C is None:
        if need_C:
            raise InputError("C is required (the sensors, shape (n_sensors, n_states)); got None")
        return A, B, None
    C = as_array("C", C, 2, (None, n), labels=(None, f"n_states={n}"))
    if C.shape[0] == 0:
        raise InputError("C must have at least one row (sensor); got 0 rows")
    return A, B, C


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
