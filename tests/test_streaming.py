"""StreamingDecoder: each update equals SecureDecoder.decode on the window it ends."""

import importlib.util

import numpy as np
import pytest

import secest
from secest import DecodeStatus, InputError, SecureDecoder, StreamingDecoder

from .helpers import random_system

HAVE_NUMBA = importlib.util.find_spec("numba") is not None
ENGINES = ["numpy", pytest.param("numba", marks=pytest.mark.skipif(
    not HAVE_NUMBA, reason="numba not installed"))]


def _stream(rng, sys, steps, q, scale=1e2, U=None):
    """A noise-free trajectory with q attacked sensors per step, drawn anew each step."""
    n, p = sys.n_states, sys.n_sensors
    x = rng.normal(size=n)
    Y = np.empty((steps, p))
    for k in range(steps):
        y = sys.C @ x
        idx = rng.choice(p, size=q, replace=False)
        y[idx] += rng.normal(size=q) * scale * (1 + np.abs(y).max())
        Y[k] = y
        x = sys.A @ x + (sys.B @ U[k] if U is not None else 0.0)
    return Y


@pytest.mark.parametrize("engine", ENGINES)
@pytest.mark.parametrize("q", [1, 2])
def test_streaming_equals_decode_on_each_window(engine, q):
    rng = np.random.default_rng(10 + q)
    sys = random_system(rng, n=8, p=5)
    T, steps = 20, 60
    Y = _stream(rng, sys, steps, q)
    stream = StreamingDecoder(sys, T, engine=engine)
    ref = SecureDecoder(sys, T, method="lad")
    paths = set()
    for k in range(steps):
        res = stream.update(Y[k])
        if k < T - 1:
            assert res is None
            continue
        window = Y[k - T + 1 : k + 1]
        want = ref.decode(window)
        assert res.status == DecodeStatus.OPTIMAL
        assert res.objective == pytest.approx(want.objective, rel=1e-7)
        np.testing.assert_allclose(sys.observability(T) @ res.x0 + res.attack.ravel(),
                                   window.ravel(), atol=1e-7 * np.abs(window).max())
        # the lean result path gives what decode() gives for the same optimum
        assert res.success and res.method == "fast" and res.gap <= 1e-7
        assert not res.missing.any() and res.missing.shape == (T, 5)
        assert not res.x0.flags.writeable and not res.attack.flags.writeable
        assert res.objective == pytest.approx(np.abs(res.attack).sum())
        # attacked is |Ê| > 1e-6·max|Y| on every window (the default ATTACK_RTOL), and inside
        # the bound the optimum is the true attack, so the flags are the reference's
        tol = 1e-6 * np.abs(window).max()
        np.testing.assert_array_equal(res.attacked, np.abs(res.attack) > tol)
        np.testing.assert_array_equal(res.attacked, want.attacked)
        paths.add(res.path)
    assert stream.measurements == steps
    assert paths <= {"fast-predict", "fast-simplex", "highs-fallback"}


def _input_stream(seed, n, steps):
    """A system with two known inputs, its inputs and an attacked stream (q = 1)."""
    rng = np.random.default_rng(seed)
    sys = random_system(rng, n=n, p=5, m=2)
    U = rng.normal(size=(steps, 2))
    return sys, U, _stream(rng, sys, steps, 1, U=U)


def test_streaming_with_known_inputs_recovers_the_state():
    T, steps = 16, 50
    sys, U, Y = _input_stream(4, 6, steps)
    stream = StreamingDecoder(sys, T)
    dec = SecureDecoder(sys, T, method="lad")
    for k in range(steps):
        res = stream.update(Y[k], U[k])
        if res is None:
            continue
        want = dec.decode(Y[k - T + 1 : k + 1], U[k - T + 1 : k + 1])
        assert res.objective == pytest.approx(want.objective, rel=1e-7, abs=1e-9)
        np.testing.assert_allclose(res.x0, want.x0, rtol=1e-6, atol=1e-6)


