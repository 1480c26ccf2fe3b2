"""Tests of secest.attacks: supports, composition, seeding, stealthy attacks in range(Φ)."""

from __future__ import annotations

import numpy as np
import pytest

import secest
from secest.attacks import (
    Attack,
    bias,
    budget_adversary,
    burst,
    combine,
    gaussian_noise,
    no_attack,
    ramp,
    replay,
    sinusoid,
    stealthy,
)


def random_system(seed: int, n: int = 3, p: int = 5) -> secest.LTISystem:
    rng = np.random.default_rng(seed)
    V = rng.normal(size=(n, n))
    A = V @ np.diag(np.linspace(0.6, 0.95, n)) @ np.linalg.solve(V, np.eye(n))
    return secest.LTISystem(A, rng.normal(size=(p, n)))


def test_ramp_values_and_support():
    a = ramp(10, 4, [1, 3], 0.5, start=2, stop=7)
    expect = np.zeros((10, 4))
    expect[2:7, 1] = expect[2:7, 3] = 0.5 * np.arange(1, 6)
    np.testing.assert_array_equal(a.values, expect)
    np.testing.assert_array_equal(a.mask, expect != 0)
    assert a.n_steps == 10 and a.n_sensors == 4 and a.max_per_step == 2
    assert not a.replaced.any()


def test_sinusoid_values_and_support():
    a = sinusoid(20, 3, 0, 2.0, period=8, phase=0.3, start=4)
    k = np.arange(16)
    np.testing.assert_allclose(a.values[4:, 0], 2.0 * np.sin(2 * np.pi * k / 8 + 0.3))
    assert a.mask[4:, 0].all() and not a.mask[:4].any() and not a.mask[:, 1:].any()


def test_bias_values_and_support():
    a = bias(6, 2, 1, -3.0, stop=3)
    np.testing.assert_array_equal(a.values[:, 1], [-3, -3, -3, 0, 0, 0])
    np.testing.assert_array_equal(a.mask[:, 1], [1, 1, 1, 0, 0, 0])


def test_gaussian_noise_draws_count_sensors_per_step_from_the_set():
    a = gaussian_noise(500, 6, [1, 2, 4, 5], 3.0, count=2, rng=7)
    assert np.all(a.mask.sum(axis=1) == 2)
    assert not a.mask[:, [0, 3]].any()
    # every allowed sensor is used, the choice changes over time
    assert np.all(a.mask[:, [1, 2, 4, 5]].mean(axis=0) > 0.35)
    assert len({tuple(r) for r in a.mask}) == 6  # all C(4, 2) pairs occur
    assert np.std(a.values[a.mask]) == pytest.approx(3.0, rel=0.1)
    assert np.all(a.values[~a.mask] == 0)


def test_seeding_is_reproducible():
    a = gaussian_noise(50, 5, range(5), 1.0, rng=3)
    b = gaussian_noise(50, 5, range(5), 1.0, rng=np.random.default_rng(3))
    c = gaussian_noise(50, 5, range(5), 1.0, rng=4)
    np.testing.assert_array_equal(a.values, b.values)
    np.testing.assert_array_equal(a.mask, b.mask)
    assert not np.array_equal(a.values, c.values)
    sys = random_system(0)
    np.testing.assert_array_equal(
        stealthy(sys, 20, 2, rng=5).values, stealthy(sys, 20, 2, rng=5).values
    )
    # the random stream does not depend on the active window
    full = gaussian_noise(30, 5, range(5), 1.0, rng=8)
    late = gaussian_noise(30, 5, range(5), 1.0, rng=8, start=10)
    np.testing.assert_array_equal(full.values[10:], late.values[10:])


def test_composition_sums_values_and_unites_supports():
    r = ramp(30, 5, 0, 1.0)
    n = gaussian_noise(30, 5, [1, 2, 3, 4], 2.0, rng=1)
    s = r + n
    np.testing.assert_array_equal(s.values, r.values + n.values)
    np.testing.assert_array_equal(s.mask, r.mask | n.mask)
    assert s.max_per_step == 2
    c = combine(r, n, bias(30, 5, 0, 1.0))  # overlapping additive attacks sum
    np.testing.assert_array_equal(c.values[:, 0], r.values[:, 0] + 1.0)
    assert combine(r).mask.sum() == 30
    assert no_attack(30, 5).mask.sum() == 0 and (r + no_attack(30, 5)).mask.sum() == 30


