"""What reaches a compiled kernel's entry point (which checks an array argument no further than
its item size): handed-in results and rows of every form read as their float64 copies; the
records made from one answer buffer stay frozen through pickle, copy and a concurrent fill."""

import dataclasses

import numpy as np
import pytest

from secest import InputError, KalmanFilter, SecureKalmanFilter, StreamingDecoder

from .helpers import random_system

pytest.importorskip("numba")


def _stream(rng, sysm, steps):
    """One attacked sensor a step (50× the signal), noise-free."""
    x = rng.normal(size=sysm.n_states)
    Y = np.empty((steps, sysm.n_sensors))
    for k in range(steps):
        y = sysm.C @ x
        y[k % sysm.n_sensors] += 50.0
        Y[k], x = y, sysm.A @ x
    return Y


def test_the_kalman_step_calls_its_kernels_entry_point():
    """``KalmanFilter`` looks up ``predict_update``'s compiled entry point (no type dispatch,
    ``secest._compiled``), but numba (0.68) refuses ``Dispatcher.compile`` on a dispatcher
    compiled for an explicit signature ("compilation disabled") before it looks the overload
    up, and ``entry_point`` then silently falls back to the dispatcher: the filter step pays
    the dispatch it was meant to skip."""
    from secest.filters import _numba_kalman

    sysm = random_system(np.random.default_rng(1), n=4, p=5)
    kf = KalmanFilter(sysm, 0.01 * np.eye(4), 0.01 * np.eye(5))
    assert kf._kernel in {o.entry_point for o in _numba_kalman.predict_update.overloads.values()}


@pytest.mark.parametrize(("correction", "dtype"), [
    ("subtract-all", object), ("subtract-flagged", object), ("subtract-all", np.longdouble)])
def test_a_handed_in_attack_that_is_not_a_real_float_of_64_bits_or_less_is_an_input_error(
        correction, dtype):
    """A handed-in ``decoded=`` whose ``attack`` is an object array (of floats) or long double
    makes the corrected row ``y − ê`` of that dtype, which would reach the compiled filter
    step: numba's dispatcher rejects it with a bare ``TypeError`` ("No matching definition"),
    and an entry point (no dispatch; it checks an array's item size only, 8 bytes for an
    object pointer) would read the pointers as floats. The result's arrays are checked
    (``_check_decoded``)."""
    rng = np.random.default_rng(2)
    sysm = random_system(rng, n=4, p=5)
    T = 6
    Y = _stream(rng, sysm, T + 2)
    sd = StreamingDecoder(sysm, T, method="fast")
    filt = SecureKalmanFilter(sysm, 0.01 * np.eye(4), 0.01 * np.eye(5), T, method=None,
                              correction=correction)
    for y in Y[:-1]:
        filt.step(y, decoded=sd.update(y))
    res = sd.update(Y[-1])
    odd = dataclasses.replace(res, attack=np.array(res.attack, dtype=dtype))
    with pytest.raises(InputError, match="attack"):
        filt.step(Y[-1], decoded=odd)