def test_missing_entries_are_dropped_from_the_window():
    rng = np.random.default_rng(9)
    sys = random_system(rng, n=6, p=5)
    T, steps = 16, 40
    Y = _stream(rng, sys, steps, 1)
    Y[rng.random(Y.shape) < 0.05] = np.nan
    stream = StreamingDecoder(sys, T)
    ref = SecureDecoder(sys, T, method="lad")
    for k in range(steps):
        res = stream.update(Y[k])
        if res is None:
            continue
        window = Y[k - T + 1 : k + 1]
        want = ref.decode(window)
        np.testing.assert_array_equal(res.missing, np.isnan(window))
        assert res.objective == pytest.approx(want.objective, rel=1e-7)
        assert np.isfinite(res.x0).all() and (res.attack[res.missing] == 0).all()


def test_unobservable_window_is_reported_and_the_stream_goes_on():
    rng = np.random.default_rng(1)
    sys = random_system(rng, n=4, p=5)
    T = 6
    stream = StreamingDecoder(sys, T)
    for _ in range(T):
        res = stream.update(np.full(5, np.nan))
    assert res.status == DecodeStatus.UNOBSERVABLE and not res.success
    Y = _stream(rng, sys, 2 * T, 1)
    for y in Y:
        res = stream.update(y)
    assert res.status == DecodeStatus.OPTIMAL


def test_other_methods_stream_too_and_reset_forgets():
    rng = np.random.default_rng(2)
    sys = random_system(rng, n=4, p=5)
    T = 8
    Y = _stream(rng, sys, 12, 1)
    stream = StreamingDecoder(sys, T, method="qr-lp")
    out = [stream.update(y) for y in Y]
    assert out[-1].method == "qr-lp" and out[-1].path == "highs-qr"
    stream.reset()
    assert stream.measurements == 0 and stream.update(Y[0]) is None
    assert "StreamingDecoder(" in repr(stream)


def test_bad_input_raises():
    rng = np.random.default_rng(0)
    sys = random_system(rng, n=4, p=5)
    stream = StreamingDecoder(sys, 8)
    with pytest.raises(InputError, match=r"y has 4 entries; expected n_sensors=5"):
        stream.update(np.zeros(4))
    with pytest.raises(InputError, match="y contains infinite entries"):
        stream.update(np.array([0, 0, np.inf, 0, 0]))
    with pytest.raises(InputError, match="u was given but the system has no input matrix B"):
        stream.update(np.zeros(5), np.zeros(1))
    with pytest.raises(InputError, match="horizon must be in"):
        StreamingDecoder(sys, 0)
    withB = random_system(rng, n=4, p=5, m=2)
    with pytest.raises(InputError, match=r"u has 3 entries; expected n_inputs=2"):
        StreamingDecoder(withB, 8).update(np.zeros(5), np.zeros(3))
    assert secest.StreamingDecoder is StreamingDecoder


def test_u_prev_gives_the_same_windows_as_u():
    T, steps = 10, 30
    sys, U, Y = _input_stream(6, 5, steps)
    a, b = StreamingDecoder(sys, T), StreamingDecoder(sys, T)
    for k in range(steps):
        ra = a.update(Y[k], U[k])
        rb = b.update(Y[k], u_prev=U[k - 1] if k else None)
        if ra is not None:
            np.testing.assert_allclose(ra.x0, rb.x0, rtol=1e-9, atol=1e-9)
    with pytest.raises(InputError, match="u_prev was given but the system has no input matrix B"):
        StreamingDecoder(random_system(np.random.default_rng(6), n=4, p=5), T).update(
            np.zeros(5), u_prev=np.zeros(2))