def test_apply_adds_and_replay_replaces():
    rng = np.random.default_rng(2)
    clean = rng.normal(size=(12, 3))
    recorded = rng.normal(size=(12, 3))
    rep = replay(recorded, [2], start=4, n_steps=12)
    att = rep + ramp(12, 3, 0, 1.0)
    Y = att.apply(clean)
    np.testing.assert_array_equal(Y[4:, 2], recorded[4:, 2])
    np.testing.assert_array_equal(Y[:4, 2], clean[:4, 2])
    np.testing.assert_array_equal(Y[:, 0], clean[:, 0] + np.arange(1, 13))
    np.testing.assert_array_equal(Y[:, 1], clean[:, 1])
    np.testing.assert_allclose(att.additive(clean), Y - clean)
    np.testing.assert_array_equal(att.apply(clean[5], 5), Y[5])
    assert att.replaced[4:, 2].all() and att.replaced.sum() == 8


def test_stealthy_attack_lies_in_the_range_of_phi_on_the_attacked_rows():
    sys = random_system(3)
    N, q, T = 40, 2, 8
    z = np.array([1.0, -2.0, 0.5])
    a = stealthy(sys, N, q, z=z)
    assert np.all(a.mask.sum(axis=1) == q)
    for k0 in (0, 5, N - T):  # any window: its rows are Φ (A^k0 z)
        E = a.values[k0 : k0 + T].ravel()
        M = a.mask[k0 : k0 + T].ravel()
        target = sys.observability(T) @ (np.linalg.matrix_power(sys.A, k0) @ z)
        np.testing.assert_allclose(E[M], target[M], rtol=1e-12, atol=1e-12)
        assert np.all(E[~M] == 0)
    # chosen sensors are where |C A^k z| is largest
    out = np.array([sys.C @ np.linalg.matrix_power(sys.A, k) @ z for k in range(N)])
    smallest_chosen = np.where(a.mask, np.abs(out), np.inf).min(axis=1)
    largest_left = np.where(a.mask, -np.inf, np.abs(out)).max(axis=1)
    assert np.all(smallest_chosen >= largest_left)


def test_stealthy_attack_above_the_bound_fools_the_decoder():
    """q = 3 of 5 sensors agree with x0 + z: the l1 decoder explains the data by x0 + z."""
    sys = random_system(4)
    T = 8
    x0 = np.array([0.3, 0.1, -0.4])
    z = np.array([2.0, 1.0, -1.0])
    a = stealthy(sys, T, 3, z=z)
    Y = a.apply((sys.observability(T) @ x0).reshape(T, 5))
    res = secest.SecureDecoder(sys, horizon=T).decode(Y)
    np.testing.assert_allclose(res.x0, x0 + z, atol=1e-8)


def test_stealthy_restricted_sensors_and_random_direction():
    sys = random_system(5)
    a = stealthy(sys, 15, 1, sensors=[0, 2], scale=3.0, rng=0)
    assert not a.mask[:, [1, 3, 4]].any() and np.all(a.mask.sum(axis=1) == 1)
    # the random z is a Gaussian direction of norm `scale`
    v = np.random.default_rng(0).normal(size=3)
    b = stealthy(sys, 15, 1, sensors=[0, 2], z=3.0 * v / np.linalg.norm(v))
    np.testing.assert_array_equal(a.values, b.values)
    np.testing.assert_array_equal(a.mask, b.mask)


def test_attack_is_frozen_and_read_only():
    a = ramp(5, 2, 0, 1.0)
    with pytest.raises(ValueError, match="read-only"):
        a.values[0, 0] = 3.0
    with pytest.raises(AttributeError):
        a.mask = None  # type: ignore[misc]


