"""A compiled batch's windows shared out among threads (``secest.decoders._numba_share``): every
window taken exactly once whatever the timing, the steals' order as the rule says, and a stolen
run decoded as a batch of its own windows would be (cold at its first)."""

from __future__ import annotations

import importlib.util

import numpy as np
import pytest

import secest
from secest import SecureDecoder

from .helpers import attacked_windows, random_system

pytestmark = pytest.mark.skipif(importlib.util.find_spec("numba") is None,
                                reason="numba not installed (optional extra secest[fast])")


def _taken(state, c):
    from secest.decoders._numba_share import MIN_STEAL, take

    out = []
    while (k := take(state, c, MIN_STEAL)) >= 0:
        out.append(int(k))
    return out


def test_a_thread_takes_its_own_run_then_the_back_half_of_the_longest_left():
    from secest.decoders._numba_share import runs

    # two runs over 10 windows: [0, 5) and [5, 10). Thread 0 takes 0..4, then the back half of
    # [5, 10) — from 5 + 5 // 2 = 7 — then 8, 9; [5, 7) has 2 < MIN_STEAL = 4 left: its owner's
    state = runs(10, 2)
    assert _taken(state, 0) == [0, 1, 2, 3, 4, 7, 8, 9]
    assert _taken(state, 1) == [5, 6]
    # three runs over 10: [0, 3), [3, 6), [6, 10). Thread 0: 0..2, then the longest left is
    # [6, 10) (4 windows): 8, 9; then none has 4 left
    state = runs(10, 3)
    assert _taken(state, 0) == [0, 1, 2, 8, 9]
    assert _taken(state, 2) == [6, 7]
    assert _taken(state, 1) == [3, 4, 5]
    assert _taken(runs(0, 2), 0) == [] and _taken(runs(3, 1), 0) == [0, 1, 2]


def test_threads_taking_at_once_take_every_window_exactly_once():
    """Threads that do almost nothing but take windows race on every word, and a slow first
    run is stolen from again and again while its owner moves on: a take that is not one
    compare-and-swap (a load, a test and a store) hands a window to two threads or skips one.
    Each thread counts its own takes, so two taking one window at once cannot hide in a lost
    increment."""
    import numba
    from numba import njit, prange

    from secest.decoders._numba_share import MIN_STEAL, runs, take

    if numba.config.NUMBA_NUM_THREADS < 2:
        pytest.skip("one thread: nothing runs at once")

    @njit(parallel=True)
    def take_all(N, chunks, count, spin):
        state = runs(N, chunks)
        for c in prange(chunks):
            s = 0.0
            while True:
                k = take(state, c, MIN_STEAL)
                if k < 0:
                    break
                count[c, k] += 1
                for j in range(spin[k]):  # the first run's windows are slow: the others steal
                    s += np.sqrt(j + 1.0)
            count[c, N] += int(s < 0)  # (keeps the work)

    rng = np.random.default_rng(3)
    for rep in range(300):
        N = int(rng.integers(50, 400))
        chunks = int(rng.integers(2, 5))
        spin = np.zeros(N, dtype=np.int64)
        spin[: N // chunks] = rng.integers(0, 200)
        count = np.zeros((chunks, N + 1), dtype=np.int64)
        take_all(N, chunks, count, spin)
        taken = count[:, :N].sum(axis=0)
        assert (taken == 1).all(), (rep, N, chunks, np.flatnonzero(taken != 1))


def test_a_stolen_run_is_decoded_as_a_batch_of_its_own_windows(monkeypatch):
    """On one numba thread the two runs go in turn, so the steals are known: thread 0 decodes
    [0, 6), steals [9, 12) from [6, 12), and thread 1 then decodes [6, 9). Each run starts
    cold: its answers are, bit for bit, those of a one-thread batch of its windows alone (a
    worker that carried its warm state across a steal would start window 9 from window 5's
    generic vertex)."""
    rng = np.random.default_rng(8)
    # two sensors attacked at ~100× the signal, redrawn every step: many simplex windows, whose
    # start a carried generic vertex changes
    sys = random_system(rng, n=10, p=5)
    T = 46
    W = attacked_windows(rng, sys, T, 12)
    _runs_decode_alone(sys, T, W, monkeypatch)


def test_a_stolen_run_does_not_take_the_exact_fit_it_decoded_last(monkeypatch):
    """The same with a trajectory at rest (A = I), where the last exact fit before a steal fits
    the stolen run's first window too: carried over, it would predict that window from
    window 5's fit instead of decoding it cold."""
    rng = np.random.default_rng(4)
    sys = secest.LTISystem(np.eye(4), rng.normal(size=(6, 4)))
    T = 8
    W = attacked_windows(rng, sys, T, 12)
    _runs_decode_alone(sys, T, W, monkeypatch)


def _runs_decode_alone(sys, T, W, monkeypatch):
    """A threads=2 batch of the 12 windows W on one numba thread against one-thread batches of
    its runs [0, 6), [6, 9), [9, 12) decoded alone: the same paths and bits."""
    import numba

    from secest.decoders import fast

    one = SecureDecoder(sys, T, method="fast", engine="numba")
    parts = [one.decode_many(W[a:b]) for a, b in ((0, 6), (6, 9), (9, 12))]
    whole = one.decode_many(W)
    two = SecureDecoder(sys, T, method="fast", engine="numba", threads=2)
    monkeypatch.setattr(fast, "_numba_threads", lambda: 2)
    before = numba.get_num_threads()
    numba.set_num_threads(1)
    try:
        got = two.decode_many(W)
    finally:
        numba.set_num_threads(before)
    want_x = np.concatenate([p.x0 for p in parts])
    want_path = sum((list(p.path) for p in parts), [])
    assert list(got.path) == want_path
    np.testing.assert_array_equal(got.x0, want_x)
    np.testing.assert_array_equal(got.objective, np.concatenate([p.objective for p in parts]))
    # (the runs' cold starts are visible: the one-thread batch carries its state through)
    assert not np.array_equal(whole.x0, want_x) or list(whole.path) != want_path


def test_a_batch_longer_than_one_call_takes_is_decoded_in_calls_of_that_many(monkeypatch):
    """A run's word holds 32-bit indices, so a batch is decoded in calls of at most
    MAX_WINDOWS windows, each starting cold: with the limit set to 5, 12 windows give, bit for
    bit, three one-thread batches of 5, 5 and 2 decoded alone."""
    from secest.decoders import _fast_numba

    rng = np.random.default_rng(6)
    sys = random_system(rng, n=10, p=5)
    W = attacked_windows(rng, sys, 46, 12)
    dec = SecureDecoder(sys, 46, method="fast", engine="numba")
    want = [dec.decode_many(W[a:b]) for a, b in ((0, 5), (5, 10), (10, 12))]
    monkeypatch.setattr(_fast_numba, "MAX_WINDOWS", 5)
    got = dec.decode_many(W)
    np.testing.assert_array_equal(got.x0, np.concatenate([w.x0 for w in want]))
    assert list(got.path) == sum((list(w.path) for w in want), [])
