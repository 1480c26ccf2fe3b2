"""lad's polish of x0 (``polish_zero_rows``) against its definition.

The polish refits ``x0`` by least squares on the rows it already fits to ``POLISH_RTOL`` and
keeps the refit only when it does not raise the l1 objective ``‖r − Φx‖₁``. Both directions are
checked on windows built so that the answer is known: a noise-free window whose clean rows
determine the true state (the refit must reach it, far closer than the candidate was), and a
candidate whose near-fitted rows are not consistent, so that the least-squares refit raises the
l1 objective (computed here) and must be refused.
"""

import numpy as np

from secest.decoders.lad import POLISH_RTOL, polish_zero_rows


def _l1(Phi, r, x):
    return float(np.abs(r - Phi @ x).sum())


def _window(seed=3):
    rng = np.random.default_rng(seed)
    Phi = rng.normal(size=(12, 3))
    x_true = rng.normal(size=3)
    r = Phi @ x_true
    r[[1, 5, 8]] += np.array([7.0, -4.0, 9.0])  # three gross errors, nine clean rows
    return Phi, r, x_true


def test_a_candidate_within_the_polish_tolerance_is_refitted_to_the_clean_rows():
    Phi, r, x_true = _window()
    delta = 1e-12 * np.linalg.norm(x_true)
    x0 = x_true + delta * np.array([1.0, -1.0, 0.5])
    assert np.abs(r - Phi @ x0)[[0, 2, 3]].max() <= POLISH_RTOL * np.abs(r).max()  # "fitted"
    x = polish_zero_rows(Phi, r, x0)
    assert np.abs(x - x_true).max() <= 1e-14 * np.linalg.norm(x_true) * 10
    # the refit is the clean rows' exact solution: 100× nearer than the candidate (measured 1400×)
    assert np.abs(x - x_true).max() * 100 <= np.abs(x0 - x_true).max()
    assert _l1(Phi, r, x) <= _l1(Phi, r, x0)


def test_a_refit_that_raises_the_l1_objective_is_refused():
    """x0 fits rows 0..2 exactly (a vertex) and row 3 to 0.5·POLISH_RTOL: the least-squares fit
    of the four rows spreads row 3's residual over them and raises ‖r − Φx‖₁ (checked)."""
    rng = np.random.default_rng(4)
    Phi = rng.normal(size=(10, 3))
    x0 = rng.normal(size=3)
    r = Phi @ x0
    # the refit's step is ε·g with g the least-squares response of rows 0..3 to a unit error on
    # row 3; the gross errors get the signs that make each of them grow along g, so
    # ‖r − Φx‖₁ rises by about ε·Σ|Φ_i g| (checked below)
    g = np.linalg.lstsq(Phi[:4], np.eye(4)[3], rcond=None)[0]
    r[4:] -= np.sign(Phi[4:] @ g) * rng.uniform(5.0, 8.0, size=6)
    r[3] += 0.5 * POLISH_RTOL * np.abs(r).max()
    fitted = np.abs(r - Phi @ x0) <= POLISH_RTOL * np.abs(r).max()
    assert fitted.tolist() == [True] * 4 + [False] * 6
    x_ls = np.linalg.lstsq(Phi[fitted], r[fitted], rcond=None)[0]
    assert _l1(Phi, r, x_ls) > _l1(Phi, r, x0) * (1 + 1e-11)  # worse in l1, beyond rounding
    np.testing.assert_array_equal(polish_zero_rows(Phi, r, x0), x0)


def test_too_few_or_dependent_fitted_rows_leave_x0_unchanged():
    Phi, r, x_true = _window()
    far = x_true + 1e-3  # fits no row to 1e-9
    np.testing.assert_array_equal(polish_zero_rows(Phi, r, far), far)
    Phi2 = Phi.copy()
    Phi2[:, 2] = Phi2[:, 0]  # the columns are dependent: any fitted set has rank 2
    x0 = x_true + 1e-13
    np.testing.assert_array_equal(polish_zero_rows(Phi2, Phi2 @ x0, x0), x0)



def test_exactly_n_fitted_rows_are_enough_to_refit():
    """Nine of twelve rows attacked: the three clean rows determine x0 alone. The candidate's
    offset is given the sign for which it is the worse of the two in l1 (checked), so the
    refit must be taken."""
    rng = np.random.default_rng(5)
    Phi = rng.normal(size=(12, 3))
    x_true = rng.normal(size=3)
    r = Phi @ x_true
    r[3:] += rng.uniform(2.0, 6.0, size=9) * rng.choice([-1.0, 1.0], size=9)
    delta = 1e-12 * np.linalg.norm(x_true) * np.array([1.0, -0.5, 0.25])
    x0 = max((x_true + delta, x_true - delta), key=lambda x: _l1(Phi, r, x))
    assert _l1(Phi, r, x0) > _l1(Phi, r, x_true)
    x = polish_zero_rows(Phi, r, x0)
    assert np.abs(x - x_true).max() <= 1e-13 * np.linalg.norm(x_true)


def test_the_fitted_rows_are_chosen_relative_to_the_data_s_scale():
    """A row off by 1e-7·‖r‖∞ is not fitted at any scale of the data: at 1e-3 an absolute
    threshold of 1e-9 would take it in and bend the refit by about 1e-7 relative."""
    Phi, r, x_true = _window()
    r = r.copy()
    r[10] += 1e-7 * np.abs(r).max()
    x0 = x_true + 1e-12 * np.linalg.norm(x_true)
    for s in (1e-3, 1.0, 1e3):
        x = polish_zero_rows(Phi, s * r, s * x0)
        assert np.abs(x - s * x_true).max() <= 1e-13 * s * np.linalg.norm(x_true), s
