"""KalmanFilter.filter's batch inputs and KalmanFilter.restart, against their definitions.

``filter(Ys, Us)`` is ``reset`` then ``step(Ys[k], Us[k − 1])``: a last row of ``Us`` is accepted
and not used, NaN in ``Ys`` is a missing entry, every other bad input is an InputError naming
the argument. ``restart(x, P)`` continues from ``(x, P)``: the next step predicts from them,
i.e. equals a fresh filter whose prior is the prediction ``(A x + B u, A P Aᵀ + Q)`` worked out
here by hand. A single step's row is checked as strictly as a batch (the fast path for float64
rows included), and the model arrays the filter keeps are read-only.
"""

import numpy as np
import pytest

from secest import InputError, KalmanFilter, LTISystem

A = np.array([[0.9, 0.2, 0.0], [0.0, 0.8, 0.3], [0.1, 0.0, 0.7]])
C = np.array([[1.0, 0.0, 0.5], [0.2, 1.0, 0.0], [0.0, 0.3, 1.0], [1.0, 1.0, 1.0]])
B = np.array([[1.0], [0.5], [-0.2]])
Q = np.diag([0.1, 0.2, 0.05])
R = np.diag([0.5, 0.4, 0.3, 0.6]) + 0.1


def _kf(**kw):
    return KalmanFilter(LTISystem(A, C, B=B), Q=Q, R=R, **kw)


def test_a_last_row_of_us_is_accepted_and_not_used():
    rng = np.random.default_rng(1)
    Ys, Us = rng.normal(size=(5, 4)), rng.normal(size=(5, 1))
    Ys[2, 1] = np.nan  # a missing entry, not an error
    full = _kf().filter(Ys, Us)
    short = _kf().filter(Ys, Us[:-1])
    other_last = Us.copy()
    other_last[-1] = 1e6
    np.testing.assert_array_equal(full.x, short.x)
    np.testing.assert_array_equal(full.x, _kf().filter(Ys, other_last).x)
    stepped = _kf()
    xs = [stepped.step(Ys[k], None if k == 0 else Us[k - 1]).x for k in range(5)]
    np.testing.assert_array_equal(full.x, np.array(xs))
    assert full.missing[2].tolist() == [False, True, False, False]
    # without Us the input is zero, which the input does change
    assert np.abs(_kf().filter(Ys).x[-1] - full.x[-1]).max() > 1e-3


def test_an_empty_batch_and_a_single_row():
    assert _kf().filter(np.zeros((0, 4)), np.zeros((0, 1))).x.shape == (0, 3)
    one = _kf(x0=[1.0, 2.0, 3.0]).filter(np.ones((1, 4)), np.zeros((0, 1)))
    np.testing.assert_array_equal(one.x[0], _kf(x0=[1.0, 2.0, 3.0]).step(np.ones(4)).x)


@pytest.mark.parametrize(("Ys", "Us", "message"), [
    (np.zeros((5, 3)), None,
     "Ys has 3 columns; expected n_sensors=4 (shape (any, 4), got (5, 3))"),
    (np.zeros(5), None, "Ys must be a 2-D array; got shape (5,)"),
    (np.full((5, 4), np.inf), None,
     "Ys contains infinite entries; expected finite values or NaN"),
    (np.zeros((5, 4)), np.zeros((3, 1)),
     "Us has 3 rows; expected N=5 or N-1=4 (row k is u(k), applied between steps k and k+1)"),
    (np.zeros((0, 4)), np.zeros((2, 1)),
     "Us has 2 rows; expected N=0 or N-1=0 (row k is u(k), applied between steps k and k+1)"),
    (np.zeros((5, 4)), np.zeros((5, 2)),
     "Us has 2 columns; expected n_inputs=1 (shape (any, 1), got (5, 2))"),
    (np.zeros((5, 4)), np.zeros(5), "Us must be a 2-D array; got shape (5,)"),
    (np.zeros((5, 4)), np.full((5, 1), np.nan),
     "Us contains 5 non-finite entries; expected finite values"),
])
def test_bad_batch_inputs_name_the_argument(Ys, Us, message):
    with pytest.raises(InputError) as err:
        _kf().filter(Ys, Us)
    assert str(err.value) == message


def test_us_without_an_input_matrix_is_an_input_error():
    kf = KalmanFilter(LTISystem(A, C), Q=Q, R=R)
    with pytest.raises(InputError) as err:
        kf.filter(np.zeros((5, 4)), np.zeros((5, 1)))
    assert str(err.value) == "Us was given but the system has no input matrix B; pass Us=None"


