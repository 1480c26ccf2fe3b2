"""The compiled predict + update (numba) is the numpy filter step, to rounding.

Both paths run side by side on the same calls — random systems with known inputs, process noise,
correlated measurement noise, missing entries, dropped sensors, innovation-gate rejections,
steps where nothing is reported or everything is left out — and every field of every record is
compared: the floats to a relative 1e-9 of their scale, the masks exactly. The numpy path is the
reference (it is what runs without numba); the compiled one is what runs by default with it.
"""

import dataclasses

import numpy as np
import pytest

import secest
from secest import GatedKalmanFilter, KalmanFilter, LTISystem, SecureKalmanFilter
from secest.filters import _numba_kalman  # noqa: F401  (skips below without numba)

pytest.importorskip("numba")

FLOATS = ("x", "P", "x_prior", "P_prior", "innovation", "innovation_std", "attack_estimate",
          "corrected")
MASKS = ("used", "missing", "rejected", "flagged")


def _spd(rng, n, floor):
    M = rng.normal(size=(n, n))
    return M @ M.T / n + floor * np.eye(n)


def _system(rng, n, p, m):
    A = rng.normal(size=(n, n))
    A *= 0.95 / np.abs(np.linalg.eigvals(A)).max()
    B = rng.normal(size=(n, m)) if m else None
    return LTISystem(A, rng.normal(size=(p, n)), B=B)


def _pair(cls, system, rng, **kw):
    """The same filter twice: compiled (the default with numba) and the numpy reference."""
    n, p = system.n_states, system.n_sensors
    args = dict(Q=_spd(rng, n, 0.01), R=_spd(rng, p, 0.1), x0=rng.normal(size=n),
                P0=_spd(rng, n, 0.5), **kw)
    fast, ref = cls(system, **args), cls(system, **args)
    inner = (lambda f: f.kf) if cls is SecureKalmanFilter else (lambda f: f)
    assert inner(fast)._kernel is not None
    inner(ref)._kernel = None
    return fast, ref


def _same(a, b):
    for name in FLOATS:
        u, v = getattr(a, name), getattr(b, name)
        scale = max(1.0, float(np.abs(v).max(initial=0.0)))
        np.testing.assert_allclose(u, v, rtol=1e-9, atol=1e-9 * scale, err_msg=name)
    for name in MASKS:
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
    assert (a.k, a.decoded, a.decode_status) == (b.k, b.decoded, b.decode_status)
    if b.x_secure is None:
        assert a.x_secure is None
    else:
        np.testing.assert_allclose(a.x_secure, b.x_secure, rtol=1e-9, atol=1e-9)
    for name in FLOATS + MASKS:
        assert not getattr(a, name).flags.writeable, name


def _row(rng, p, k):
    """y(k) with outliers (for the gate) and, at some steps, missing entries; every 9th step
    nothing is reported."""
    y = rng.normal(size=p)
    y[rng.random(p) < 0.25] += rng.choice([-1, 1]) * 30.0
    if k % 9 == 8:
        y[:] = np.nan
    elif k % 3 == 0:
        y[rng.random(p) < 0.3] = np.nan
    return y


@pytest.mark.parametrize(("n", "p", "m", "seed"), [(4, 3, 2, 0), (10, 5, 0, 1), (6, 8, 1, 2),
                                                   (1, 1, 0, 3)])
@pytest.mark.parametrize("cls", [KalmanFilter, GatedKalmanFilter])
def test_compiled_step_is_the_numpy_step(cls, n, p, m, seed):
    rng = np.random.default_rng(seed)
    system = _system(rng, n, p, m)
    kw = {"gate": 2.0} if cls is GatedKalmanFilter else {}
    fast, ref = _pair(cls, system, rng, **kw)
    counts = dict.fromkeys(("missing", "rejected", "partial", "none used"), 0)
    for k in range(60):
        y = _row(rng, p, k)
        u = rng.normal(size=m) if m and k % 4 else None
        if k % 5 == 4:  # predict and update called apart, with a drop mask
            drop = rng.random(p) < 0.3
            fast.predict(u)
            ref.predict(u)
            a, b = fast.update(y, drop=drop), ref.update(y, drop=drop)
        else:
            a, b = fast.step(y, u), ref.step(y, u)
        _same(a, b)
        counts["missing"] += b.missing.any()
        counts["rejected"] += b.rejected.any()
        counts["partial"] += 0 < b.used.sum() < p
        counts["none used"] += not b.used.any()
    np.testing.assert_allclose(fast.P, ref.P, rtol=1e-9, atol=1e-12)
    # the cases above happened (the gate only for the gated filter)
    assert counts["missing"] >= 10 and counts["none used"] >= 6
    if p > 1:
        assert counts["partial"] >= 10
    if cls is GatedKalmanFilter:
        assert counts["rejected"] >= 10


def test_compiled_batch_is_the_numpy_batch():
    rng = np.random.default_rng(7)
    system = _system(rng, 5, 4, 2)
    fast, ref = _pair(GatedKalmanFilter, system, rng, gate=2.5)
    Ys = np.array([_row(rng, 4, k) for k in range(40)])
    Us = rng.normal(size=(40, 2))
    a, b = fast.filter(Ys, Us), ref.filter(Ys, Us)
    for name in ("x", "P", "innovation", "innovation_std", "corrected"):
        np.testing.assert_allclose(getattr(a, name), getattr(b, name), rtol=1e-9, atol=1e-9)
    for name in ("used", "missing", "rejected"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))