#: every bad input to the attack generators and to Attack itself: (call, message)
BAD_INPUTS = [
    (lambda: ramp(10, 5, 5, 1.0), r"sensors entry must be in \[0, 4\]; got 5"),
    (lambda: bias(10, 5, [1, 1], 1.0), r"sensors has repeated sensors: \[1, 1\]"),
    (lambda: bias(10, 5, [], 1.0), "sensors must name at least one sensor"),
    (lambda: bias(10, 5, "x", 1.0), "sensors must be a sensor index or a sequence"),
    (lambda: ramp(10, 5, 0, 0.0),
     r"^slope must be non-zero; got 0 \(use no_attack for no attack\)$"),
    (lambda: ramp(10, 5, 0, np.nan), "^slope must be a finite number; got nan$"),
    (lambda: bias(10, 5, 0, "a"), "value must be a finite number; got 'a'"),
    (lambda: bias(10, 5, 0, 0), r"^value must be non-zero; got 0 \(use no_attack for no attack\)$"),
    (lambda: sinusoid(10, 5, 0, 1.0, period=0), "period must be a positive finite number"),
    # sizes whose signal leaves the float range (they leaked overflow warnings, or an error
    # about "values", which the caller never passed)
    (lambda: ramp(10, 5, 0, 1e300, start=2),
     r"^slope=1e\+300 is too large; expected \|slope\| · 8 steps <= MAX_ATTACK=1e\+300 \(the "
     r"attack must stay inside the float range\)$"),
    (lambda: bias(10, 5, 0, -1e308), r"^value=-1e\+308 is too large; expected \|value\| <= "),
    (lambda: sinusoid(10, 5, 0, 1e301, 4), r"^amplitude=1e\+301 is too large; expected"),
    (lambda: gaussian_noise(10, 5, [0, 1], 1e308), r"^std=1e\+308 is too large; expected"),
    (lambda: burst(10, 5, 2, 1e308, n_bursts=2), r"^std=1e\+308 is too large; expected"),
    (lambda: ramp(10, 5, 0, 1.0, start=10), r"start must be in \[0, 9\]; got 10"),
    (lambda: ramp(10, 5, 0, 1.0, start=3, stop=3), r"stop must be in \[4, 10\]; got 3"),
    (lambda: no_attack(0, 5), r"n_steps must be in \[1, inf\]; got 0"),
    (lambda: gaussian_noise(10, 5, [0, 1], 1.0, count=3), r"count must be in \[1, 2\]; got 3"),
    (lambda: gaussian_noise(10, 5, [0, 1], -1.0), "std must be a positive finite number"),
    (lambda: gaussian_noise(10, 5, [0, 1], 1.0, rng="seed"), "rng must be a numpy Generator"),
    (lambda: replay(np.ones((10, 3)), 0, n_steps=9), "recorded has 10 rows; expected n_steps=9"),
    (lambda: replay(np.ones((0, 3)), 0), "recorded must have at least one row"),
    (lambda: replay(np.array([[1.0, np.nan]]), 0), "recorded contains 1 non-finite"),
    (lambda: replay(np.ones((10, 3)), 0) + ramp(10, 3, 0, 1.0),
     r"^a replayed \(replaced\) entry overlaps another attack; expected replay on its own sensors"),
    (lambda: combine(ramp(10, 3, 0, 1.0), ramp(10, 4, 0, 1.0)),
     r"attacks\[1\] has shape \(10, 4\); expected"),
    (lambda: combine(), "combine needs at least one Attack"),
    (lambda: combine(3), r"attacks\[0\] must be an Attack; got int"),
    (lambda: Attack(np.ones((2, 2)), np.zeros((2, 2), dtype=bool)),
     "values is non-zero outside mask"),
    (lambda: Attack(np.zeros((2, 2)), np.zeros((2, 3), dtype=bool)),
     r"mask has shape \(2, 3\); expected values' shape"),
    (lambda: Attack(np.zeros((2, 2)), np.zeros((2, 2), dtype=bool), np.ones((2, 2), dtype=bool)),
     "replaced has entries outside mask"),
    (lambda: Attack(np.zeros((2, 2)), np.zeros((2, 2), dtype=bool), np.ones((1, 2), dtype=bool)),
     r"replaced has shape \(1, 2\)"),
    (lambda: ramp(10, 3, 0, 1.0).apply(np.zeros((9, 3))), r"Y has 9 rows; expected n_steps=10"),
    (lambda: ramp(10, 3, 0, 1.0).apply(np.zeros(3), 10), r"k must be in \[0, 9\]; got 10"),
    (lambda: stealthy(np.eye(3), 10, 1),
     "^system must be an LTISystem or a python-control StateSpace; got ndarray$"),
    (lambda: stealthy(random_system(6), 10, 0), r"q must be in \[1, 5\]; got 0"),
    (lambda: stealthy(random_system(6), 10, 1, z=np.zeros(3)),
     "^z must be non-zero; got the zero vector$"),
    (lambda: stealthy(random_system(6), 10, 1, z=np.ones(2)),
     r"z has 2 entries; expected n_states=3"),
    (lambda: stealthy(random_system(6), 10, 1, scale=0.0),
     "scale must be a positive finite number"),
]


# ids in plain ASCII, without the patterns' backslashes: mutmut runs tests by node id
# in-process, where an id pytest escaped (a backslash, a non-ASCII '·') is not found
@pytest.mark.parametrize(("call", "message"), BAD_INPUTS,
                         ids=[m.replace("\\", "").encode("ascii", "ignore").decode()
                              for _, m in BAD_INPUTS])
