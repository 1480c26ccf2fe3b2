"""Inputs a new user feeds the filters: they never crash, never warn, never answer NaN silently.

Property tests over ``KalmanFilter``, ``GatedKalmanFilter`` and ``SecureKalmanFilter`` stepped
through all-zero, constant, random and integer streams at scales 1e-300 … 1e300, with missing
(NaN) entries anywhere, whole steps and whole sensors missing. Finite real input must never
raise (nor leak a warning: pytest runs with ``filterwarnings = error``); the estimate stays
finite, and when the secure decoder cannot answer, ``decode_status`` says why. Complex input
is an ``InputError`` naming ``y``. The decoders' own robustness is tested with the decoders.
"""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import secest
from secest import GatedKalmanFilter, InputError, KalmanFilter, SecureKalmanFilter
from secest.decoders.result import SUCCESS_STATUSES, DecodeStatus

# A 2-state, 4-sensor loop with one known input; any 2 sensors observe it (T = 3).
A = np.array([[0.9, 0.1], [0.0, 0.8]])
C = np.array([[1.0, 0.0], [0.0, 1.0], [1.0, 1.0], [1.0, -0.5]])
B = np.array([[0.0], [1.0]])
SYSTEM = secest.LTISystem(A, C, B=B)
N_SENSORS, T = 4, 3
FILTERS = {
    "kf": lambda: KalmanFilter(SYSTEM, Q=1e-4, R=1e-2),
    "gated": lambda: GatedKalmanFilter(SYSTEM, Q=1e-4, R=1e-2, gate=5.0),
    "secure": lambda: SecureKalmanFilter(SYSTEM, Q=1e-4, R=1e-2, horizon=T),
    "secure-lad": lambda: SecureKalmanFilter(SYSTEM, Q=1e-4, R=1e-2, horizon=T, method="lad"),
}
PHI = SYSTEM.observability(T)
#: Filters whose decoder is an exact l1 method: on an observable window its answer must be the
#: certified optimum, at any scale.
EXACT = {"secure", "secure-lad"}


@st.composite
def streams(draw):
    """(Y, U): a stream of N steps, its kind and scale drawn, NaN where a sensor is missing."""
    n_steps = draw(st.integers(1, 7))
    kind = draw(st.sampled_from(["zeros", "constant", "random", "integer"]))
    scale = 10.0 ** draw(st.integers(-300, 300))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    shape = (n_steps, N_SENSORS)
    if kind == "zeros":
        Y = np.zeros(shape)
    elif kind == "constant":
        Y = np.full(shape, draw(st.sampled_from([1.0, -3.5, 0.25])) * scale)
    elif kind == "random":
        Y = rng.normal(size=shape) * scale
    else:  # integer-valued measurements (centimetres): integers, not floats
        Y = rng.integers(-10**6, 10**6, size=shape)
    U = None
    if draw(st.booleans()):
        U = (np.zeros((n_steps, 1)) if kind == "zeros" else rng.normal(size=(n_steps, 1)) * scale)
    missing = draw(st.sampled_from(["none", "entries", "steps", "sensors", "all"]))
    if missing != "none":
        Y = Y.astype(float)
        if missing == "entries":
            Y[rng.random(shape) < 0.3] = np.nan
        elif missing == "steps":
            Y[rng.random(n_steps) < 0.5] = np.nan
        elif missing == "sensors":  # one to three whole sensors silent throughout
            Y[:, rng.choice(N_SENSORS, size=rng.integers(1, 4), replace=False)] = np.nan
        else:
            Y[:] = np.nan
    return Y, U


def _run(name, Y, U):
    filt = FILTERS[name]()
    out = []
    for k in range(len(Y)):
        out.append(filt.step(Y[k], None if U is None or k == 0 else U[k - 1]))
    return out


def _observable(window: np.ndarray) -> bool:
    """Whether the reported entries of a (T, p) window determine x0 (rank of Φ's rows)."""
    rows = ~np.isnan(window).ravel()
    return np.linalg.matrix_rank(PHI[rows]) == SYSTEM.n_states if rows.any() else False


