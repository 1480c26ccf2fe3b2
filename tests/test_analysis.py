import numpy as np
import pytest
from hypothesis import assume, given
from hypothesis import strategies as st

import secest
from secest import InputError, LTISystem, analyze
from secest.analysis import min_support_over_window, theorem1_horizon

from .helpers import random_system


@pytest.mark.parametrize(("p", "q"), [(1, 0), (2, 0), (3, 1), (4, 1), (5, 2), (8, 3), (9, 4)])
def test_max_correctable_is_ceil_half_minus_one(p, q):
    assert secest.max_correctable(p) == q


def test_worked_horizons_for_full_support():
    # docs/architecture.md: n = 10, p = 5, full supports -> 16 for q = 1 and 46 for q = 2
    s = np.full(10, 5)
    assert theorem1_horizon(s, 5, 1) == 16
    assert theorem1_horizon(s, 5, 2) == 46
    sys = random_system(np.random.default_rng(3))
    assert analyze(sys).horizon == 46 and analyze(sys, q=1).horizon == 16
    assert analyze(sys).max_correctable == 2 and analyze(sys).theorem_applies


def test_horizon_formula_by_hand_for_mixed_supports():
    # supports 2, 3, 5 with p = 5, q = 0: runs m=2: (0+2)/3, (0+3)/5 -> T2 = 1;
    # m=3: (5 + 2)/5 = 1.4 -> T3 = 2; T = max(n=3, 1, 2) = 3
    assert theorem1_horizon([5, 2, 3], 5, 0) == 3
    # q = 1 needs min support 3 > 2: rejected
    with pytest.raises(InputError, match="supports must all exceed 2q=2; got min 2"):
        theorem1_horizon([5, 2, 3], 5, 1)


def test_supports_margins_and_tolerance():
    # eigenvectors e1, e2; C v1 = (1, 0, 1e-12) has numerical support 1, C v2 = (1, 1, 1)
    A = np.diag([0.5, 0.8])
    C = np.array([[1.0, 1.0], [0.0, 1.0], [1e-12, 1.0]])
    rep = analyze(LTISystem(A, C))
    np.testing.assert_array_equal(rep.supports, [1, 3])
    assert rep.margins[0] == 0.0
    assert rep.margins[1] == pytest.approx(1 / np.sqrt(3))
    assert rep.max_correctable == 0 and rep.upper_bound == 0
    assert rep.theorem_applies and rep.q == 0
    assert rep.horizon == theorem1_horizon([1, 3], 3, 0)


def test_repeated_and_complex_eigenvalues_are_flagged():
    rot = np.array([[0.9, -0.2], [0.2, 0.9]])
    rep = analyze(LTISystem(rot, np.eye(2)))
    assert not rep.theorem_applies and rep.horizon is None
    assert "A has complex eigenvalues" in rep.reasons
    rep = analyze(LTISystem(np.diag([0.5, 0.5, 0.7]), np.ones((5, 3)) + np.eye(5, 3)))
    assert "A has repeated eigenvalues" in rep.reasons and rep.max_correctable is None
    rep = analyze(LTISystem(np.diag([-0.5, 0.7]), np.ones((3, 2))))
    assert "A has non-positive eigenvalues" in rep.reasons


def test_unobservable_pair_is_reported():
    rep = analyze(LTISystem(np.diag([0.5, 0.7]), [[1.0, 0.0], [2.0, 0.0], [3.0, 0.0]]))
    assert rep.upper_bound == -1 and rep.max_correctable is None and not rep.theorem_applies
    assert any("not observable" in r for r in rep.reasons)


def test_q_above_eigenvector_bound_gives_no_horizon():
    A = np.diag([0.5, 0.8])
    C = np.array([[1.0, 1.0], [0.0, 1.0], [0.0, 1.0], [1.0, 1.0], [0.0, 1.0]])  # C e1 support 2
    rep = analyze(LTISystem(A, C), q=1)
    assert rep.max_correctable == 0 and rep.horizon is None
    assert any("q=1 is not correctable" in r for r in rep.reasons)


