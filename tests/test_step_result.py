"""The result of a compiled streaming step (``PackedDecodeResult``, made from the step's
answer buffer with one slot write) against the results built the other ways, field by field.

For ``method="fast"`` and ``method="l0"`` the same stream runs through a decoder with its
compiled step, one without it (``_step = None``: every window through ``SecureDecoder.solve``
and the eager ``result`` with a ``Solution``) and, window by window, a cold
``SecureDecoder(...).decode`` of the window (an independent solve, no warm start: every field
but the path, the gap and for l0 the message, which tell how it was found). The streams hold
a window with a missing entry, windows the fast kernel hands to HiGHS (a pivot limit of 0) and, for
l0, a burst beyond ``q`` (``no_explanation``): those are the front end's own results. Each
result must be frozen, with read-only arrays, print as a ``DecodeResult`` and pickle to one.
"""

import copy
import dataclasses
import pickle

import numpy as np
import pytest

from secest import DecodeResult, DecodeStatus, SecureDecoder, StreamingDecoder
from secest.decoders.result import PackedDecodeResult

from .helpers import random_system

pytest.importorskip("numba")

FIELDS = [f.name for f in dataclasses.fields(DecodeResult)]
EXACT = ("status", "success", "method", "path", "message", "gap")
PROPERTIES = ("last_attack", "last_attacked")


def _stream(rng, sysm, steps, q, missing_at=(), burst_at=()):
    """``q`` attacked sensors a step (``q + 1`` at ``burst_at``), a missing entry at
    ``missing_at``; noise-free."""
    x = rng.normal(size=sysm.n_states)
    p = sysm.n_sensors
    Y = np.empty((steps, p))
    for k in range(steps):
        y = sysm.C @ x
        idx = rng.choice(p, size=q + 1 if k in burst_at else q, replace=False)
        y[idx] += rng.normal(size=idx.size) * 50.0
        if k in missing_at:
            y[(idx[0] + 1) % p] = np.nan
        Y[k], x = y, sysm.A @ x
    return Y


def _check_record(res):
    """Frozen, read-only arrays, a ``DecodeResult``'s repr and pickle."""
    assert isinstance(res, DecodeResult)
    shown = repr(res)  # (a packed result prints itself filled)
    assert shown.startswith("DecodeResult(x0=") and type(res) is DecodeResult
    with pytest.raises(dataclasses.FrozenInstanceError):
        res.x0 = None
    for name in ("x0", "x_end", "attack", "attacked", "missing"):
        arr = getattr(res, name)
        assert not arr.flags.writeable
    back = pickle.loads(pickle.dumps(res))
    assert type(back) is DecodeResult and repr(back) == shown


def _equal(got, want, names, atol=1e-9):
    for name in names:
        a, b = getattr(got, name), getattr(want, name)
        if isinstance(b, np.ndarray):
            assert a.shape == b.shape and a.dtype == b.dtype, name
            if b.dtype == bool:
                np.testing.assert_array_equal(a, b, err_msg=name)
            else:
                scale = max(float(np.abs(b[np.isfinite(b)]).max(initial=0.0)), 1.0)
                np.testing.assert_allclose(a, b, rtol=0, atol=atol * scale, equal_nan=True,
                                           err_msg=name)
        elif name == "objective":
            assert a == pytest.approx(b, rel=1e-9, abs=1e-12), name
        elif name == "gap" and b != b:
            assert a != a, name
        elif name == "gap":
            assert a == pytest.approx(b, rel=0, abs=1e-12), name
        else:
            assert a == b and type(a) is type(b), (name, a, b)


def _run(method, sysm, T, Y, **options):
    a = StreamingDecoder(sysm, T, method=method, **options)
    b = StreamingDecoder(sysm, T, method=method, **options)
    assert a._step is not None
    b._step = None  # the non-stepped path: SecureDecoder.solve and result with a Solution
    cold = SecureDecoder(sysm, T, method=method, **options)
    packed, statuses, paths = 0, set(), set()
    for k, y in enumerate(Y):
        ra, rb = a.update(y), b.update(y)
        if rb is None:
            assert ra is None
            continue
        packed += type(ra) is PackedDecodeResult
        rc = cold.decode(Y[k - T + 1 : k + 1])
        _equal(ra, rb, FIELDS)  # every field as the front end builds it
        np.testing.assert_array_equal(ra.last_attacked, rb.attacked[-1])
        # an independent solve: every field but how it was found (and the gap: its witness's)
        _equal(ra, rc, [f for f in FIELDS if f not in ("path", "message", "gap")], atol=1e-7)
        _check_record(ra)
        statuses.add(ra.status)
        paths.add(ra.path)
    return packed, statuses, paths


def test_fast_step_results_equal_the_front_ends_field_by_field():
    rng = np.random.default_rng(3)
    sysm = random_system(rng, n=6, p=5)
    T = 20
    Y = _stream(rng, sysm, T + 60, 2, missing_at=(T + 20,))
    packed, statuses, paths = _run("fast", sysm, T, Y)
    assert packed > 40 and {"fast-predict", "fast-simplex"} <= paths
    assert statuses == {DecodeStatus.OPTIMAL}
    # no pivots allowed: the kernel's windows that need the simplex go to HiGHS
    packed, _, paths = _run("fast", sysm, T, Y, max_pivots=0)
    assert packed and "highs-fallback" in paths


