"""analysis.py's exact checks against computations of their own (survivors of mutmut).

- ``min_support_over_window``: for n = 1 the support of Φz is the number of non-zero rows; for
  n = 2 a minimiser is orthogonal to one row, and a row is zero on it exactly when it is parallel
  to that row (a cross product, row-relative), so the minimum is ``rows − max parallel class``.
- ``sensor_losses`` / ``sensor_loss_conditioning``: σ_min of Φ without each sensor set, by SVD of
  the rows kept, written out here.
"""

import itertools
import math

import numpy as np
import pytest

from secest import InputError, LTISystem, analyze
from secest.analysis import min_support_over_window, sensor_loss_conditioning, sensor_losses


def test_one_state_support_is_the_count_of_non_zero_rows():
    sys1 = LTISystem(np.array([[0.5]]), np.array([[1.0], [0.0], [2.0]]))
    for T in (1, 3):
        Phi = sys1.observability(T)
        assert min_support_over_window(sys1, T) == int((Phi[:, 0] != 0).sum()) == 2 * T


def test_unobservable_pair_has_support_zero():
    sys2 = LTISystem(np.diag([0.5, 0.7]), np.array([[1.0, 0.0], [2.0, 0.0]]))
    assert min_support_over_window(sys2, 4) == 0


def _parallel_brute_force(Phi, rtol=1e-8):
    """min over rows j of the rows not parallel to Φ_j (|Φ_i × Φ_j| > rtol |Φ_i| |Φ_j|)."""
    norms = np.linalg.norm(Phi, axis=1)
    a, b = Phi[:, 0], Phi[:, 1]
    cross = np.abs(a[:, None] * b[None, :] - b[:, None] * a[None, :])
    parallel = cross <= rtol * np.outer(norms, norms)
    return int(Phi.shape[0] - parallel.sum(axis=0).max())


def test_two_state_support_counts_tiny_late_rows_relative_to_themselves():
    """A stable mode makes late rows ~1e-10 of the first: they are non-zero, and a test relative
    to the whole of Φ (not to each row) would dismiss them."""
    A = np.diag([0.45, 0.95])
    C = np.array([[1.0, 1.0], [1.0, -2.0], [0.0, 1.0]])
    sys2 = LTISystem(A, C)
    T = 30
    Phi = sys2.observability(T)
    assert np.abs(Phi[-3:, 0]).max() < 1e-9 * np.abs(Phi).max()
    expected = _parallel_brute_force(Phi)
    assert min_support_over_window(sys2, T) == expected == 49


def test_enumeration_limit_names_the_count():
    rng = np.random.default_rng(0)
    sys = LTISystem(np.diag(np.linspace(0.5, 0.9, 4)), rng.normal(size=(5, 4)))
    count = math.comb(5 * 6, 3)  # C(pT, n − 1)
    with pytest.raises(InputError, match=f"horizon=6 gives {count} row subsets for n=4; "
                                         f"expected at most max_subsets=100"):
        min_support_over_window(sys, 6, max_subsets=100)
    assert min_support_over_window(sys, 6, max_subsets=count) > 0  # exactly at the limit: runs
    with pytest.raises(InputError, match=r"horizon must be in \[1, inf\]; got 0"):
        min_support_over_window(sys, 0)


def _sigma_min_without(system, T, lost):
    p, n = system.n_sensors, system.n_states
    keep = [i for i in range(p) if i not in lost]
    rows = [k * p + i for k in range(T) for i in keep]
    M = system.observability(T)[rows]
    return np.linalg.svd(M, compute_uv=False)[-1] if M.shape[0] >= n else 0.0


def test_sensor_losses_lists_every_set_smallest_first():
    A = np.diag([0.9, 0.8, 0.7])
    C = np.array([[1.0, 0.0, 0.0], [1e-3, 1.0, 0.0], [0.0, 1.0, 1.0], [0.2, 0.0, 1.0]])
    sys = LTISystem(A, C)
    T = 6
    out = sensor_losses(sys, T, 2)
    assert [lost for _, lost, _ in out] == sorted(
        itertools.combinations(range(4), 2), key=lambda s: _sigma_min_without(sys, T, s))
    for smin, lost, direction in out:
        assert smin == pytest.approx(_sigma_min_without(sys, T, lost), rel=1e-9, abs=1e-15)
        # the direction is the one seen least: |Φ_kept v| = σ_min
        keep = [i for i in range(4) if i not in lost]
        rows = [k * 4 + i for k in range(T) for i in keep]
        assert np.linalg.norm(sys.observability(T)[rows] @ direction) == pytest.approx(
            smin, rel=1e-6, abs=1e-12)
        assert np.linalg.norm(direction) == pytest.approx(1.0)


def test_losing_too_many_sensors_for_the_states_is_rank_deficient():
    """One sensor left and T = 2: two rows for three states, σ_min is 0."""
    sys = LTISystem(np.diag([0.9, 0.8, 0.7]), np.ones((3, 3)) + np.eye(3))
    out = sensor_losses(sys, 2, 2)
    assert all(smin == 0.0 for smin, _, _ in out)