def test_bad_q_and_system_are_rejected():
    sys = LTISystem(np.diag([0.5, 0.8]), np.ones((3, 2)))
    with pytest.raises(InputError, match=r"q must be in \[0, 1\]; got 2"):
        analyze(sys, q=2)
    with pytest.raises(InputError, match="q must be an integer; got 0.5"):
        analyze(sys, q=0.5)
    with pytest.raises(InputError, match="system must be an LTISystem or a python-control "
                                         "StateSpace; got ndarray"):
        analyze(np.eye(2))
    with pytest.raises(InputError, match="p must be in"):
        secest.max_correctable(0)


def test_report_is_frozen_and_serialisable():
    rep = analyze(random_system(np.random.default_rng(0), n=3, p=3))
    with pytest.raises(ValueError, match="read-only"):
        rep.supports[0] = 0
    d = rep.to_dict()
    assert set(d) >= {
        "supports", "margins", "max_correctable", "horizon", "theorem_applies", "reasons"
    }


def _system_with_supports(rng, n, p, zeros_per_mode):
    """Distinct positive real eigenvalues; C v_i has exactly zeros_per_mode[i] zero entries."""
    lam = np.sort(rng.uniform(0.3, 0.95, n))
    V = rng.normal(size=(n, n))
    CV = rng.normal(size=(p, n))
    for i, z in enumerate(zeros_per_mode):
        CV[rng.choice(p, size=z, replace=False), i] = 0.0
    A = V @ np.diag(lam) @ np.linalg.solve(V, np.eye(n))
    C = CV @ np.linalg.solve(V, np.eye(n))  # C V = CV
    return LTISystem(A, C)


@given(seed=st.integers(0, 2**32 - 1), n=st.integers(2, 3), data=st.data())
def test_eigenvector_test_agrees_with_exact_check_of_condition_iii(seed, n, data):
    """Theorem 1: (i) every support > 2q  <=>  (iii) every z has |supp(Φz)| > 2qT,
    at T = horizon."""
    rng = np.random.default_rng(seed)
    p = 3
    zeros = data.draw(st.lists(st.integers(0, 1), min_size=n, max_size=n))
    sys = _system_with_supports(rng, n, p, zeros)
    rep = analyze(sys)
    assume(rep.theorem_applies)  # zeros in one row of C V can make C rank-deficient
    np.testing.assert_array_equal(np.sort(rep.supports), np.sort(p - np.array(zeros)))
    q = 1  # ⌈3/2 − 1⌉
    T = theorem1_horizon(np.maximum(rep.supports, 2 * q + 1), p, q)  # horizon as if (i) held
    condition_i = bool(np.all(rep.supports > 2 * q))
    condition_iii = min_support_over_window(sys, T) > 2 * q * T
    assert condition_i == condition_iii


def test_exact_check_refuses_large_systems():
    sys = random_system(np.random.default_rng(0), n=10, p=5)
    with pytest.raises(InputError, match="row subsets for n=10"):
        min_support_over_window(sys, 46)


def test_sensor_loss_conditioning_finds_the_sensor_that_sees_a_state_alone():
    from secest.analysis import sensor_loss_conditioning

    # state 0 is seen strongly by sensor "a" and weakly (1e-3) by "b"; state 1 by "b" and "c"
    A = np.diag([0.9, 0.8])
    C = np.array([[1.0, 0.0], [1e-3, 1.0], [0.0, 1.0]])
    rep = sensor_loss_conditioning(LTISystem(A, C, sensor_names=["a", "b", "c"]), 10, 1)
    assert rep.worst_sensors == ("a",)
    assert abs(rep.worst_direction[0]) == pytest.approx(1.0, abs=1e-3)
    rows = [[1e-3 * 0.9**k, 0.8**k] for k in range(10)] + [[0.0, 0.8**k] for k in range(10)]
    expected = np.linalg.svd(np.array(rows), compute_uv=False)[-1]  # Φ without sensor "a"
    assert expected < 2e-3
    assert rep.sigma_min == pytest.approx(expected, rel=1e-2)
    assert sensor_loss_conditioning(LTISystem(A, C), 10, 0).sigma_min > rep.sigma_min
    with pytest.raises(InputError, match=r"q must be in \[0, 2\]; got 3"):
        sensor_loss_conditioning(LTISystem(A, C), 10, 3)


