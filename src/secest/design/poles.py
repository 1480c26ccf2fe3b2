"""Reference poles for the secure design: distinct, positive, real, near a given design's.

Theorem 1 needs ``n`` distinct positive real closed-loop poles; the secure design keeps each
within ``max_shift`` of the reference poles built (or checked) here.
"""

from __future__ import annotations

import numpy as np

from .._validation import InputError, as_array, as_positive_float
from ._plant import pole_array

__all__ = ["reference_poles"]


def reference_poles(
    poles: object, *, gap: float = 0.01, max_pole: float = 0.98, min_pole: float = 0.02
) -> np.ndarray:
    """Distinct positive real poles near the magnitudes of ``poles``.

    The sorted magnitudes ``r`` are moved as little as possible (least squares) to be at least
    ``gap`` apart (an isotonic regression of ``r_i − i·gap``), then shifted, if needed, into
    ``[min_pole, max_pole]``.

    Parameters
    ----------
    poles : array_like, shape (n,)
        Real or complex poles, e.g. an LQR design's.
    gap : float
        Smallest distance between two reference poles; reduced to fit ``n`` poles in the interval.
    max_pole, min_pole : float
        Interval the reference poles are kept in (``0 < min_pole < max_pole < 1``).

    Returns
    -------
    ndarray, shape (n,)
        Increasing, distinct, real poles.

    Raises
    ------
    InputError
        If ``poles`` is empty or not finite, or the interval is not inside ``(0, 1)``.

    Examples
    --------
    >>> from secest.design import reference_poles
    >>> reference_poles([0.9, 0.9, 0.5], gap=0.01).round(3).tolist()
    [0.5, 0.895, 0.905]
    """
    try:
        values = np.asarray(poles, dtype=complex)
    except (TypeError, ValueError) as err:
        raise InputError(f"poles must be a numeric array; got {type(poles).__name__}") from err
    mags = np.sort(as_array("poles", np.abs(values), 1))
    if mags.size == 0:
        raise InputError("poles must have at least one entry; got 0")
    gap = as_positive_float("gap", gap)
    max_pole, min_pole = as_positive_float("max_pole", max_pole), as_positive_float("min_pole",
                                                                                    min_pole)
    if not min_pole < max_pole < 1.0:
        raise InputError(f"expected 0 < min_pole < max_pole < 1; got min_pole={min_pole}, "
                         f"max_pole={max_pole}")
    n = mags.size
    if n > 1:
        gap = min(gap, 0.9 * (max_pole - min_pole) / (n - 1))
    steps = gap * np.arange(n)
    ref = _isotonic(mags - steps) + steps
    if ref[-1] > max_pole:
        ref -= ref[-1] - max_pole
    if ref[0] < min_pole:
        ref += min_pole - ref[0]
    return ref


def _isotonic(y: np.ndarray) -> np.ndarray:
    """Non-decreasing least-squares fit to ``y`` (pool adjacent violators)."""
    blocks: list[list[float]] = []  # [mean, weight]
    for value in y:
        blocks.append([float(value), 1.0])
        while len(blocks) > 1 and blocks[-2][0] > blocks[-1][0]:
            (m2, w2), (m1, w1) = blocks.pop(), blocks.pop()
            blocks.append([(m1 * w1 + m2 * w2) / (w1 + w2), w1 + w2])
    return np.concatenate([np.full(int(w), mean) for mean, w in blocks])


def check_reference(poles: object, n: int, max_shift: float) -> np.ndarray:
    """Reference poles given by the user: ``n`` distinct reals with room for ``max_shift``."""
    arr = pole_array(poles, n)
    if not np.isfinite(arr).all() or np.abs(arr.imag).max() > 0:
        raise InputError("poles must be finite and real; got complex or non-finite entries")
    ref = np.sort(arr.real)
    if ref[0] - max_shift <= 0 or ref[-1] + max_shift >= 1:
        raise InputError(
            f"poles must lie in ({max_shift}, {1 - max_shift}) so that a shift of "
            f"max_shift={max_shift} keeps them in (0, 1); got [{ref[0]:.4g}, {ref[-1]:.4g}]"
        )
    if n > 1 and np.diff(ref).min() <= 0:
        raise InputError("poles must be distinct; got a repeated pole")
    return ref