def test_missing_step_leaves_the_window_and_list_input_equals_array_input():
    rng = np.random.default_rng(13)
    sys = random_system(rng, n=5, p=5)
    T = 10
    Y = _stream(rng, sys, 3 * T, 1)
    Y[4, 2] = np.nan
    a, b = StreamingDecoder(sys, T), StreamingDecoder(sys, T)
    for k in range(3 * T):
        ra, rb = a.update(Y[k]), b.update(Y[k].tolist())
        if ra is None:
            continue
        np.testing.assert_array_equal(ra.missing, rb.missing)
        assert ra.objective == pytest.approx(rb.objective, rel=1e-9)
        # the missing entry is in the window exactly while step 4 is
        assert bool(ra.missing.any()) == (k - T + 1 <= 4 <= k)


@pytest.mark.skipif(not HAVE_NUMBA, reason="numba not installed")
def test_compiled_step_answers_as_the_front_end():
    """The one-call compiled update (ring buffer, guess, kernel, warm state, flags) gives, window
    by window, the answer the front end gives on the same stream: same path, same x0, flags,
    objective and warm state — through dropouts, an all-zero stretch, a jump to 1e-200
    and a HiGHS fallback (max_pivots=3)."""
    rng = np.random.default_rng(5)
    sysm = random_system(rng, n=6, p=5)
    T = 20
    x = rng.normal(size=6)
    Ys = np.empty((150, 5))
    for k in range(150):
        y = sysm.C @ x
        idx = rng.choice(5, size=2, replace=False)
        y[idx] += rng.normal(size=2) * 100 * (1 + np.abs(y).max())
        Ys[k], x = y, sysm.A @ x
    Ys[40, 2] = Ys[47, 0] = np.nan
    Ys[70:95] = 0.0
    Ys[110:] *= 1e-200
    paths = set()
    bases = 0
    for opts in ({}, {"max_pivots": 3}):
        a = StreamingDecoder(sysm, T, **opts)
        b = StreamingDecoder(sysm, T, **opts)
        assert a._step is not None
        b._step = None  # the same stream through the front end
        for y in Ys:
            ra, rb = a.update(y), b.update(y)
            if rb is None:
                assert ra is None
                continue
            assert (ra.status, ra.path) == (rb.status, rb.path)
            np.testing.assert_allclose(ra.x0, rb.x0, rtol=1e-9, atol=1e-9 * np.abs(rb.x0).max())
            np.testing.assert_array_equal(ra.attacked, rb.attacked)
            assert ra.objective == pytest.approx(rb.objective, rel=1e-9, abs=1e-300)
            # the same warm state (a different one would only cost time, so check it)
            np.testing.assert_array_equal(a._ws, b._ws)
            # and the count of rows with a missing entry that decides whether to look for them
            for st in (a, b):
                assert (st._n_nan > 0) == bool(np.isnan(st.window_rows).any())
            for j in (0, 1):
                if b._ws[j]:
                    np.testing.assert_allclose(a._xs[j], b._xs[j], rtol=1e-9,
                                               atol=1e-9 * np.abs(b._xs[j]).max())
            if b._ws[3]:  # a generic vertex's basis, for the next window's start
                assert sorted(a._bs) == sorted(b._bs)
                assert ra.path == "fast-simplex"
                bases += 1
            paths.add(ra.path)
    assert {"fast-predict", "fast-simplex", "zero-window", "highs-fallback"} <= paths
    assert bases > 10


@pytest.mark.skipif(not HAVE_NUMBA, reason="numba not installed")
def test_compiled_step_allocates_nothing_per_window():
    """The compiled update works in the decoder's workspace: a step that decodes a window (both
    paths: the prediction and the simplex) makes no more allocations in numba's runtime than a
    step that returns at once (the arguments' own wrappers), so the count is per call, not per
    pivot or per window. The old kernel allocated ~27 arrays a window and fails this."""
    from numba.core.runtime import _nrt_python as nrt

    rng = np.random.default_rng(4)
    sysm = random_system(rng, n=8, p=5)
    T = 20
    Y = _stream(rng, sysm, T + 60, 2)
    stream = StreamingDecoder(sysm, T)
    for y in Y[: T + 2]:
        stream.update(y)
    step = stream._step
    was = nrt.memsys_stats_enabled()
    nrt.memsys_enable_stats()
    try:
        def allocs(y):
            before = nrt.memsys_get_stats_alloc()
            out = step(y)
            return nrt.memsys_get_stats_alloc() - before, out

        paths = set()
        for y in Y[T + 2 :]:
            n_decode, out = allocs(y)
            paths.add(out[1][0])  # (a StepAnswer (out, (path, message)): the kernel's own)
            n_noop, general = allocs(np.full(5, np.nan))  # a missing entry: returns at once
            assert general.code == step.GENERAL
            stream.reset()  # (the NaN row entered the buffer: refill it for the next window)
            for yy in Y[: T - 1]:
                stream.update(yy)
            assert n_decode == n_noop
    finally:
        if not was:
            nrt.memsys_disable_stats()
    assert {"fast-predict", "fast-simplex"} <= paths