@pytest.mark.parametrize("correction", secest.filters.CORRECTIONS)
def test_compiled_secure_filter_is_the_numpy_one(correction):
    """Fed the same decodes (attacked sensors flagged and left out or subtracted), with a
    per-sensor tolerance (flags computed by the filter) and the gate."""
    rng = np.random.default_rng(11)
    n, p, T = 4, 6, 8
    system = _system(rng, n, p, 0)
    x = rng.normal(size=n)
    Ys = np.empty((60, p))
    for k in range(60):
        Ys[k] = system.C @ x + 0.01 * rng.normal(size=p)
        Ys[k, k % p] += 5.0  # one attacked sensor per step
        if k % 7 == 3:
            Ys[k, (k + 1) % p] = np.nan
        x = system.A @ x
    tol = 0.2 + 0.1 * np.arange(p)
    dec = secest.StreamingDecoder(system, T)
    decoded = [dec.update(y) for y in Ys]
    fast, ref = _pair(SecureKalmanFilter, system, rng, horizon=T, correction=correction,
                      attack_tol=tol, gate=3.0)
    flagged = 0
    for y, res in zip(Ys, decoded, strict=True):
        a, b = fast.step(y, decoded=res), ref.step(y, decoded=res)
        _same(a, b)
        flagged += b.flagged.any()
    assert flagged >= 40


def test_a_step_the_kernel_cannot_solve_is_the_numpy_step(monkeypatch):
    """``S`` not positive definite in the kernel's Cholesky: the step is the numpy path's."""
    rng = np.random.default_rng(5)
    system = _system(rng, 3, 2, 1)
    fast, ref = _pair(GatedKalmanFilter, system, rng)
    kernel = fast._kernel

    def refusing(*args):
        kernel(*args)
        args[-1][:] = np.nan  # garbage in the buffer, which the caller must not keep
        return _numba_kalman.NOT_DEFINITE, 0

    fast._kernel = refusing
    for k in range(5):
        y, u = rng.normal(size=2), rng.normal(size=1)
        _same(fast.step(y, u if k else None), ref.step(y, u if k else None))


def test_records_of_the_compiled_step_are_frozen_dataclasses():
    rng = np.random.default_rng(3)
    fast, _ = _pair(KalmanFilter, _system(rng, 3, 2, 0), rng)
    est = fast.step(np.ones(2))
    with pytest.raises(dataclasses.FrozenInstanceError):
        est.x = np.zeros(3)  # type: ignore[misc]
    again = dataclasses.replace(est, x=np.zeros(3))
    assert again.k == est.k and not again.x.any()
    np.testing.assert_array_equal(again.P, est.P)
    assert [f.name for f in dataclasses.fields(est)][:3] == ["k", "x", "P"]
    assert isinstance(est, secest.filters.Estimate) and est.x is est.x  # made once, when first read
    assert repr(est).startswith("Estimate(k=0, x=array(")


def test_a_pickled_compiled_record_is_the_same_estimate():
    """A compiled step's record (fields made when read) pickles as a plain Estimate of the same
    values, every array read-only, as the numpy path's record."""
    import pickle

    rng = np.random.default_rng(8)
    fast, ref = _pair(GatedKalmanFilter, _system(rng, 3, 4, 0), rng, gate=2.0)
    for k in range(6):
        y = _row(rng, 4, k)
        a, b = fast.step(y), ref.step(y)
        back = pickle.loads(pickle.dumps(a))
        assert type(back) is secest.filters.Estimate
        _same(back, b)
        _same(a, b)


def test_the_filter_bench_times_both_engines_on_every_row():
    """``python -m bench.bench_filter_step``'s timing loop on a short stream: one best time per
    row for the decode and the four filter passes, the compiled engine on."""
    from bench.__main__ import attacked_stream, random_system
    from bench.bench_filter_step import LABELS, time_rows

    rng = np.random.default_rng(4)
    system = random_system(rng, n=4, p=5)
    T = 8
    Ys = attacked_stream(rng, system, T + 11, 1)
    best, compiled = time_rows(system, T, Ys, 2)
    assert compiled and best.shape == (len(LABELS), 12)
    assert np.isfinite(best).all() and (best > 0).all()


@pytest.mark.parametrize("method", ["fast", "l0"])
def test_an_infinite_entry_raises_before_the_secure_filter_changes(method):
    """The row's check is made once per step (by the own decoder when it comes first, else by
    the filter): an infinite entry raises InputError naming ``y`` at every step, before and
    after the window is full, and the filter then goes on as one that never saw the row."""
    rng = np.random.default_rng(9)
    system = _system(rng, 3, 5, 0)
    T = 4
    x = rng.normal(size=3)
    Ys = np.empty((16, 5))
    for k in range(16):  # the model's outputs with sensor 0 attacked: exact windows to fuse
        Ys[k] = system.C @ x + 1e-3 * rng.normal(size=5)
        Ys[k, 0] += 3.0
        x = system.A @ x
    options = {"tol": 0.01} if method == "l0" else None
    seen, clean = (SecureKalmanFilter(system, 1e-3, 1e-2, T, method=method,
                                      decoder_options=options) for _ in range(2))
    fused = 0
    for k, y in enumerate(Ys):
        if k in (1, T - 1, 8, 12):
            bad = y.copy()
            bad[k % 4 + 1] = np.inf
            with pytest.raises(secest.InputError, match="y contains infinite entries"):
                seen.step(bad)
        a, b = seen.step(y), clean.step(y)
        _same(a, b)
        fused += method == "l0" and b.decoded and not b.flagged[1:].any() and b.flagged[0]
    assert method == "fast" or fused >= 5  # the l0 filter found sensor 0 (and fused)
