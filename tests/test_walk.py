"""The walk of one measurement of ``secest run mitm``, counted: no step done twice.

Every function that checks a measurement row, decodes a window, carries a window's ``x0`` to its
end or computes a sensor-loss ``σ_min`` is wrapped by a counter; a short MITM run then shows
each row checked once (where the record is made), each window decoded once per method and loop,
each answer carried to its window's end once, and the design's ``σ_min`` read, not recomputed.
Counts, not times: a second check or a second decode anywhere fails these tests.
"""

from __future__ import annotations

from collections import Counter

import numpy as np
import pytest

import secest
from secest import simulate
from secest.attacks import Attack
from secest.decoders import SecureDecoder, StreamingDecoder, l0_step
from secest.decoders import fast as fast_module
from secest.decoders.base import StepAnswer
from secest.experiments import mitm
from secest.filters import KalmanFilter, SecureKalmanFilter, batch, fusion
from secest.scenarios import load_scenario


def _count(monkeypatch, owner, name, key):
    """Wrap ``owner.name`` so that each call adds ``key(args, result)`` (a key or None) to the
    returned Counter."""
    counts: Counter = Counter()
    real = getattr(owner, name)
    alive = []  # the objects keys name by id(): kept, so that no freed one's id is reused

    def wrapped(*args, **kwargs):
        out = real(*args, **kwargs)
        alive.append(args[:1])
        k = key(args, kwargs, out)
        if k is not None:
            counts[k] += 1
        return out

    monkeypatch.setattr(owner, name, wrapped)
    return counts


@pytest.fixture
def walk(monkeypatch):
    """Counters on every step of the walk; the run itself is left to the test."""
    c = {}
    # every check of a measurement row or record, keyed by who checks and how many rows
    rows = Counter()

    def rows_of(who, arg):
        def key(args, kwargs, out):
            rows[(who, int(np.shape(args[arg])[0]) if np.ndim(args[arg]) == 2 else 1)] += 1
        return key

    _count(monkeypatch, simulate, "_check_finite", rows_of("simulate._check_finite", 1))
    _count(monkeypatch, batch, "_check_batch", rows_of("batch._check_batch", 1))
    _count(monkeypatch, KalmanFilter, "_check_y", rows_of("KalmanFilter._check_y", 1))
    _count(monkeypatch, StreamingDecoder, "update", rows_of("StreamingDecoder.update", 1))
    _count(monkeypatch, Attack, "apply", rows_of("Attack.apply", 1))
    c["rows"] = rows
    # decodes, by (method, decoder: its complete window's prepared method): the front end's
    # solve and the compiled streaming step (which decodes without it; GENERAL hands the
    # window to the front end, counted there)
    c["solve"] = _count(monkeypatch, SecureDecoder, "solve",
                        lambda a, kw, out: (a[0].method, id(a[0].full)))
    from secest.decoders import _numba_stream  # the compiled step's codes (numba installed)

    # an answer carried to its window's end, by decoder: by the front end (_carry_to_end), or
    # inside the compiled step (its StepAnswer's x_end, which the front end then takes)
    c["end"] = _count(monkeypatch, SecureDecoder, "_carry_to_end",
                      lambda a, kw, out: (a[0].method, id(a[0].full)))

    def compiled_key(a, kw, out):
        answered = isinstance(out, StepAnswer)
        if out is None or not answered and out.code == _numba_stream.GENERAL:
            return None
        if answered:  # (the step carried x0 to the window's end; HiGHS's fallback is no StepAnswer)
            c["end"][("fast", id(a[0]._m))] += 1
        return ("fast", id(a[0]._m))

    c["compiled"] = _count(monkeypatch, fast_module.CompiledStep, "__call__", compiled_key)

    def compiled_l0_key(a, kw, out):  # l0's compiled step (the warm start's answers)
        answered = isinstance(out, StepAnswer)
        if out is None or not answered and out.code == l0_step.L0Step.GENERAL:
            return None
        if answered:  # (the step carried x0 to the window's end; HiGHS's fallback is no StepAnswer)
            c["end"][("l0", id(a[0]._m))] += 1
        return ("l0", id(a[0]._m))

    c["compiled_l0"] = _count(monkeypatch, l0_step.L0Step, "__call__", compiled_l0_key)
    # the decoders a run builds (by method) and the rows a filter keeps for its fusion
    c["decoders"] = _count(monkeypatch, SecureDecoder, "__init__",
                           lambda a, kw, out: (a[0].method, id(a[0].full)))
    c["window_rows"] = _count(monkeypatch, fusion.WindowRows, "__init__", lambda a, kw, out: 1)
    # sensor-loss figures the scenario computes itself, by (horizon, q)
    c["sigma"] = _count(monkeypatch, mitm, "sensor_loss_conditioning",
                        lambda a, kw, out: (a[1], a[2]))
    return c