def test_bad_inputs_raise_clear_errors(call, message):
    with pytest.raises(secest.InputError, match=message):
        call()


def test_an_attack_adds_only_to_an_attack():
    with pytest.raises(TypeError):
        ramp(10, 3, 0, 1.0) + 1


def test_attack_copies_the_callers_values():
    # Attack is frozen: it must freeze its own copy, leaving the caller's array writeable
    values = np.zeros((3, 2))
    values[0, 0] = 1.0
    a = Attack(values, values != 0)
    assert values.flags.writeable
    values[1, 1] = 5.0
    assert a.values[1, 1] == 0.0 and not a.values.flags.writeable


# -- window budgets ----------------------------------------------------------------------------
def test_burst_by_budget_has_exactly_the_budget_in_bursts():
    from secest.attacks import burst

    a = burst(46, 5, 4, 3.0, budget=92, rng=1)
    per_step = a.mask.sum(axis=1)
    assert a.mask.sum() == 92 and sorted(set(per_step)) == [0, 4]
    assert (per_step == 4).sum() == 23
    assert np.all((a.values != 0) == a.mask)
    b = burst(10, 5, 4, 1.0, budget=10, rng=2)  # 4 + 4 + 2
    assert sorted(b.mask.sum(axis=1)[b.mask.any(axis=1)]) == [2, 4, 4]
    # same seed, same attack; composable
    np.testing.assert_array_equal(burst(46, 5, 4, 3.0, budget=92, rng=1).values, a.values)
    c = a + bias(46, 5, 0, 1.0)
    assert c.mask[:, 0].all()


def test_burst_at_given_steps_and_on_given_sensors():
    from secest.attacks import burst

    a = burst(8, 5, 2, 1.0, steps=[1, 6], sensors=[0, 3, 4], rng=0)
    np.testing.assert_array_equal(np.flatnonzero(a.mask.any(axis=1)), [1, 6])
    assert not a.mask[:, [1, 2]].any() and a.max_per_step == 2
    with pytest.raises(secest.InputError, match="exactly one of n_bursts, steps, budget; got"):
        burst(8, 5, 2, 1.0, steps=[1], n_bursts=2)
    with pytest.raises(secest.InputError, match=r"needs 5 steps; expected at most n_steps=4"):
        burst(4, 5, 2, 1.0, budget=10)
    with pytest.raises(secest.InputError, match=r"size must be in \[1, 3\]; got 4"):
        burst(4, 5, 4, 1.0, n_bursts=1, sensors=[0, 1, 2])
    with pytest.raises(secest.InputError, match=r"steps has repeated steps"):
        burst(4, 5, 1, 1.0, steps=[1, 1])


def test_budget_adversary_takes_the_largest_entries_of_phi_z():
    """Independent derivation: the ``budget`` largest |Φz| entries, by brute sort over a loop."""
    from secest.attacks import budget_adversary

    sysm = random_system(3, n=3, p=5)
    z = np.array([1.0, -2.0, 0.5])
    Phi = sysm.observability(12)
    a = budget_adversary(sysm, 12, 20, z=z)
    pz = (Phi @ z).reshape(12, 5)
    top = sorted(((abs(pz[k, i]), k, i) for k in range(12) for i in range(5)), reverse=True)[:20]
    expect = np.zeros((12, 5), dtype=bool)
    for _, k, i in top:
        expect[k, i] = True
    np.testing.assert_array_equal(a.mask, expect)
    np.testing.assert_allclose(a.values[a.mask], pz[a.mask])
    # the attacked entries agree with x0 + z: Y + e = Φ(x0 + z) there
    x0 = np.ones(3)
    Ya = a.apply((Phi @ x0).reshape(12, 5))
    np.testing.assert_allclose(Ya[a.mask], (Phi @ (x0 + z)).reshape(12, 5)[a.mask])


def test_budget_adversary_with_q_per_step_is_the_stealthy_attack():
    from secest.attacks import budget_adversary

    sysm = random_system(4, n=3, p=5)
    z = np.array([0.3, 1.0, -1.0])
    a = budget_adversary(sysm, 9, 2 * 9, max_per_step=2, z=z)
    b = stealthy(sysm, 9, 2, z=z)
    np.testing.assert_array_equal(a.mask, b.mask)
    np.testing.assert_allclose(a.values, b.values)
    with pytest.raises(secest.InputError, match=r"budget=19 exceeds n_steps \* max_per_step = 18"):
        budget_adversary(sysm, 9, 19, max_per_step=2, z=z)


