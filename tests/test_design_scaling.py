"""Classical design (``secest.design.classic``) on badly scaled plants: an input matrix near
1e-300 or 1e20 gives the right gain and cost, or an InputError — never a leaked warning
(pytest runs with ``filterwarnings = error``) or an internal error."""

import re

import numpy as np
import pytest

from secest import InputError
from secest.design import lqr, quadratic_cost


def _riccati_by_iteration(A, B, Q, R, steps=2000):
    """The DARE's P by value iteration (an algorithm independent of scipy's Schur method)."""
    P = Q.copy()
    for _ in range(steps):
        BtP = B.T @ P
        P = Q + A.T @ P @ A - A.T @ P @ B @ np.linalg.solve(R + BtP @ B, BtP @ A)
    return P


def test_lqr_with_a_vanishing_input_is_the_open_loop_cost():
    # B = 1e-300: control is useless, so P solves the Lyapunov equation P = AᵀPA + Q
    # (P = 1 / (1 - 0.25) for A = 0.5) and G = -(R + BᵀPB)⁻¹ BᵀPA = -1e-300 · 4/3 · 0.5
    res = lqr(np.array([[0.5]]), np.array([[1e-300]]))
    assert res.cost == pytest.approx(4.0 / 3.0, rel=1e-12)
    assert res.G[0, 0] == pytest.approx(-1e-300 * (4.0 / 3.0) * 0.5, rel=1e-12)


UNSTABLE_A = np.array([[1.1, 1.0], [0.0, 0.6]])  # one unstable mode


def test_lqr_with_a_vanishing_input_on_an_unstable_mode_is_an_input_error():
    # an unstable mode with B = 1e-20 needs a P near 1e40 the Schur solver does not reach:
    # a clear error, not a wrong gain
    with pytest.raises(InputError, match=r"no stabilising solution.*max \|B\| = 1e-20"):
        lqr(UNSTABLE_A, np.array([[1e-20], [1e-20]]))


@pytest.mark.parametrize("b", [1e20, 1e150])
def test_lqr_with_a_badly_scaled_input_matches_value_iteration(b):
    A = UNSTABLE_A
    B = np.array([[b], [b]])
    Q, R = np.eye(2), np.eye(1)
    res = lqr(A, B, Q, R)
    P = _riccati_by_iteration(A, B, Q, R)
    np.testing.assert_allclose(res.P, P, rtol=1e-9)
    assert np.abs(np.linalg.eigvals(A + B @ res.G)).max() < 1


def test_quadratic_cost_beyond_the_float_range_is_inf_without_a_warning():
    # A + BG = 0.5 - 1 is stable, but Gᵀ R G = 1e600 overflows: J(G) is beyond the float range
    cost = quadratic_cost(np.array([[0.5]]), np.array([[1e-300]]), G=np.array([[-1e300]]))
    assert cost == np.inf


def test_lqr_of_an_unstabilisable_tiny_input_is_an_input_error():
    with pytest.raises(InputError, match=r"^the DARE for \(A, B, Q, R\) has no stabilising "):
        lqr(np.array([[1.2]]), np.array([[1e-300]]))


@pytest.mark.parametrize("b", [1e20, 1e-20])
def test_the_secure_design_names_the_scale_of_b_not_an_uncontrollable_plant(b):
    """(A0, B) is controllable at every scale; at 1e±20 the rank test of [A0 − λI, B] loses
    A0 (or B) in rounding. The message says so, not "not controllable" as it used to."""
    from secest.design import design_secure_gain

    A = np.diag([0.5, 0.7, 0.9])
    B = b * np.ones((3, 1))
    C = np.random.default_rng(0).normal(size=(5, 3))
    big = re.escape(f"{b:.3g}")
    with pytest.raises(InputError, match=rf"^B is scaled too far from A0 for the eigenstructure "
                                         rf"design \(max \|B\| = {big}: .*; expected an input "
                                         r"matrix scaled nearer 1 \(rescale the inputs\)$"):
        design_secure_gain(A, B, C, n_starts=1, maxiter=5)