def _decodes(c) -> Counter:
    """Windows decoded per (method, decoder)."""
    return c["solve"] + c["compiled"] + c["compiled_l0"]


def test_mitm_run_does_each_step_of_the_walk_once(walk):
    pytest.importorskip("numba")  # the compiled streaming step is the one counted below
    s = load_scenario("mitm").replace(duration=2.0)
    r = mitm.run_mitm(s, extra=("v_x", "v_y"))  # the flown loop and the LQR loop beside it
    N, T, q = r.info["steps"], r.info["horizon"], r.info["q"]
    windows = N - T + 1
    # each row checked once: the two records (flown loop, LQR loop), where they are made;
    # no estimator, decoder or attack checks them again
    assert walk["rows"] == Counter({("simulate._check_finite", N): 2})
    # decoders: fast on both loops, l0 on the flown one; none inside a KF+SE filter
    built = Counter(method for method, _ in walk["decoders"])
    assert built == Counter({"fast": 2, "l0": 1})
    # every window of each decoder decoded once
    assert _decodes(walk) == Counter({d: windows for d in walk["decoders"]})
    # each answer carried to its window's end once (x_end), by the decoder that made it
    assert walk["end"] == Counter({d: windows for d in walk["decoders"]})
    # the design's own σ_min at (T, q) is read from the design; q = 1 is a new figure
    assert (T, q) not in walk["sigma"] and walk["sigma"] == Counter({(T, 1): 2})
    design = r.info["designs"]
    assert r.info["sensor_loss_sigma_min"]["secure"][str(q)]["sigma_min"] == \
        design["secure"]["sigma_min"]
    # window rows kept only by the filter that fuses (KF+SE on l0); KF+SE (fast), fed l1
    # answers without a bound q, never fuses and keeps none; the paper's row does not fuse
    assert walk["window_rows"] == Counter({1: 1})


def test_the_design_sigma_min_is_what_the_scenario_would_compute():
    # the figure read from the design is the one sensor_loss_conditioning gives for the loop
    s = load_scenario("mitm").replace(duration=2.0)
    r = mitm.run_mitm(s, extra=("v_x", "v_y"), lqr_loop=False)
    T, q, sensors = r.info["horizon"], r.info["q"], r.info["sensors"]
    quad = secest.models.quadrotor()
    for name in ("secure", "lqr"):
        G = np.asarray(r.info["designs"][name]["G"])
        system = secest.LTISystem(quad.A0 + quad.B @ G, quad.measure(*sensors),
                                  sensor_names=tuple(sensors))
        want = secest.analysis.sensor_loss_conditioning(system, T, q)
        got = r.info["sensor_loss_sigma_min"][name][str(q)]
        assert got["sigma_min"] == pytest.approx(want.sigma_min, rel=1e-9, abs=1e-15)
        if want.sigma_min > 1e-6:  # a null direction's sensors are a tie broken by rounding
            assert got["worst_sensors"] == list(want.worst_sensors)


def _input_system():
    rng = np.random.default_rng(3)
    A = np.diag([0.9, 0.8, 0.7])
    return secest.LTISystem(A, rng.normal(size=(5, 3)), B=rng.normal(size=(3, 2))), rng


def test_secure_filter_checks_y_and_u_once_per_step(monkeypatch):
    # the filter checks y(k) and u(k−1); its decoder takes them unchecked (no second check of
    # the row or of u_prev by StreamingDecoder.update)
    system, rng = _input_system()
    skf = SecureKalmanFilter(system, 1e-4, 1e-2, 8, method="fast")
    y_checks = _count(monkeypatch, KalmanFilter, "_check_y", lambda a, kw, out: "y")
    u_checks = _count(monkeypatch, KalmanFilter, "_check_u", lambda a, kw, out: "u")
    public = _count(monkeypatch, StreamingDecoder, "update", lambda a, kw, out: "update")
    inner = _count(monkeypatch, StreamingDecoder, "_update", lambda a, kw, out: "inner")
    steps = 12
    for _ in range(steps):
        skf.step(rng.normal(size=5), rng.normal(size=2))
    assert y_checks == Counter({"y": steps}) and u_checks == Counter({"u": steps})
    assert public == Counter() and inner == Counter({"inner": steps})


