"""A filter run over a whole record: the batch checked once (``filter(Ys, Us)``), or taken as
checked by a caller that made the record (:func:`run_checked`, a scenario run), so that no row is
checked twice. Every filter of :mod:`secest.filters` runs its batches here, through its
``reset()`` and its unchecked ``_step``."""

from __future__ import annotations

import numpy as np

from .._validation import InputError, as_array
from ..systems import LTISystem
from .records import FilterTrace

__all__ = ["run_checked"]


def _check_batch(system: LTISystem, Ys: object, Us: object):
    """Validated ``Ys`` (N, p) and ``Us`` (N or N−1, m) of a batch run."""
    p, m = system.n_sensors, system.n_inputs
    Ys = as_array("Ys", Ys, 2, (None, p), allow_nan=True, labels=(None, f"n_sensors={p}"))
    N = Ys.shape[0]
    if Us is not None:
        if m == 0:
            raise InputError("Us was given but the system has no input matrix B; pass Us=None")
        Us = as_array("Us", Us, 2, (None, m), labels=(None, f"n_inputs={m}"))
        if Us.shape[0] not in (N, max(N - 1, 0)):
            raise InputError(
                f"Us has {Us.shape[0]} rows; expected N={N} or N-1={max(N - 1, 0)} "
                "(row k is u(k), applied between steps k and k+1)"
            )
    return Ys, Us


def run_batch(filt, Ys: object, Us: object, decoded=None) -> FilterTrace:
    """Reset ``filt`` and run its ``_step`` over the batch, validated once here; ``decoded``
    (a secure filter's window results, one per row) is handed to the steps in turn."""
    Ys, Us = _check_batch(filt.system, Ys, Us)
    return run_checked(filt, Ys, Us, decoded)


def run_checked(filt, Ys: np.ndarray, Us: np.ndarray | None = None,
                decoded=None) -> FilterTrace:
    """``filt.filter(Ys, Us, decoded=…)`` on a record checked already (``Ys`` float64 of shape
    (N, n_sensors) without infinite entries, ``Us`` of shape (N or N−1, n_inputs) or None,
    ``decoded`` one entry per row): the internal entry of a caller that made or checked the
    record once for several filters (a scenario run), so that no row is checked twice."""
    filt.reset()
    kw = {}
    out = []
    for k in range(len(Ys)):
        if decoded is not None:
            kw["decoded"] = decoded[k]
        out.append(filt._step(Ys[k], None if Us is None or k == 0 else Us[k - 1], **kw))
    return FilterTrace.from_estimates(out, filt.system.n_states, filt.system.n_sensors)
