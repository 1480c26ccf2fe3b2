"""analyze's ``reasons`` and the ``q`` it reports, exactly, on systems whose facts are known by
construction (rank of C and of the observability matrix, eigenvalues on the diagonal, supports
counted by hand), so each reason's text, order and numbers are fixed by the docstring's rules.
"""

import numpy as np
import pytest

from secest import LTISystem
from secest.analysis import analyze

NO_HORIZON = "Theorem 1 does not apply: no horizon is given"
GENERIC_C = np.random.default_rng(0).normal(size=(5, 2))  # every entry non-zero: supports 5


def _rot(theta):
    return np.array([[np.cos(theta), -np.sin(theta)], [np.sin(theta), np.cos(theta)]])


def test_an_unobservable_pair_with_a_rank_one_c():
    # C sees only the first state: observability rank 1 < 2, rank C = 1 < 2, and the second
    # mode has C v = 0 (support 0), so the eigenvector bound is -1 and q falls back to 0
    rep = analyze(LTISystem(np.diag([0.5, 0.7]), np.array([[1.0, 0.0]] * 3)))
    assert rep.reasons == (
        "(A, C) is not observable: rank of the observability matrix is 1 < n=2",
        "C is not full rank (rank 1 < 2)",
        NO_HORIZON,
    )
    assert rep.supports.tolist() == [3, 0]
    assert (rep.upper_bound, rep.max_correctable, rep.q, rep.horizon) == (-1, None, 0, None)
    assert rep.theorem_applies is False


def test_complex_eigenvalues_keep_the_eigenvector_bound_as_the_default_q():
    # a rotation by 0.3 rad: eigenvalues cos 0.3 ± i sin 0.3 (positive real part); generic C
    # over 5 sensors: supports 5, bound floor(4/2) = 2, reported as q although max_correctable
    # is unknown
    rep = analyze(LTISystem(_rot(0.3), GENERIC_C))
    assert rep.reasons == ("A has complex eigenvalues", NO_HORIZON)
    assert (rep.upper_bound, rep.max_correctable, rep.q, rep.horizon) == (2, None, 2, None)
    assert rep.q == analyze(LTISystem(_rot(0.3), GENERIC_C), q=2).q


@pytest.mark.parametrize("q", [None, 0, 1, 2])
def test_a_non_positive_eigenvalue_gives_no_horizon_for_any_q(q):
    rep = analyze(LTISystem(np.diag([-0.5, 0.7]), GENERIC_C), q)
    assert rep.reasons == ("A has non-positive eigenvalues", NO_HORIZON)
    assert rep.q == (2 if q is None else q) and rep.horizon is None
    assert rep.upper_bound == 2 and rep.max_correctable is None


def test_a_q_above_the_supports_is_not_correctable_and_says_why():
    # C = [e1; e2; e1 + e2; e1] with A diagonal: e1 is seen by 3 sensors, e2 by 2
    C = np.array([[1.0, 0.0], [0.0, 1.0], [1.0, 1.0], [1.0, 0.0]])
    rep = analyze(LTISystem(np.diag([0.5, 0.7]), C), q=1)
    assert rep.supports.tolist() == [3, 2] and rep.theorem_applies
    assert rep.reasons == ("q=1 is not correctable: some support is <= 2q=2 (min support 2)",)
    assert (rep.upper_bound, rep.max_correctable, rep.q, rep.horizon) == (0, 0, 1, None)


def test_the_default_q_is_max_correctable_and_its_horizon_by_the_formula():
    # same system, q defaults to max_correctable = floor((2 − 1)/2) = 0; Theorem 1's horizon
    # for supports (2, 2), p = 3, q = 0: m = 2 gives T_S = (0·3 + 2)/(2 − 0) = 1, so T_2 = 2,
    # T = max(n = 2, T_2) = 2
    rep = analyze(LTISystem(np.diag([0.5, 0.7]), np.array([[1.0, 0.0], [0.0, 1.0], [1.0, 1.0]])))
    assert rep.reasons == () and rep.q == 0 and rep.horizon == 2 and rep.max_correctable == 0


@pytest.mark.parametrize(("args", "message"), [
    (([3, 3], 0, 0), "n_sensors must be in [1, inf]; got 0"),
    (([3, 3], "x", 0), "n_sensors must be an integer; got 'x'"),
    (([3, 3], 3, -1), "q must be in [0, inf]; got -1"),
    (([3, 3], 3, 1.5), "q must be an integer; got 1.5"),
    (([], 3, 0), "supports must all exceed 2q=0; got min None"),
    (([2, 3], 3, 1), "supports must all exceed 2q=2; got min 2"),
])
def test_theorem1_horizon_s_bad_arguments_are_named(args, message):
    from secest import InputError
    from secest.analysis import theorem1_horizon

    with pytest.raises(InputError) as err:
        theorem1_horizon(*args)
    assert str(err.value) == message


def test_theorem1_horizon_of_one_sensor_and_one_state():
    # n = 1: no m ≥ 2 term, so T = n = 1 (one sensor is a valid p)
    from secest.analysis import theorem1_horizon

    assert theorem1_horizon([1], 1, 0) == 1


def test_a_zero_eigenvector_bound_is_exact_even_where_theorem_1_does_not_apply():
    # complex eigenvalues (a rotation), and a third sensor that sees nothing: each eigenvector
    # e1 ± i e2 is seen by 2 of the 3 sensors, so floor((2 − 1)/2) = 0 attacked sensors are all
    # any estimator can correct — max_correctable is known (0) although the theorem is void
    C = np.array([[1.0, 0.0], [0.0, 1.0], [0.0, 0.0]])
    rep = analyze(LTISystem(_rot(0.3), C))
    assert rep.supports.tolist() == [2, 2]
    assert (rep.upper_bound, rep.max_correctable, rep.q, rep.horizon) == (0, 0, 0, None)
    assert rep.reasons == ("A has complex eigenvalues", NO_HORIZON)