def test_sensor_loss_report_fields_and_errors():
    A = np.diag([0.9, 0.8])
    C = np.array([[1.0, 0.0], [1e-3, 1.0], [0.0, 1.0]])
    rep = sensor_loss_conditioning(LTISystem(A, C, sensor_names=["a", "b", "c"]), 1, 1)
    assert rep.q == 1 and rep.horizon == 1  # horizon 1 is a valid window
    assert rep.sigma_min == pytest.approx(_sigma_min_without(LTISystem(A, C), 1, (0,)))
    with pytest.raises(ValueError, match="read-only"):
        rep.worst_direction[0] = 0.0
    with pytest.raises(InputError, match="system must be an LTISystem or a python-control "
                                         "StateSpace; got ndarray"):
        sensor_loss_conditioning(A, 4, 1)
    with pytest.raises(InputError, match=r"horizon must be in \[1, inf\]; got 0"):
        sensor_loss_conditioning(LTISystem(A, C), 0, 1)


def test_report_dict_has_the_documented_keys_and_values():
    A = np.diag([0.5, 0.8])
    C = np.array([[1.0, 1.0], [0.0, 1.0], [1.0, 2.0]])
    rep = analyze(LTISystem(A, C))
    d = rep.to_dict()
    assert d == {
        "eigenvalues": [[0.5, 0.0], [0.8, 0.0]],
        "supports": [2, 3],
        "margins": [float(m) for m in rep.margins],
        "max_correctable": 0,
        "upper_bound": 0,
        "q": 0,
        "horizon": rep.horizon,
        "theorem_applies": True,
        "reasons": [],
        "n_sensors": 3,
    }


@pytest.mark.parametrize("s", [1e-3, 1e3])
def test_supports_and_margins_do_not_depend_on_the_scale_of_c(s):
    A = np.diag([0.5, 0.8, 0.9])
    C = np.array([[1.0, 0.5, 0.3], [0.2, 1.0, 0.7], [0.6, 0.4, 1.0], [1e-3, 0.9, 1.0]])
    base, scaled = analyze(LTISystem(A, C)), analyze(LTISystem(A, s * C))
    np.testing.assert_array_equal(scaled.supports, base.supports)
    np.testing.assert_allclose(scaled.margins, base.margins, rtol=1e-9)
    # margins are min_j |(C v)_j| / ‖C v‖₂, here with v = e_i
    expected = np.abs(C).min(axis=0) / np.linalg.norm(C, axis=0)
    assert expected.min() > 1e-4
    np.testing.assert_allclose(base.margins, expected, rtol=1e-9)
    assert base.supports.dtype.kind == "i"
    for name in ("eigenvalues", "supports", "margins"):
        with pytest.raises(ValueError, match="read-only"):
            getattr(base, name)[0] = 0


def test_an_unobservable_mode_has_support_and_margin_zero():
    rep = analyze(LTISystem(np.diag([0.5, 0.7]), np.array([[1.0, 0.0], [2.0, 0.0], [3.0, 0.0]])))
    np.testing.assert_array_equal(rep.supports, [3, 0])
    np.testing.assert_array_equal(rep.margins, [pytest.approx(1 / np.sqrt(14)), 0.0])


def test_eigenvalue_tests_are_relative_to_the_largest_eigenvalue():
    """Eigenvalues near 1e-3 that differ by 1e-9 (1e-6 of their size) are distinct, real and
    positive; by 1e-12 they are repeated."""
    C = np.array([[1.0, 1.0], [1.0, -1.0], [2.0, 1.0]])
    rep = analyze(LTISystem(np.diag([1e-3, 1e-3 + 1e-9]), C))
    assert rep.theorem_applies, rep.reasons
    rep = analyze(LTISystem(np.diag([1e-3, 1e-3 + 1e-12]), C))
    assert "A has repeated eigenvalues" in rep.reasons
    rep = analyze(LTISystem(np.diag([1e-3, 1e-10]), C))
    assert "A has non-positive eigenvalues" not in rep.reasons  # 1e-10 > 1e-8 · 1e-3
    rep = analyze(LTISystem(np.diag([1e-3, 1e-12]), C))
    assert "A has non-positive eigenvalues" in rep.reasons
    rot = 1e-3 * np.array([[1.0, -1e-6], [1e-6, 1.0]])  # imaginary parts 1e-9 = 1e-6 relative
    assert "A has complex eigenvalues" in analyze(LTISystem(rot, C)).reasons


def test_two_repeated_eigenvalues_and_a_rank_deficient_c_are_named():
    rep = analyze(LTISystem(np.diag([0.5, 0.5]), np.array([[1.0, 2.0], [0.5, 1.0], [2.0, 1.0]])))
    assert "A has repeated eigenvalues" in rep.reasons
    rep = analyze(LTISystem(np.diag([0.5, 0.7]), np.array([[1.0, 2.0], [2.0, 4.0], [3.0, 6.0]])))
    assert "C is not full rank (rank 1 < 2)" in rep.reasons


def test_a_mode_seen_below_1e_8_of_c_s_norm_has_support_zero():
    """‖C v‖ = 1e-3 against ‖C‖₂ ≈ 3.7e6: numerically unobservable, whatever its absolute size."""
    C = np.array([[1e6, 1e-3], [2e6, 0.0], [3e6, 0.0]])
    rep = analyze(LTISystem(np.diag([0.5, 0.7]), C))
    np.testing.assert_array_equal(rep.supports, [3, 0])
    rep = analyze(LTISystem(np.diag([0.5, 0.7]), C * np.array([1.0, 1e5])))  # now 1e2: seen
    np.testing.assert_array_equal(rep.supports, [3, 1])