def test_restart_continues_from_the_given_estimate():
    rng = np.random.default_rng(2)
    Ys, Us = rng.normal(size=(4, 4)), rng.normal(size=(4, 1))
    kf = _kf()
    kf.step(Ys[0])
    kf.step(Ys[1], Us[0])
    x = np.array([0.3, -1.0, 2.0])
    L = rng.normal(size=(3, 3))
    P = L @ L.T + 0.1 * np.eye(3)
    P_given = P + 1e-12 * np.triu(np.ones((3, 3)), 1)  # asymmetric within SYMMETRY_RTOL
    x_given = x.copy()
    kf.restart(x_given, P_given)
    x_given[:] = 99.0  # the filter holds its own copy
    np.testing.assert_array_equal(kf.x, x)
    np.testing.assert_array_equal(kf.P, 0.5 * (P_given + P_given.T))  # symmetrised
    np.testing.assert_array_equal(kf.P, kf.P.T)
    assert kf.k == 2  # the step counter is kept
    est = kf.step(Ys[2], Us[1])
    assert est.k == 2
    # by hand: the prediction from (x, P), then a fresh filter's first update from it
    x_pred, P_pred = A @ x + B @ Us[1], A @ P @ A.T + Q
    ref = _kf(x0=x_pred, P0=0.5 * (P_pred + P_pred.T)).step(Ys[2])
    np.testing.assert_allclose(est.x_prior, x_pred, rtol=1e-12)
    np.testing.assert_allclose(est.P_prior, P_pred, rtol=1e-10)
    np.testing.assert_allclose(est.x, ref.x, rtol=1e-10)
    np.testing.assert_allclose(est.P, ref.P, rtol=1e-10)


@pytest.mark.parametrize(("x", "P", "message"), [
    (np.zeros(2), np.eye(3), "x has 2 entries; expected n_states=3 (shape (3), got (2,))"),
    ([np.nan, 0.0, 0.0], np.eye(3), "x contains 1 non-finite entries; expected finite values"),
    (np.ones(3), np.eye(2), "P has 2 rows; expected size=3 (shape (3, 3), got (2, 2))"),
    (np.ones(3), -np.eye(3), "P must be positive semi-definite; got smallest eigenvalue -1"),
])
def test_restart_with_bad_input_names_the_argument(x, P, message):
    kf = _kf()
    with pytest.raises(InputError) as err:
        kf.restart(x, P)
    assert str(err.value) == message
    np.testing.assert_array_equal(kf.x, np.zeros(3))  # nothing changed, not even x
    np.testing.assert_array_equal(kf.P, np.eye(3))


# -- one step's inputs and the filter's fixed arrays ---------------------------------------------
@pytest.mark.parametrize(("y", "message"), [
    (np.array([1.0, np.inf, 1.0, 1.0]),  # a float64 row of the right shape: the fast check
     "y contains infinite entries; expected finite values or NaN"),
    (np.ones(4, dtype=complex),
     "y must be real; got a complex array (dtype complex128): pass its .real if the imaginary "
     "part is rounding noise"),
])
def test_a_bad_measurement_row_is_an_input_error(y, message):
    kf = _kf()
    with pytest.raises(InputError) as err:
        kf.step(y)
    assert str(err.value) == message
    assert kf.k == 0


def test_an_input_without_an_input_matrix_is_an_input_error():
    kf = KalmanFilter(LTISystem(A, C), Q=Q, R=R)
    with pytest.raises(InputError) as err:
        kf.step(np.ones(4), [1.0])
    assert str(err.value) == "u was given but the system has no input matrix B; pass u=None"


def test_a_float32_row_is_filtered_like_the_same_float64_row():
    y = np.array([0.5, -1.25, 2.0, 0.75])  # exact in float32
    a, b = _kf().step(y.astype(np.float32)), _kf().step(y)
    np.testing.assert_array_equal(a.x, b.x)
    assert a.x.dtype == np.float64


def test_the_model_arrays_and_a_plain_filter_s_flags_are_read_only():
    kf = _kf(x0=[1.0, 2.0, 3.0], P0=2.0)
    for name in ("Q", "R", "x0", "P0"):
        arr = getattr(kf, name)
        assert arr.dtype == np.float64, name
        with pytest.raises(ValueError, match="read-only"):
            arr[0] = 0.0
    est = kf.step(np.ones(4))
    assert est.flagged.dtype == bool and not est.flagged.any() and est.flagged.shape == (4,)
    with pytest.raises(ValueError, match="read-only"):
        est.flagged[0] = True