def test_secure_filter_batch_checks_the_record_once(monkeypatch):
    system, rng = _input_system()
    skf = SecureKalmanFilter(system, 1e-4, 1e-2, 8, method="fast")
    N = 15
    Ys, Us = rng.normal(size=(N, 5)), rng.normal(size=(N, 2))
    checks = _count(monkeypatch, batch, "_check_batch", lambda a, kw, out: "batch")
    row = _count(monkeypatch, KalmanFilter, "_check_y", lambda a, kw, out: "y")
    public = _count(monkeypatch, StreamingDecoder, "update", lambda a, kw, out: "update")
    trace = skf.filter(Ys, Us)
    assert checks == Counter({"batch": 1}) and row == Counter() and public == Counter()
    # and it is the filter stepped by hand (whose steps check each row)
    monkeypatch.undo()
    by_hand = SecureKalmanFilter(system, 1e-4, 1e-2, 8, method="fast")
    xs = [by_hand.step(Ys[k], None if k == 0 else Us[k - 1]).x for k in range(N)]
    np.testing.assert_array_equal(trace.x, np.array(xs))


def test_the_decoders_inner_update_gives_what_update_gives():
    # one stream through the public update, one through the unchecked entry: the same answers
    # (inputs, missing entries and the compiled step's windows alike)
    system, rng = _input_system()
    for sys_ in (system, secest.LTISystem(system.A, system.C)):
        a, b = StreamingDecoder(sys_, 6), StreamingDecoder(sys_, 6)
        for k in range(20):
            y = rng.normal(size=5)
            if k % 7 == 3:
                y[1] = np.nan
            u = rng.normal(size=2) if sys_.B is not None else None
            ra, rb = a.update(y, u_prev=u), b._update(y, None, u)
            assert (ra is None) == (rb is None)
            if ra is not None:
                np.testing.assert_array_equal(ra.x0, rb.x0)
                np.testing.assert_array_equal(ra.x_end, rb.x_end)
                assert ra.status == rb.status


def test_public_update_still_checks_its_row():
    system, _ = _input_system()
    auto = secest.LTISystem(system.A, system.C)
    for sys_ in (system, auto):
        stream = StreamingDecoder(sys_, 4)
        for _ in range(5):  # past the first window too: the compiled step's path
            stream.update(np.ones(5))
        bad = np.ones(5)
        bad[2] = np.inf
        with pytest.raises(secest.InputError, match=r"^y contains infinite entries"):
            stream.update(bad)
        with pytest.raises(secest.InputError, match=r"n_sensors=5"):
            stream.update(np.ones(4))
    stream = StreamingDecoder(system, 4)
    with pytest.raises(secest.InputError, match=r"u_prev .*n_inputs=2"):
        stream.update(np.ones(5), u_prev=np.ones(3))


def test_decoded_by_keeps_rows_only_for_a_method_that_is_fused(monkeypatch):
    system, rng = _input_system()
    auto = secest.LTISystem(system.A, system.C)
    built = _count(monkeypatch, fusion.WindowRows, "__init__", lambda a, kw, out: 1)
    SecureKalmanFilter(auto, 1e-4, 1e-2, 8, method=None, decoded_by="fast")
    assert built == Counter()
    SecureKalmanFilter(auto, 1e-4, 1e-2, 8, method=None, decoded_by="fast", q=2)  # l1 fused
    SecureKalmanFilter(auto, 1e-4, 1e-2, 8, method=None, decoded_by="l0")
    SecureKalmanFilter(auto, 1e-4, 1e-2, 8, method=None)  # any method
    assert built == Counter({1: 3})
    # fed l1 answers, the filter without rows gives what the one with rows gives
    stream = StreamingDecoder(auto, 8, attack_tol=0.05)
    x = np.ones(3)
    Ys = []
    for k in range(30):
        y = auto.C @ x + 0.01 * rng.normal(size=5)
        y[k % 5] += 3.0
        Ys.append(y)
        x = auto.A @ x
    Ys = np.array(Ys)
    results = [stream.update(y) for y in Ys]
    lean = SecureKalmanFilter(auto, 1e-4, 1e-4, 8, method=None, decoded_by="fast",
                              attack_tol=0.05)
    full = SecureKalmanFilter(auto, 1e-4, 1e-4, 8, method=None, attack_tol=0.05)
    np.testing.assert_array_equal(lean.filter(Ys, decoded=results).x,
                                  full.filter(Ys, decoded=results).x)


def test_decoded_by_is_checked():
    system, _ = _input_system()
    msg = (r"^decoded_by must be one of \[.*'fast'.*'l0'.*\] with method=None, or None; "
           r"got decoded_by={} with method={}$")
    with pytest.raises(secest.InputError, match=msg.format("'l2'", "None")):
        SecureKalmanFilter(system, 1e-4, 1e-2, 8, method=None, decoded_by="l2")
    with pytest.raises(secest.InputError, match=msg.format("'l0'", "'fast'")):
        SecureKalmanFilter(system, 1e-4, 1e-2, 8, method="fast", decoded_by="l0")