def test_l0_step_results_equal_the_front_ends_field_by_field():
    rng = np.random.default_rng(4)
    sysm = random_system(np.random.default_rng(8), n=6, p=5)
    T = 26  # Theorem 1's horizon for this system at q = 2 (tests/test_l0_step.py)
    Y = _stream(rng, sysm, T + 110, 2, missing_at=(T + 10,), burst_at=(T + 60,))
    packed, statuses, paths = _run("l0", sysm, T, Y, q=2)
    assert packed > 30 and "l0-guess" in paths
    assert DecodeStatus.NO_EXPLANATION in statuses


def _uses():
    """What makes a packed result whole and plain (None: only field reads)."""
    return {
        "none": None,
        "repr": repr,
        "pickle": lambda r: pickle.loads(pickle.dumps(r)),
        "copy": copy.copy,
        "deepcopy": copy.deepcopy,
        "replace": dataclasses.replace,
        "eq": lambda r: r == r,
    }


def test_a_packed_result_makes_each_field_once_whatever_is_read_first():
    """Fields read in a random order (a random part of them) are the front end's values, each
    made once (read again, the same object; still the same once the result is made whole);
    any use that makes it whole (repr, pickle, copy, ==) leaves a plain DecodeResult with
    every field, equal to the front end's, and nothing else; replace's copy is plain."""
    rng = np.random.default_rng(5)
    sysm = random_system(rng, n=6, p=5)
    T = 20
    Y = _stream(rng, sysm, T + 90, 2)
    a, b = StreamingDecoder(sysm, T), StreamingDecoder(sysm, T)
    b._step = None  # the front end's eager results
    pick = np.random.default_rng(6)
    uses = _uses()
    seen = dict.fromkeys(uses, 0)
    for k, y in enumerate(Y):
        ra, rb = a.update(y), b.update(y)
        if k < T - 1 or type(ra) is not PackedDecodeResult:
            continue
        names = [FIELDS[i] for i in pick.permutation(len(FIELDS))[: pick.integers(0, 13)]]
        for prop in ("last_attack", "last_attacked"):  # (properties: a new view each read)
            if pick.random() < 0.3:
                names.insert(int(pick.integers(0, len(names) + 1)), prop)
        made = {}
        for name in names:
            made[name] = getattr(ra, name)
            assert name in PROPERTIES or getattr(ra, name) is made[name], name  # made once
            _equal(ra, rb, [name])
        use = list(uses)[k % len(uses)]
        seen[use] += 1
        if uses[use] is not None:
            out = uses[use](ra)
            if use != "replace":  # (which reads every field, and leaves the record packed)
                assert type(ra) is DecodeResult and sorted(vars(ra)) == sorted(FIELDS), use
            if use in ("pickle", "copy", "deepcopy", "replace"):
                assert type(out) is DecodeResult and out is not ra
                _equal(out, rb, FIELDS)
        for name, value in made.items():
            if name not in PROPERTIES:
                assert getattr(ra, name) is value, name
        _equal(ra, rb, FIELDS)
        assert ra.attack.base is ra.x0.base is ra.x_end.base  # views of the step's one buffer
        if uses[use] is None:
            assert isinstance(ra, DecodeResult) and repr(ra).startswith("DecodeResult(x0=")
    assert min(seen.values()) >= 5, seen


def test_replace_of_a_packed_result_is_a_plain_result_with_the_change():
    rng = np.random.default_rng(7)
    sysm = random_system(rng, n=6, p=5)
    s = StreamingDecoder(sysm, 20)
    for y in _stream(rng, sysm, 30, 2):
        res = s.update(y)
    assert type(res) is PackedDecodeResult
    x0 = res.x0  # one field made before
    new = dataclasses.replace(res, path="elsewhere")
    assert type(new) is DecodeResult and new.path == "elsewhere" and new.x0 is x0
    assert not new.attack.flags.writeable and new.message == res.message
    with pytest.raises(dataclasses.FrozenInstanceError):
        res.path = "x"


def test_last_attacked_of_a_record_filled_meanwhile_falls_back_to_its_made_fields():
    """A thread may hold a packed record's ``last_attacked`` property while another fills the
    record (it then has no source): the property answers from the filled fields, as a packed
    field does, instead of raising AttributeError."""
    rng = np.random.default_rng(3)
    sysm = random_system(rng, n=4, p=5)
    s = StreamingDecoder(sysm, 8)
    res = None
    for y in _stream(rng, sysm, 12, 1):
        res = s.update(y) or res
    assert type(res) is PackedDecodeResult
    prop = PackedDecodeResult.last_attacked.fget  # the packed class's, as the other thread has
    repr(res)  # fills it: a plain DecodeResult without its source
    assert type(res) is DecodeResult
    np.testing.assert_array_equal(prop(res), res.attacked[-1])
