"""``l0``'s choice among several explanations, on windows whose explanations are known by hand.

A one-state system seen by five identical sensors (``A = 1``, ``C = 1``: every row of Φ is 1)
makes every explanation a number that can be worked out on paper: a set ``S`` of rows is an
explanation's clean set when every row of ``S`` is within ``tol`` of the mean of ``S`` and no
other row is; its ``x0`` is that mean (the least-squares fit on ``S``). The windows below are
built so that exactly the explanations named in each test exist, and the expected answers
follow from the module's notes (secest.decoders.l0): the sparsest explanation is reported with
a count of the less sparse ones; explanations whose common clean rows keep rank n form one
group, answered by the least-squares fit on those common rows, determined to
``±2·tol·√rows/σ_min``; under Theorem 1 a user-``tol`` answer is polished towards the fit on the
rows every explanation calls clean.
"""

import numpy as np
import pytest

from secest import DecodeStatus, LTISystem, SecureDecoder
from secest.decoders.l0 import L0_RTOL
from secest.decoders.l0_tree import RANK_RTOL, full_rank

from .test_l0_outside_model import brute_force_explanations


def _identical_sensors(p=5):
    return LTISystem(np.eye(1), np.ones((p, 1)))


def test_the_sparsest_of_two_explanations_is_reported_with_the_count_of_the_other():
    """q = 3 > max_correctable(5) = 2, so no Theorem 1 shortcut: the search is exhaustive. The
    rows are 0 or 5: x0 = 0 leaves 2 + 3 + 2 = 7 rows attacked, x0 = 5 leaves 3 + 2 + 3 = 8, both
    at most 3 per step (and neither at most 2), any other x0 all 15. Their clean rows are
    disjoint, so they are two groups; 0 is the sparsest and the other is counted."""
    Y = np.array([[0, 0, 0, 5, 5], [0, 0, 5, 5, 5], [0, 0, 0, 5, 5]], dtype=float)
    system = _identical_sensors()
    dec = SecureDecoder(system, 3, method="l0", q=3)
    assert dec.full.theorem is None
    found = brute_force_explanations(system.observability(3), Y.ravel(), 3, 5, 3)
    counts = sorted(int((np.abs(Y - x[0]) > 1e-9).sum()) for x in found)
    assert counts == [7, 8]  # the two explanations, by a brute force over clean sets
    assert not brute_force_explanations(system.observability(3), Y.ravel(), 3, 5, 2)
    res = dec.decode(Y)
    tol = L0_RTOL * 5.0
    assert res.status == DecodeStatus.OPTIMAL and res.path == "l0-level3"
    assert res.message == (
        f"unique sparsest explanation: 7 attacked entries, at most 3 per step (residual "
        f"tolerance {tol:.3g}; 1 less sparse explanation(s) also fit)"
    )
    np.testing.assert_allclose(res.x0, [0.0], atol=1e-12)
    np.testing.assert_array_equal(res.attacked, Y != 0)


# tol = 2, q = 2. The common rows C = {0, 0, 0 | −1.5, 0, 1.5} (mean 0, all within 2 of it),
# d = 2.2 (just beyond tol of 0), attacked rows A0, A1, B1 far beyond 25·tol of everything:
# - S1 = C: x0 = 0, d is 2.2 > tol away: a fixed point; attacked {d, A0 | A1, B1}: 4 entries;
# - S2 = C ∪ {d}: x0 = 2.2/7 = 0.314, every row of it within tol (d at 1.886, −1.5 at 1.814);
#   attacked {A0 | A1, B1}: 3 entries, the sparsest.
# No other set is one (rows beyond 2 of the cluster are 50+ away). The leaf search reaches S2
# (its first refit cut, 25·tol, takes the whole cluster), the guess −0.3 reaches S1 (within tol
# of −0.3: C without 1.5 and without d; refitted at their mean −0.3 the set becomes C).
_TOL = 2.0
_D = 2.2
_Y = np.array([[0.0, 0.0, 0.0, _D, 300.0], [-1.5, 0.0, 1.5, -400.0, 500.0]])


def test_two_explanations_in_one_group_are_answered_by_the_fit_on_their_common_rows():
    """With both explanations in hand (S2 from the search, S1 from the guess), their common
    clean rows C (6 rows, rank 1) make them one group of 2 members; the answer is the
    least-squares fit on C, x0 = 0, which leaves no step with more than q = 2 rows beyond
    2·tol = 4 (the attacked ones; −1.5 and 1.5 are within it), determined to
    ±2·tol·√6/σ_min(ones(6)) = 2·tol = 4."""
    dec = SecureDecoder(_identical_sensors(), 2, method="l0", tol=_TOL, exhaustive=True)
    r = _Y.ravel()
    sol = dec.full.solve_guess(r, np.array([-0.3]))
    assert sol.status == DecodeStatus.OPTIMAL and sol.path == "l0-level2"
    assert sol.message == (
        "unique sparsest explanation: 3 attacked entries, at most 2 per step (residual "
        "tolerance 2; 2 explanations agree up to the tolerance: x0 is the least-squares fit on "
        "the 6 rows all of them call clean, determined to ±4 (2·tol·√rows/σ_min))"
    )
    np.testing.assert_allclose(sol.x0, [0.0], atol=1e-12)
    # a method may leave attack None when it is r − Φx0 by construction (decoders.base.Solution)
    attack = r - dec.phi @ sol.x0 if sol.attack is None else sol.attack
    np.testing.assert_allclose(attack, r, atol=1e-12)  # r − Φ·0