@pytest.mark.skipif(not HAVE_NUMBA, reason="numba not installed")
@pytest.mark.parametrize("method, kernel", [("fast", "_numba_stream.stream_step"),
                                            ("l0", "_numba_l0_step.stream_guess")])
def test_a_read_only_or_strided_row_compiles_no_new_step(method, kernel):
    """The compiled step is compiled for the C-contiguous, writeable float64 row the stream
    makes; a read-only row or a strided view of a record (a column of a Fortran-order array)
    goes through the general path: the same answers, and no new specialisation of the step
    compiled in the middle of the stream (seconds each)."""
    import importlib

    mod, name = kernel.split(".")
    dispatcher = getattr(importlib.import_module(f"secest.decoders.{mod}"), name)
    rng = np.random.default_rng(3)
    sysm = random_system(np.random.default_rng(8), n=6, p=5)
    T = 26  # Theorem 1's horizon at q = 2 (l0's step needs it)
    Y = _stream(rng, sysm, T + 30, 2)
    plain, odd = StreamingDecoder(sysm, T, method=method), StreamingDecoder(sysm, T, method=method)
    assert plain._step is not None
    F = np.asfortranarray(Y)  # its rows are strided views
    for y in Y[: T + 2]:  # the step compiled for the plain row
        plain.update(y)
        odd.update(y.copy())
    before = len(dispatcher.signatures)
    for k in range(T + 2, len(Y)):
        ro = Y[k].copy()
        ro.setflags(write=False)
        row = ro if k % 2 else F[k]
        assert not row.flags.carray
        a, b = plain.update(Y[k].copy()), odd.update(row)
        np.testing.assert_array_equal(a.x0, b.x0)
        np.testing.assert_array_equal(a.attacked, b.attacked)
        assert a.status == b.status
    assert len(dispatcher.signatures) == before


@pytest.mark.skipif(not HAVE_NUMBA, reason="numba not installed")
@pytest.mark.parametrize("method", ["fast", "l0"])
def test_the_compiled_step_calls_its_kernels_entry_point_after_the_first_call(method):
    """The first compiled call goes through numba's dispatcher (compile or cache load), the
    later ones to the compiled entry point for those argument types (no dispatch): the same
    answers as the dispatcher's on the same state, a strided row included (copied first)."""
    rng = np.random.default_rng(11)
    sysm = random_system(np.random.default_rng(8), n=6, p=5)
    T = 26
    Y = _stream(rng, sysm, T + 12, 2)
    a, b = StreamingDecoder(sysm, T, method=method), StreamingDecoder(sysm, T, method=method)
    for y in Y[: T + 1]:
        a.update(y), b.update(y)
    step = a._step
    assert step._run in {o.entry_point for o in step._kernel.overloads.values()}
    b._step._run = b._step._kernel  # every call through the dispatcher
    F = np.asfortranarray(Y)
    for k in range(T + 1, len(Y)):
        ra, rb = a.update(F[k] if k % 2 else Y[k]), b.update(Y[k])
        assert (ra.path, ra.status) == (rb.path, rb.status)
        np.testing.assert_array_equal(ra.x0, rb.x0)
        np.testing.assert_array_equal(ra.attacked, rb.attacked)
