"""The quadrotor model: numbers from docs/architecture.md, names, limits, measurement helpers."""

import math

import numpy as np
import pytest

import secest
from secest import InputError
from secest.models import STATE_NAMES, Quadrotor, quadrotor
from secest.models.quadrotor import measurement_matrix


@pytest.fixture(scope="module")
def quad():
    return quadrotor()


def test_shapes_and_names(quad):
    assert isinstance(quad, Quadrotor)
    assert quad.A0.shape == (10, 10) and quad.B.shape == (10, 3) and quad.g.shape == (10,)
    assert quad.dt == 0.025
    assert quad.state_names == (
        "p_x", "v_x", "theta_x", "omega_x", "p_y", "v_y", "theta_y", "omega_y", "p_z", "v_z"
    )  # fmt: skip
    assert quad.input_names == ("theta_ref_x", "theta_ref_y", "F")
    assert STATE_NAMES == quad.state_names
    assert secest.models.quadrotor is quadrotor


def test_axis_blocks_are_the_documented_numbers(quad):
    A_blk = np.array(
        [[1, 0.025, 0.0031, 0], [0, 1, 0.2453, 0], [0, 0, 0.7969, 0.0225], [0, 0, -1.7976, 0.9767]]
    )
    B_blk = np.array([0, 0, 0.01, 0.9921])
    for rows, col in ((slice(0, 4), 0), (slice(4, 8), 1)):
        np.testing.assert_array_equal(quad.A0[rows, rows], A_blk)
        np.testing.assert_array_equal(quad.B[rows, col], B_blk)
    dt = 0.025
    np.testing.assert_array_equal(quad.A0[8:, 8:], [[1, dt], [0, 1]])
    np.testing.assert_allclose(quad.B[8:, 2], np.array([dt**2 / 2, dt]) * (-0.91 / 1.3))
    np.testing.assert_allclose(quad.g[8:], np.array([dt**2 / 2, dt]) * 9.81)
    assert not quad.g[:8].any()
    # the axes are decoupled: nothing outside the diagonal blocks
    mask = np.ones((10, 10), bool)
    for s in (slice(0, 4), slice(4, 8), slice(8, 10)):
        mask[s, s] = False
    assert not quad.A0[mask].any()
    assert np.count_nonzero(quad.B) == 2 + 2 + 2


def test_hover_thrust_cancels_gravity_and_limits(quad):
    assert quad.hover_thrust == pytest.approx(1.3 * 9.81 / 0.91)
    assert quad.hover_thrust == pytest.approx(14.01, abs=0.01)
    np.testing.assert_allclose(quad.B @ quad.u_hover + quad.g, 0.0, atol=1e-15)
    np.testing.assert_allclose(quad.u_min, [-math.radians(35), -math.radians(35), 0.0])
    np.testing.assert_allclose(quad.u_max, [math.radians(35), math.radians(35), 18.0])


def test_lqr_weights(quad):
    np.testing.assert_array_equal(np.diag(quad.Q), [20, 1, .01, .01, 20, 1, .01, .01, 20, 1])
    np.testing.assert_array_equal(quad.R, 8 * np.diag([1, 1, 0.1]))


def test_frozen_and_read_only(quad):
    with pytest.raises(AttributeError):
        quad.dt = 0.1  # type: ignore[misc]
    for name in ("A0", "B", "g", "u_min", "u_max", "Q", "R"):
        with pytest.raises(ValueError, match="read-only"):
            getattr(quad, name)[0] = 1.0
    # each call builds a fresh model
    assert quadrotor().A0 is not quad.A0


def test_measure_selects_states_in_order(quad):
    C = quad.measure("p_z", "p_x", "theta_y")
    assert C.shape == (3, 10)
    x = np.arange(10.0)
    np.testing.assert_array_equal(C @ x, [8.0, 0.0, 6.0])


def test_measure_errors(quad):
    with pytest.raises(InputError, match=r"unknown state 'q_x'; expected one of \('p_x'"):
        quad.measure("p_x", "q_x")
    with pytest.raises(InputError, match=r"^measure got repeated state names: \('p_x', 'p_x'\)$"):
        quad.measure("p_x", "p_x")
    with pytest.raises(
        InputError,
        match=r"^measure needs at least one state "
        r"name; expected some of \('p_x'",
    ):
        quad.measure()
    with pytest.raises(InputError, match="unknown state 3"):
        measurement_matrix((3,), STATE_NAMES)  # type: ignore[arg-type]


def test_open_and_closed_loop_systems(quad):
    G = np.zeros((3, 10))
    G[0, 0] = -0.5
    sys = quad.closed_loop(G, "p_x", "p_y")
    assert isinstance(sys, secest.LTISystem)
    np.testing.assert_allclose(sys.A, quad.A0 + quad.B @ G)
    assert sys.sensor_names == ("p_x", "p_y") and sys.state_names == quad.state_names
    assert sys.dt == 0.025 and sys.input_names == quad.input_names
    op = quad.open_loop("p_z")
    np.testing.assert_array_equal(op.A, quad.A0)
    assert op.C.shape == (1, 10)


def test_closed_loop_checks_gain_shape(quad):
    with pytest.raises(InputError, match=r"G has 10 rows; expected n_inputs=3"):
        quad.closed_loop(np.zeros((10, 3)), "p_x")
    with pytest.raises(InputError, match="unknown state 'nope'"):
        quad.closed_loop(np.zeros((3, 10)), "nope")