def test_one_explanation_alone_is_its_own_fit():
    """Without the guess the search finds S2 only (every leaf it fits is skipped after it):
    x0 is S2's mean and there is no group note."""
    dec = SecureDecoder(_identical_sensors(), 2, method="l0", tol=_TOL, exhaustive=True)
    res = dec.decode(_Y)
    assert res.message == (
        "unique sparsest explanation: 3 attacked entries, at most 2 per step (residual "
        "tolerance 2)"
    )
    np.testing.assert_allclose(res.x0, [_D / 7], rtol=1e-12)


def test_under_theorem_1_a_user_tol_answer_is_polished_to_the_rows_all_explanations_share():
    """tol = 1, q = 2 = max_correctable(5), T = 2 ≥ Theorem 1's horizon (1): the shortcut takes
    the first explanation found. The rows: C = six zeros, d = 1.1, attacked 50 | 60, −70.
    Both S1 = C (x0 = 0) and S2 = C ∪ {d} (x0 = 1.1/7, d within tol at 0.943) are
    explanations; the search meets S2 first. The rows every explanation calls clean are C,
    whose fit is 0: the polish drops d (its deleted residual 0.943·7/6 = 1.1 > tol) and refits
    on C, which makes d attacked (4 entries)."""
    Y = np.array([[0.0, 0.0, 0.0, 1.1, 50.0], [0.0, 0.0, 0.0, 60.0, -70.0]])
    dec = SecureDecoder(_identical_sensors(), 2, method="l0", tol=1.0)
    assert dec.full.theorem == "q=2 <= max_correctable=2, T=2 >= horizon=1"
    res = dec.decode(Y)
    assert res.status == DecodeStatus.OPTIMAL and res.path == "l0-level2"
    np.testing.assert_allclose(res.x0, [0.0], atol=1e-12)
    assert res.message.startswith("sparsest explanation: 4 attacked entries, at most 2 per step")
    np.testing.assert_array_equal(res.attacked, np.abs(Y) > 1.0)
    # the exhaustive search, shown both explanations (S1 by a guess), gives the same x0
    full = SecureDecoder(_identical_sensors(), 2, method="l0", tol=1.0, exhaustive=True).full
    np.testing.assert_allclose(full.solve_guess(Y.ravel(), np.array([-0.2])).x0, [0.0],
                               atol=1e-12)


@pytest.mark.parametrize("scale", [1.0, 2.0**-20, 2.0**30])
def test_a_stack_exactly_at_the_rank_ratio_is_not_full_rank(scale):
    """σ_min / σ_max must exceed RANK_RTOL: a diagonal matrix has its singular values exactly,
    and σ_min = RANK_RTOL·σ_max is not enough (powers of two keep the product exact)."""
    assert not full_rank(np.diag([scale, scale * RANK_RTOL]), 2)
    assert full_rank(np.diag([scale, scale * RANK_RTOL * (1 + 1e-9)]), 2)


def test_the_group_fit_is_refused_where_it_leaves_more_than_q_rows_of_a_step_beyond_2_tol():
    """Two states; sensors (1, ±ε), (1, 0) see x₁ and two sensors (0, 1) see x₂ (ε = 0.1,
    tol = 0.4, q = 2, β = 1 = 2.5·tol). The rows seen by x₁'s sensors are 0, except F = 50 at
    step 1 (attacked for every explanation); x₂'s sensors read β, β | β, −β.
    - e_b: x₂ ≈ β, clean = every row but F and the −β (2 attacked entries): the least-squares
      fit on those rows (computed below), all of them within tol (ε·x₂ ≈ 0.1);
    - e_o: x₂ ≈ −β, clean = x₁'s zero rows and the −β: 4 attacked entries (the guess (0, −1)
      reaches it: within tol of it are exactly those rows).
    Their common clean rows (x₁'s zeros, rank 2 through ±ε) fit x0 = (0, 0), which misfits the
    β rows by β = 2.5·tol > 2·tol: at step 1 it leaves F, β, −β beyond 2·tol, 3 > q, so the
    common fit is refused and the answer is e_b's own fit, with no group note."""
    eps, tol, beta = 0.1, 0.4, 1.0
    C = np.array([[1, eps], [1, -eps], [1, 0], [0, 1], [0, 1]])
    system = LTISystem(np.eye(2), C)
    Y = np.array([[0, 0, 0, beta, beta], [0, 0, 50.0, beta, -beta]])
    r = Y.ravel()
    Phi = system.observability(2)
    clean_b = [0, 1, 2, 3, 4, 5, 6, 8]
    x_b = np.linalg.lstsq(Phi[clean_b], r[clean_b], rcond=None)[0]
    assert np.abs(Phi[clean_b] @ x_b - r[clean_b]).max() <= tol
    np.testing.assert_allclose(x_b, [0.0, 3 * beta / (3 + 4 * eps**2)], atol=1e-12)
    dec = SecureDecoder(system, 2, method="l0", tol=tol, exhaustive=True)
    sol = dec.full.solve_guess(r, np.array([0.0, -1.0]))
    assert sol.message == (
        "unique sparsest explanation: 2 attacked entries, at most 2 per step (residual "
        "tolerance 0.4)"
    )
    np.testing.assert_allclose(sol.x0, x_b, atol=1e-12)
