"""Inputs that cannot crash a decoder: every method and ``StreamingDecoder`` on all-zero and
constant windows, scales 1e-300 … 1e300, integer input, missing entries anywhere (single
entries, whole steps, whole sensors, everything), rank-deficient data and observation patterns.

Finite real input never raises and never warns (pytest turns every warning into an error), and
the status tells the truth: ``unobservable`` exactly when the observed rows of Φ have rank < n
(checked by numpy's rank), an estimate exactly when the status says there is one, exact l1
answers at the optimum of an independent LP (another form, HiGHS's interior point), and data
scaled by a power of two decoded as the same window scaled.
"""

import os

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from secest import DecodeStatus, InputError, LTISystem, SecureDecoder, StreamingDecoder
from secest.decoders import METHODS

from .helpers import attacked_window, independent_lad, random_system

T, N_STATES, N_SENSORS = 8, 3, 5
SYSTEM = random_system(np.random.default_rng(4), n=N_STATES, p=N_SENSORS)
PHI = SYSTEM.observability(T)
#: statuses that carry an estimate (a finite x0); the others carry NaN and a zero attack
ESTIMATES = {DecodeStatus.OPTIMAL, DecodeStatus.CONVERGED, DecodeStatus.MAX_ITER,
             DecodeStatus.UNCERTIFIED}
