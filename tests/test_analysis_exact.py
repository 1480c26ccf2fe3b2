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
    with pytest.raises(InputError, match="system must be an LTISystem; got ndarray"):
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