def test_supports_of_a_model_at_the_float_limit_without_overflow():
    # supports and margins do not depend on C's scale: C = 1e308 (C V overflowed in the norm,
    # a RuntimeWarning, which the suite turns into an error) gives what C = 1 gives
    big = analyze(LTISystem(np.array([[1e308]]), np.array([[1e308]])))
    one = analyze(LTISystem(np.array([[0.5]]), np.array([[1.0]])))
    assert big.supports.tolist() == one.supports.tolist() == [1]
    assert big.margins.tolist() == one.margins.tolist() == [1.0]


def test_every_analysis_takes_a_python_control_statespace_as_its_ltisystem():
    from secest.analysis import certified_budget, sensor_loss_conditioning, sensor_losses

    sys = random_system(np.random.default_rng(4), n=3, p=5)
    ss = sys.to_statespace()
    assert analyze(ss, q=1).to_dict() == analyze(sys, q=1).to_dict()
    assert certified_budget(ss, 20) == certified_budget(sys, 20) is not None
    assert min_support_over_window(ss, 2) == min_support_over_window(sys, 2)
    a, b = sensor_loss_conditioning(ss, 6, 2), sensor_loss_conditioning(sys, 6, 2)
    assert (a.sigma_min, a.worst_sensors) == (b.sigma_min, b.worst_sensors)
    for (s1, lost1, d1), (s2, lost2, d2) in zip(sensor_losses(ss, 6, 2), sensor_losses(sys, 6, 2),
                                                 strict=True):
        assert (s1, lost1) == (s2, lost2)
        np.testing.assert_array_equal(d1, d2)


def test_sensor_losses_direction_is_a_null_vector_when_fewer_rows_than_states_are_left():
    """One step, 1 of 2 sensors left on 3 states: the rows left see a 2-D subspace of nothing,
    and the reported direction is in it (the SVD must then give all of Vᵀ, not the thin one)."""
    from secest.analysis import sensor_losses

    sys = random_system(np.random.default_rng(5), n=3, p=2)
    for smin, lost, d in sensor_losses(sys, 1, 1):
        keep = [i for i in range(2) if i not in lost]
        assert smin == 0.0 and np.linalg.norm(d) == pytest.approx(1.0)
        np.testing.assert_allclose(sys.C[keep] @ d, 0.0, atol=1e-12)


def _reports_equal(a, b):
    da, db = a.to_dict(), b.to_dict()
    assert da == db


@pytest.mark.parametrize("seed", range(6))
def test_for_q_is_the_analysis_at_that_q(seed):
    """report.for_q(q) gives what analyze(system, q=q) computes afresh, for every q in range:
    full supports, a sensor that sees only some modes (q beyond the eigenvector bound), and
    repeated or complex eigenvalues (the theorem does not apply)."""
    rng = np.random.default_rng(seed)
    systems = [random_system(rng, n=4, p=7)]
    C = rng.normal(size=(6, 4))
    C[:3, 0] = 0.0  # mode 0 seen by three sensors only: the bound is 1
    A = np.diag([0.3, 0.5, 0.7, 0.9])
    systems.append(LTISystem(A, C))
    systems.append(LTISystem(np.diag([0.5, 0.5, 0.8, 0.9]), rng.normal(size=(6, 4))))
    rot = np.array([[0.6, -0.5], [0.5, 0.6]])
    systems.append(LTISystem(np.block([[rot, np.zeros((2, 2))], [np.zeros((2, 2)), A[:2, :2]]]),
                             rng.normal(size=(5, 4))))
    for system in systems:
        p = system.n_sensors
        for q0 in [None, *range(secest.max_correctable(p) + 1)]:
            base = analyze(system, q=q0)
            for q in range(secest.max_correctable(p) + 1):
                _reports_equal(base.for_q(q), analyze(system, q=q))
        with pytest.raises(InputError, match="q must be"):
            base.for_q(secest.max_correctable(p) + 1)