DECODERS = {m: SecureDecoder(SYSTEM, T, method=m) for m in sorted(METHODS)}
#: a third of the profile's examples per method (SECEST_HYPOTHESIS_EXAMPLES=300 searches deeper)
FEW = settings(max_examples=max(4, int(os.environ.get("SECEST_HYPOTHESIS_EXAMPLES", "25")) // 3),
               deadline=None)


@st.composite
def windows(draw):
    """A (T, p) window: attacked, zero, constant or rank-one data, at a scale 1e-300 … 1e300,
    maybe integer-valued, with a pattern of missing entries."""
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    kind = draw(st.sampled_from(["attacked", "clean", "zero", "constant", "rank-one"]))
    if kind in ("attacked", "clean"):
        Y = attacked_window(rng, SYSTEM, T, 1 if kind == "attacked" else 0)[1]
    elif kind == "zero":
        Y = np.zeros((T, N_SENSORS))
    elif kind == "constant":
        Y = np.full((T, N_SENSORS), rng.normal())
    else:
        Y = np.outer(rng.normal(size=T), rng.normal(size=N_SENSORS))
    exponent = draw(st.integers(-300, 300))
    big = np.abs(Y).max()
    if big > 0:
        Y = Y / big * 10.0**exponent
    if draw(st.booleans()):  # integer-valued (as int64 where it fits)
        Y = np.round(Y * 100.0)
        if np.abs(Y).max() < 2**53:
            Y = Y.astype(np.int64)
    pattern = draw(st.sampled_from(["none", "entries", "step", "sensor", "most", "all"]))
    if pattern != "none":
        Y = Y.astype(float)
        if pattern == "entries":
            Y[rng.random(Y.shape) < 0.2] = np.nan
        elif pattern == "step":
            Y[rng.integers(T)] = np.nan
        elif pattern == "sensor":
            Y[:, rng.integers(N_SENSORS)] = np.nan
        elif pattern == "most":  # few rows left: often too few to determine x0
            Y[rng.random(Y.shape) < 0.9] = np.nan
        else:
            Y[:] = np.nan
    return Y


def _observable(Y) -> bool:
    rows = ~np.isnan(np.asarray(Y, dtype=float)).ravel()
    return rows.sum() >= N_STATES and np.linalg.matrix_rank(PHI[rows]) == N_STATES


def _rounding(Y) -> float:
    """Objectives of exact fits are rounding: compare them against the data's l1 size."""
    return 1e-9 * float(np.nansum(np.abs(np.asarray(Y, dtype=float))))


def _check_honest(method, Y, res):
    """The result's status tells the truth about the window."""
    Yf = np.asarray(Y, dtype=float)
    miss = np.isnan(Yf)
    np.testing.assert_array_equal(res.missing, miss)
    assert np.all(res.attack[miss] == 0.0) and np.isfinite(res.attack).all()
    assert (res.status == DecodeStatus.UNOBSERVABLE) == (not _observable(Y))
    if res.status in ESTIMATES:
        assert np.isfinite(res.x0).all()
    else:
        assert np.isnan(res.x0).all() and not res.attack.any() and not res.success
    r = Yf.ravel()[~miss.ravel()]
    scale = np.abs(r).max(initial=0.0)
    if res.status in ESTIMATES and scale == 0.0:
        np.testing.assert_array_equal(res.x0, 0.0)  # a zero window is explained by x0 = 0
    if METHODS[method].exact_l1 and res.status == DecodeStatus.OPTIMAL and scale > 0:
        Phi = PHI[~miss.ravel()]
        e = res.attack.ravel()[~miss.ravel()]
        # Φ x0 + Ê = r, and ‖Ê‖₁ is the optimum of an independent LP on the unit-scale data
        np.testing.assert_allclose((Phi @ (res.x0 / scale) + e / scale), r / scale, atol=1e-7)
        _, want = independent_lad(Phi, r / scale)
        assert res.objective / scale == pytest.approx(want, rel=1e-6, abs=1e-8)


@pytest.mark.parametrize("method", sorted(METHODS))
@FEW
@given(Y=windows())
def test_finite_windows_get_an_honest_answer(method, Y):
    res = DECODERS[method].decode(Y)
    _check_honest(method, Y, res)
    Yf = np.asarray(Y, dtype=float)
    big = np.nanmax(np.abs(Yf), initial=0.0)
    if res.status in ESTIMATES and big > 0:  # scaled by 2**±200 it is decoded as scaled
        unit = np.ldexp(Yf, -int(np.frexp(big)[1]))  # exact: a power of two
        ref = DECODERS[method].decode(unit)
        for k in (-200, 200):
            far = DECODERS[method].decode(np.ldexp(unit, k))
            assert far.status == ref.status
            np.testing.assert_allclose(far.x0, np.ldexp(ref.x0, k), rtol=1e-9,
                                       atol=np.ldexp(1e-12 * np.abs(ref.x0).max(), k))


@pytest.mark.parametrize("method", sorted(METHODS))
@settings(FEW, max_examples=max(2, FEW.max_examples // 3))
@given(Ys=st.lists(windows(), min_size=2, max_size=4))
def test_decode_many_answers_each_window_as_decode(method, Ys):
    dec = DECODERS[method]
    batch = dec.decode_many(np.array([np.asarray(Y, dtype=float) for Y in Ys]))
    for i, Y in enumerate(Ys):
        one = dec.decode(Y)
        assert batch.status[i] == one.status
        np.testing.assert_array_equal(np.isnan(batch.x0[i]), np.isnan(one.x0))
        if one.status == DecodeStatus.OPTIMAL and METHODS[method].exact_l1:
            assert batch.objective[i] == pytest.approx(one.objective, rel=1e-7, abs=_rounding(Y))


@pytest.mark.parametrize("method", sorted(METHODS))
@settings(FEW, max_examples=max(2, FEW.max_examples // 2))
@given(Ys=st.lists(windows(), min_size=1, max_size=3), seed=st.integers(0, 2**32 - 1))
def test_streaming_answers_every_window_honestly(method, Ys, seed):
    """Measurements from several such windows, one after another (zero rows, dropouts, jumps
    in scale): each streamed window is honest and, for exact methods, at decode's optimum."""
    stream = StreamingDecoder(SYSTEM, T, method=method)
    rows = np.concatenate([np.asarray(Y, dtype=float) for Y in Ys])
    dec = DECODERS[method]
    for k, y in enumerate(rows):
        res = stream.update(y)
        if k < T - 1:
            assert res is None
            continue
        window = rows[k - T + 1 : k + 1]
        _check_honest(method, window, res)
        one = dec.decode(window)
        assert res.status == one.status
        if one.status == DecodeStatus.OPTIMAL and METHODS[method].exact_l1:
            assert res.objective == pytest.approx(one.objective, rel=1e-7, abs=_rounding(window))


def test_known_inputs_whose_response_overflows_are_an_input_error():
    rng = np.random.default_rng(1)
    sysm = random_system(rng, n=3, p=5, m=1)
    U = np.full((T, 1), 1e308)
    with pytest.raises(InputError, match=r"Y - Gamma U overflows float64"):
        SecureDecoder(sysm, T).decode(np.zeros((T, 5)), U)
    stream = StreamingDecoder(sysm, T)
    with pytest.raises(InputError, match=r"Y - Gamma U overflows float64"):
        for _ in range(T):
            stream.update(np.zeros(5), u=np.array([1e308]))
    with pytest.raises(InputError, match=r"Ys - Gamma Us overflows float64"):
        SecureDecoder(sysm, T).decode_many(np.zeros((2, T, 5)), np.full((2, T, 1), 1e308))


def test_an_all_zero_window_is_x0_zero_for_every_method():
    """A vehicle at rest at the origin (the LAPACK DLASCL crash of ``group``, the overflow
    warnings of ``fast``/``irl1`` before the front end answered it)."""
    for method, dec in DECODERS.items():
        res = dec.decode(np.zeros((T, N_SENSORS)))
        assert res.status == DecodeStatus.OPTIMAL and res.path == "zero-window", method
        np.testing.assert_array_equal(res.x0, 0.0)
        assert not res.attacked.any() and res.objective == 0.0


def test_a_tiny_window_is_certified_like_its_unit_scale_copy():
    """``lad`` said uncertified at 1e-300 (HiGHS's absolute tolerances); now every exact method
    certifies it, the same optimum as at unit scale."""
    _, Y, _ = attacked_window(np.random.default_rng(3), SYSTEM, T, 1)
    for method in ("lad", "qr-lp", "fast"):
        unit = DECODERS[method].decode(Y)
        tiny = DECODERS[method].decode(Y * 1e-300)
        assert tiny.status == unit.status == DecodeStatus.OPTIMAL, method
        np.testing.assert_allclose(tiny.x0, unit.x0 * 1e-300, rtol=1e-6)
        assert tiny.objective == pytest.approx(unit.objective * 1e-300, rel=1e-6)
    assert isinstance(SYSTEM, LTISystem)


@pytest.mark.parametrize("method", sorted(METHODS))
def test_complex_input_is_an_input_error_for_every_entry(method):
    """Complex Y (even with a zero imaginary part) was cast to real with a ComplexWarning; now
    every public entry refuses it, naming the argument: decode, decode_many and a stream's
    update, before and after its first full window (the compiled step's path)."""
    dec = DECODERS[method]
    Y = np.ones((T, N_SENSORS), dtype=complex)
    msg = r"^{} must be real; got a complex array \(dtype complex128\)"
    with pytest.raises(InputError, match=msg.format("Y")):
        dec.decode(Y)
    with pytest.raises(InputError, match=msg.format("Ys")):
        dec.decode_many(Y[None])
    stream = StreamingDecoder(SYSTEM, T, method=method)
    with pytest.raises(InputError, match=msg.format("y")):
        stream.update(Y[0])
    for _ in range(T):
        stream.update(np.ones(N_SENSORS))
    with pytest.raises(InputError, match=msg.format("y")):
        stream.update(Y[0])
    assert stream.measurements == T  # the refused rows did not enter the window