@pytest.mark.parametrize(
    ("make", "message"),
    [
        (lambda: ramp(10, 5, 0, True), r"^slope must be a finite number; got True$"),
        (lambda: bias(10, 5, 0, np.complex128(2.0)),
         r"^value must be a finite number; got np\.complex128\(2\+0j\)$"),
        (lambda: sinusoid(10, 5, 0, 1j, 4.0), r"^amplitude must be a finite number; got 1j$"),
        (lambda: sinusoid(10, 5, 0, 1.0, 4.0, phase=np.bool_(True)),
         r"^phase must be a finite number; got np\.True_$"),
    ],
)
def test_attack_sizes_refuse_booleans_and_complex_numbers(make, message):
    # a boolean slope was a silent ramp of 1, a complex value a ComplexWarning cast to real
    with pytest.raises(secest.InputError, match=message):
        make()


def test_stealthy_is_the_budget_adversary_at_q_per_step():
    # independent check: per step, the q entries of C A^k z of largest magnitude
    rng = np.random.default_rng(3)
    A = np.diag([0.9, 1.05, -0.8])
    C = rng.normal(size=(5, 3))
    system = secest.LTISystem(A, C)
    z = np.array([1.0, -0.5, 0.25])
    a = stealthy(system, 12, 2, z=z)
    x = z.copy()
    for k in range(12):
        out = C @ x
        top = set(np.argsort(-np.abs(out))[:2].tolist())
        assert set(np.flatnonzero(a.mask[k]).tolist()) == top
        np.testing.assert_allclose(a.values[k, sorted(top)], out[sorted(top)], rtol=1e-12)
        x = A @ x
    b = budget_adversary(system, 12, 24, max_per_step=2, z=z)
    np.testing.assert_array_equal(a.mask, b.mask)
    np.testing.assert_array_equal(a.values, b.values)


def test_an_offset_whose_outputs_overflow_is_an_input_error_without_a_warning():
    system = secest.LTISystem(np.diag([0.5, 0.6]), 1e30 * np.ones((3, 2)))
    with pytest.raises(secest.InputError, match=r"^Φ z overflows float64 \(max \|z\| = 1e\+300\)"):
        stealthy(system, 4, 1, z=[1e300, 1e300])
    with pytest.raises(secest.InputError, match=r"^Φ z overflows float64"):
        budget_adversary(system, 4, 2, scale=1e300, rng=0)


def test_adversaries_take_a_python_control_statespace():
    control = pytest.importorskip("control")
    sys = random_system(6)
    ss = control.ss(sys.A, np.zeros((sys.n_states, 1)), sys.C, 0, dt=1.0)
    z = np.linspace(1.0, 2.0, sys.n_states)
    np.testing.assert_array_equal(stealthy(ss, 12, 2, z=z).values, stealthy(sys, 12, 2, z=z).values)
    np.testing.assert_array_equal(budget_adversary(ss, 12, 5, z=z).mask,
                                  budget_adversary(sys, 12, 5, z=z).mask)



def test_stealthy_and_budget_adversary_on_the_callers_phi_give_the_same_attack():
    sys = random_system(3)
    N = 9
    Phi = sys.observability(N)
    for make in (lambda **kw: stealthy(sys, N, 2, rng=4, **kw),
                 lambda **kw: budget_adversary(sys, N, 11, max_per_step=3, rng=4, **kw)):
        a, b = make(), make(Phi=Phi)
        np.testing.assert_array_equal(a.values, b.values)
        np.testing.assert_array_equal(a.mask, b.mask)
        assert a.mask.any()
    # a Φ whose rows disagree tells another story: the caller's is the one used
    assert not np.array_equal(stealthy(sys, N, 2, rng=4, Phi=2 * Phi).values,
                              stealthy(sys, N, 2, rng=4).values)
    p = sys.n_sensors
    with pytest.raises(secest.InputError, match=rf"^Phi has {(N - 1) * p} rows; expected "
                       rf"n_steps\*n_sensors={N * p} \(shape \({N * p}, 3\), got "
                       rf"\({(N - 1) * p}, 3\)\)$"):
        stealthy(sys, N, 2, rng=4, Phi=sys.observability(N - 1))
    with pytest.raises(secest.InputError, match="^Phi contains 1 non-finite entries"):
        bad = Phi.copy()
        bad[0, 0] = np.nan
        budget_adversary(sys, N, 5, rng=4, Phi=bad)
