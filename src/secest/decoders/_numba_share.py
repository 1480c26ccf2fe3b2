"""A batch's windows shared out among threads as they run (compiled; used with numba only).

Each thread starts on its own contiguous run of windows and takes them one at a time, in
order, so that each window is warm-started from the one before (the shift guess); a thread whose
run is done takes the back half of the longest run left, and starts that half cold. Contiguous
halves, not a static split, because neither the windows nor the cores are equal: a window the
dual simplex solves costs three or four of one a prediction certifies, and a busy core can run
slower than the other (``python -m bench.bench_threads``'s two processes) — with a static split
the slower half sets the wall time (docs/performance.md, "Two cores, balanced"). A steal costs
one cold start (~56 µs, about 1.5 windows), so only a run of at least :data:`MIN_STEAL`
windows is split.

A run is one int64 word, ``(next << 32) | end``, changed only by compare-and-swap: the owner
moves ``next`` on, a thief moves ``end`` back, so each window is taken exactly once whatever
the timing. Each word sits on its own cache line (:data:`STRIDE`). numba has no atomics on the
CPU; :func:`cas`, :func:`load` and :func:`store` are LLVM's ``cmpxchg`` and atomic load and
store (sequentially consistent) on an element of an int64 array.
"""

from __future__ import annotations

import numpy as np
from numba import njit, types
from numba.core import cgutils
from numba.extending import intrinsic

#: int64 words between two runs' words (64 bytes: one cache line each)
STRIDE = 8
#: a run with fewer windows left is not split (its owner finishes it sooner than a cold start)
MIN_STEAL = 4
#: windows in one call at most (a run's word holds two 32-bit indices)
MAX_WINDOWS = 2**31 - 1
_LOW = (1 << 32) - 1


def _typed(arr, idx):
    """The intrinsics take an aligned 1-d int64 array and an integer index (else no match)."""
    return (isinstance(arr, types.Array) and arr.dtype == types.int64 and arr.ndim == 1
            and arr.aligned and isinstance(idx, types.Integer))


def _pointer(context, builder, signature, args):
    aryty, idxty = signature.args[0], signature.args[1]
    idx = context.cast(builder, args[1], idxty, types.intp)
    return cgutils.get_item_pointer(context, builder, aryty,
                                    context.make_array(aryty)(context, builder, args[0]), [idx])


@intrinsic
def cas(typingctx, arr, idx, expected, new):
    """``arr[idx] = new`` if it holds ``expected``, atomically; returns what it held."""
    if not _typed(arr, idx):
        return None
    sig = types.int64(arr, idx, types.int64, types.int64)

    def codegen(context, builder, signature, args):
        out = builder.cmpxchg(_pointer(context, builder, signature, args), args[2], args[3],
                              "seq_cst", "seq_cst")
        return builder.extract_value(out, 0)

    return sig, codegen


@intrinsic
def load(typingctx, arr, idx):
    """``arr[idx]``, read atomically (never a value kept from before)."""
    if not _typed(arr, idx):
        return None
    sig = types.int64(arr, idx)

    def codegen(context, builder, signature, args):
        return builder.load_atomic(_pointer(context, builder, signature, args), "seq_cst", 8)

    return sig, codegen


@intrinsic
def store(typingctx, arr, idx, value):
    """``arr[idx] = value``, written atomically."""
    if not _typed(arr, idx):
        return None
    sig = types.void(arr, idx, types.int64)

    def codegen(context, builder, signature, args):
        builder.store_atomic(args[2], _pointer(context, builder, signature, args), "seq_cst", 8)
        return context.get_dummy_value()

    return sig, codegen


@njit(cache=True)
def runs(N, chunks):
    """The words of ``chunks`` contiguous runs over windows 0..N−1 (N ≤ :data:`MAX_WINDOWS`)."""
    if N > MAX_WINDOWS:
        raise ValueError("runs: more windows than a run's 32-bit word holds (MAX_WINDOWS)")
    state = np.zeros(chunks * STRIDE, dtype=np.int64)
    for c in range(chunks):
        state[c * STRIDE] = (((N * c) // chunks) << 32) | ((N * (c + 1)) // chunks)
    return state


@njit(cache=True)
def take(state, c, min_steal):
    """The next window for thread ``c``: the next of its own run; when that is done, the first
    of the back half of the longest run left (which becomes its run); −1 when no run has
    ``min_steal`` windows left (their owners finish them; :data:`MIN_STEAL`, or more than the
    batch for the static split). With three or more threads a thread can give up while the
    others still split runs among themselves (a run in no word between a thief's swap and its
    store): never a wrong answer, at worst an idle core near the end."""
    chunks = state.shape[0] // STRIDE
    own = c * STRIDE
    while True:
        old = load(state, own)
        nxt = old >> 32
        end = old & _LOW
        if nxt >= end:
            break
        if cas(state, own, old, ((nxt + 1) << 32) | end) == old:
            return nxt
    while True:
        best = -1
        bold = 0
        left = 0
        for t in range(chunks):
            if t != c:
                o = load(state, t * STRIDE)
                rem = (o & _LOW) - (o >> 32)
                if rem > left:
                    best, bold, left = t, o, rem
        if best < 0 or left < min_steal:
            return -1
        nxt = bold >> 32
        end = bold & _LOW
        mid = nxt + left // 2
        if cas(state, best * STRIDE, bold, (nxt << 32) | mid) == bold:
            # this thread's own run is empty, and no thief splits an empty run: a plain store
            store(state, own, ((mid + 1) << 32) | end)
            return mid