def _check(name, est, Y):
    # honest answer: a finite estimate and covariance; the decoder's status explains a failure
    y = Y[est.k]
    assert np.isfinite(est.x).all() and np.isfinite(est.P).all(), est
    assert np.isfinite(est.innovation).all() and np.isfinite(est.attack_estimate).all()
    np.testing.assert_array_equal(est.missing, np.isnan(y))
    assert not (est.used & est.missing).any()
    assert est.decoded == (name.startswith("secure") and est.k >= T - 1)
    if est.decoded:
        status = DecodeStatus(est.decode_status)
        observable = _observable(Y[est.k - T + 1 : est.k + 1])
        # unobservable exactly when the reported rows of Φ have rank < n (computed here)
        assert (status == DecodeStatus.UNOBSERVABLE) == (not observable), (status, observable)
        if observable and name in EXACT:
            assert status == DecodeStatus.OPTIMAL, status
        if status in SUCCESS_STATUSES:
            assert est.x_secure is not None and np.isfinite(est.x_secure).all()
        else:  # a failed decode corrects nothing: the filter runs on the raw measurement
            assert est.x_secure is None and not est.flagged.any()
            assert not est.attack_estimate.any()
    if np.isnan(y).all():  # nothing reported: the update is the prediction
        np.testing.assert_array_equal(est.x, est.x_prior)


@pytest.mark.parametrize("name", list(FILTERS))
@settings(max_examples=30, deadline=None)
@given(data=streams())
def test_finite_real_streams_never_raise_warn_or_go_non_finite(name, data):
    Y, U = data
    for est in _run(name, Y, U):
        _check(name, est, np.asarray(Y, dtype=float))


@pytest.mark.parametrize("name", list(FILTERS))
def test_integer_stream_is_filtered_like_the_same_floats(name):
    rng = np.random.default_rng(7)
    Y = rng.integers(-500, 500, size=(6, N_SENSORS))
    a, b = _run(name, Y, None), _run(name, Y.astype(float), None)
    for ea, eb in zip(a, b, strict=True):
        np.testing.assert_array_equal(ea.x, eb.x)
        assert ea.decode_status == eb.decode_status


@pytest.mark.parametrize("scale", [1e-300, 1e300])
def test_extreme_scales_give_the_scaled_kalman_estimate(scale):
    # the plain KF is linear in (y, x0 = 0): scaling the data scales the estimate exactly as far
    # as rounding goes (gain and covariance do not depend on the data)
    x = np.array([1.0, -2.0])
    Y = np.array([C @ np.linalg.matrix_power(A, k) @ x for k in range(5)])
    a, b = _run("kf", Y, None), _run("kf", Y * scale, None)
    for ea, eb in zip(a, b, strict=True):
        np.testing.assert_allclose(eb.x, ea.x * scale, rtol=1e-9)


@pytest.mark.parametrize("name", sorted(EXACT))
@pytest.mark.parametrize("scale", [1e-300, 1e-30, 1.0, 1e30, 1e300])
def test_secure_filters_decode_a_scaled_attacked_stream(name, scale):
    # noise-free stream, sensor 2 spoofed by 1e3 x the signal's size: at every scale the decode
    # finds the state and the attack; the flag threshold is absolute (4 sigma of R), so at
    # 1e300 rounding-sized residuals (1e284) are flagged too, and below 1 the attack is not
    x = np.array([1.0, -2.0])
    Y = np.array([C @ np.linalg.matrix_power(A, k) @ x for k in range(4)]) * scale
    Y[:, 2] += 1e3 * scale
    last = _run(name, Y, None)[-1]
    assert last.decode_status == "optimal"
    np.testing.assert_allclose(last.x_secure, np.linalg.matrix_power(A, 3) @ x * scale,
                               rtol=1e-6)
    np.testing.assert_allclose(last.attack_estimate[2], 1e3 * scale, rtol=1e-6)
    if scale == 1.0:
        assert last.flagged.tolist() == [False, False, True, False]
    assert last.flagged[2] == (scale >= 1.0)


@pytest.mark.parametrize("name", list(FILTERS))
@pytest.mark.parametrize(
    "y", [np.ones(N_SENSORS, dtype=complex), [1.0, 2.0, 3.0 + 1e-12j, 4.0]],
)
def test_complex_measurements_are_an_input_error_naming_y(name, y):
    filt = FILTERS[name]()
    with pytest.raises(InputError, match=r"^y must be real; got a complex array \(dtype "
                       r"complex128\): pass its \.real if the imaginary part is rounding noise$"):
        filt.step(y)
    assert filt.k == 0  # nothing was consumed


@pytest.mark.parametrize("name", list(FILTERS))
def test_infinite_and_boolean_measurements_are_input_errors(name):
    filt = FILTERS[name]()
    with pytest.raises(InputError, match=r"^y contains infinite entries; expected finite "
                       r"values or NaN$"):
        filt.step([1.0, np.inf, 0.0, 0.0])
    with pytest.raises(InputError, match=r"^y must be a numeric array; got a boolean array"):
        filt.step([True, False, True, True])
    with pytest.raises(InputError, match=r"^u must be real; got a complex array"):
        filt.step(np.zeros(N_SENSORS), u=[1j])