@pytest.mark.parametrize("dtype", [np.float32, np.int64, np.dtype(">f8")])
def test_a_handed_in_attack_of_another_dtype_is_subtracted_as_float64(dtype):
    """``y − ê`` with a handed-in ``attack`` of another real dtype of at most 64 bits: the
    step runs on the float64 row, as with the same attack in float64 (the compiled step's
    entry point reads the row as float64, unchecked)."""
    rng = np.random.default_rng(3)
    sysm = random_system(rng, n=4, p=5)
    T = 6
    Y = _stream(rng, sysm, T + 2)
    sd = StreamingDecoder(sysm, T, method="fast")
    args = (sysm, 0.01 * np.eye(4), 0.01 * np.eye(5), T)
    a = SecureKalmanFilter(*args, method=None, correction="subtract-all")
    b = SecureKalmanFilter(*args, method=None, correction="subtract-all")
    for y in Y:
        res = sd.update(y)
        other = None if res is None else dataclasses.replace(
            res, attack=res.attack.astype(dtype).astype(np.float64))
        odd = None if res is None else dataclasses.replace(res, attack=res.attack.astype(dtype))
        ea, eb = a.step(y, decoded=other), b.step(y, decoded=odd)
        np.testing.assert_allclose(eb.x, ea.x, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(eb.corrected, ea.corrected, rtol=1e-12, atol=1e-12)


def _records():
    """A stream's results of every kind (packed, plain) and a filter's records (packed,
    plain: the numpy step)."""
    rng = np.random.default_rng(4)
    sysm = random_system(rng, n=4, p=5)
    T = 6
    Y = _stream(rng, sysm, T + 3)
    out = {}
    for name in ("packed", "plain"):
        sd = StreamingDecoder(sysm, T, method="fast")
        if name == "plain":
            Y[-1, 0] = np.nan  # (a window with a missing entry: the front end's result)
        out[f"{name} DecodeResult"] = [sd.update(y) for y in Y][-1]
        kf = KalmanFilter(sysm, 0.01 * np.eye(4), 0.01 * np.eye(5))
        if name == "plain":
            kf._kernel = None  # the numpy step: a plain Estimate
        out[f"{name} Estimate"] = kf.step(Y[0])
    return out


@pytest.mark.parametrize("name", ["packed DecodeResult", "plain DecodeResult",
                                  "packed Estimate", "plain Estimate"])
@pytest.mark.parametrize("how", ["pickle", "deepcopy"])
def test_a_records_pickle_and_deep_copy_have_read_only_arrays(name, how):
    """A frozen record's arrays are read-only, its pickle's and deep copy's too: a packed
    record's are (rebuilt through ``__init__``), a plain one's were writable (the default
    reduction sets the unpickled, writable, arrays past ``__post_init__``), so the two kinds
    of one record disagreed."""
    import copy
    import pickle

    rec = _records()[name]
    assert type(rec).__name__ == ("Packed" + name.split()[1] if name.startswith("packed")
                                  else name.split()[1])
    back = pickle.loads(pickle.dumps(rec)) if how == "pickle" else copy.deepcopy(rec)
    for field in dataclasses.fields(rec):
        value = getattr(back, field.name)
        if isinstance(value, np.ndarray):
            assert not value.flags.writeable, field.name


def test_the_kalman_entry_point_reads_every_row_form_as_its_contiguous_float64_copy():
    """With the entry point (no dispatch, no type check beyond the item size), the filter's
    rows and drops of every form the public API takes — strided, read-only, big-endian,
    unaligned, lists, ints — give the records of their contiguous float64 copies (a guard for
    the fix above: each is checked, or converted, before the compiled call)."""
    from secest.filters import _numba_kalman

    rng = np.random.default_rng(5)
    sysm = random_system(rng, n=4, p=5, m=2)
    a, b = (KalmanFilter(sysm, 0.01 * np.eye(4), 0.01 * np.eye(5)) for _ in range(2))
    assert b._kernel in {o.entry_point for o in _numba_kalman.predict_update.overloads.values()}

    def odd(v, i):
        if i == 0:
            big = np.empty(2 * v.size, v.dtype)
            big[::2] = v
            return big[::2]
        if i == 1:
            ro = v.copy()
            ro.setflags(write=False)
            return ro
        if i == 2:
            return v.astype(v.dtype.newbyteorder(">")) if v.dtype != bool else list(v)
        if i == 3 and v.dtype != bool:
            raw = bytearray(v.size * 8 + 1)
            un = np.ndarray(v.size, np.float64, buffer=raw, offset=1)
            un[:] = v
            return un
        return list(v)

    for k in range(60):
        y, u = np.round(rng.normal(size=5), 2), rng.normal(size=2)
        if k % 7 == 0:
            y[k % 5] = np.nan
        drop = rng.random(5) < 0.2
        i = k % 5
        if k % 2:
            ea, eb = a.step(y.copy(), u.copy()), b.step(odd(y, i), odd(u, i))
        else:
            a.predict(u.copy())
            b.predict(odd(u, i))
            ea, eb = a.update(y.copy(), drop=drop.copy()), b.update(odd(y, i), drop=odd(drop, i))
        for field in dataclasses.fields(ea):
            want, got = getattr(ea, field.name), getattr(eb, field.name)
            if isinstance(want, np.ndarray):
                np.testing.assert_array_equal(got, want, err_msg=f"{k} {field.name}")
            else:
                assert got == want, (k, field.name)


def test_a_packed_field_read_while_the_record_is_filled_is_made():
    """``_packed``'s fill (repr, ==, hash, pickle, copy) pops the record's source before it
    makes the missing fields, so a field read meanwhile (another thread: a monitor printing a
    record while the filter reads it; here, deterministically, a maker that reads another
    field) finds no source: ``AttributeError: ... no attribute '_source'``. (Seen with two
    threads over 20000 ``PackedEstimate`` records at a 1 µs switch interval.)"""
    from secest._packed import pack, packed_class

    @dataclasses.dataclass(frozen=True)
    class Pair:
        a: int
        b: int

    # the source holds the record: maker ``a`` reads field ``b`` as another thread would
    Packed = packed_class(Pair, {"a": lambda s: s[0].b + 1, "b": lambda s: 41}, name="Packed",
                          doc="")
    source = [None]
    rec = source[0] = pack(Packed, source)
    assert repr(rec) == "test_a_packed_field_read_while_the_record_is_filled_is_made.<locals>." \
                        "Pair(a=42, b=41)"
    assert (rec.a, rec.b) == (42, 41)
