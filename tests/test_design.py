"""design: LQR, pole placement and the secure gain design on the quadrotor and random systems."""

import itertools

import numpy as np
import pytest
import scipy.linalg as sla
from hypothesis import example, given
from hypothesis import strategies as st
from scipy.optimize._numdiff import approx_derivative

import secest
from secest import InputError, SecestWarning
from secest import design as dsg
from secest.design import (
    LQRResult,
    PlacementResult,
    SecureDesign,
    _conditioning,
    classic,
    design_secure_gain,
    eigenstructure,
    lqr,
    place,
    quadratic_cost,
    reference_poles,
    sensor_loss,
)
from secest.models import quadrotor

POSITIONS = ("p_x", "p_y", "p_z")
FIVE = POSITIONS + ("theta_x", "theta_y")
EIGHT = FIVE + ("v_x", "v_y", "v_z")


@pytest.fixture(scope="module")
def quad():
    return quadrotor()


def _design(quad, *sensors, **options):
    return design_secure_gain(quad.open_loop(*sensors), Q=quad.Q, R=quad.R, **options)


@pytest.fixture(scope="module")
def quad_lqr(quad):
    return lqr(quad.A0, quad.B, quad.Q, quad.R)


@pytest.fixture(scope="module")
def designs(quad):
    """Margin designs for 3, 5 and 8 measurements (seed 0; defaults for 5, one start else)."""
    return {
        3: _design(quad, *POSITIONS, n_starts=1, objective="margin"),
        5: _design(quad, *FIVE, objective="margin"),
        8: _design(quad, *EIGHT, n_starts=1, objective="margin"),
    }


def _random_system(seed, n=4, m=2):
    rng = np.random.default_rng(seed)
    A = rng.normal(size=(n, n)) / np.sqrt(n)
    B = rng.normal(size=(n, m))
    return A, B


# ------------------------------------------------------------------------------------------ LQR
def test_lqr_quadrotor_is_stabilising_and_solves_the_dare(quad, quad_lqr):
    res = quad_lqr
    assert isinstance(res, LQRResult)
    assert res.G.shape == (3, 10)
    assert np.abs(res.poles).max() < 1
    A, B, Q, R, P = quad.A0, quad.B, quad.Q, quad.R, res.P
    # independent DARE residual with the textbook K
    K = np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A)
    residual = A.T @ P @ A - P - A.T @ P @ B @ K + Q
    np.testing.assert_allclose(residual, 0, atol=1e-8 * np.abs(P).max())
    np.testing.assert_allclose(res.G, -K, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(res.A_closed, A + B @ res.G)
    assert res.dare_residual < dsg.DARE_RTOL
    assert res.cost == pytest.approx(np.trace(P))
    assert res.gain_norm == pytest.approx(np.linalg.norm(res.G, 2))
    with pytest.raises(ValueError, match="read-only"):
        res.G[0, 0] = 0.0


def test_lqr_matches_scipy_dare_on_random_systems():
    for seed in range(5):
        A, B = _random_system(seed)
        res = lqr(A, B)
        P = sla.solve_discrete_are(A, B, np.eye(4), np.eye(2))
        np.testing.assert_allclose(res.P, P, rtol=1e-9, atol=1e-9)
        assert np.abs(np.linalg.eigvals(A + B @ res.G)).max() < 1


def test_lqr_is_not_secure_on_the_quadrotor(quad, quad_lqr):
    rep = secest.analyze(quad.closed_loop(quad_lqr.G, *FIVE))
    assert rep.max_correctable == 0
    assert not rep.theorem_applies
    assert "A has complex eigenvalues" in rep.reasons
    assert rep.supports.min() == 1
    # repeated poles too: the x and y axes are identical
    lam = quad_lqr.poles
    gaps = np.abs(lam[:, None] - lam[None, :]) + np.eye(10)
    assert gaps.min() < 1e-8


def test_lqr_errors():
    A, B = _random_system(0)
    with pytest.raises(InputError, match=r"A must be a non-empty square matrix; got shape \(4, 3"):
        lqr(A[:, :3], B)
    with pytest.raises(InputError, match=r"B has 3 rows; expected n_states=4"):
        lqr(A, B[:3])
    with pytest.raises(InputError, match="B must have at least one column"):
        lqr(A, np.zeros((4, 0)))
    with pytest.raises(InputError, match=r"Q has 3 rows; expected n_states=4"):
        lqr(A, B, Q=np.eye(3))
    with pytest.raises(InputError, match=r"^Q must be symmetric; got max \|Q - Q\.T\| = 1$"):
        lqr(A, B, Q=np.triu(np.ones((4, 4))))
    with pytest.raises(
        InputError,
        match="^Q must be positive semi-definite; "
        "got smallest eigenvalue -1$",
    ):
        lqr(A, B, Q=-np.eye(4))
    with pytest.raises(InputError, match="R must be positive definite; got smallest eigenvalue 0"):
        lqr(A, B, R=np.diag([1.0, 0.0]))
    with pytest.raises(InputError, match="A contains 4 non-finite entries"):
        lqr(np.where(np.eye(4) > 0, np.nan, A), B)
    # an unstable mode that no input reaches: no stabilising solution
    A_bad = np.diag([2.0, 0.5])
    B_bad = np.array([[0.0], [1.0]])
    with pytest.raises(
        InputError,
        match=r"^the DARE for \(A, B, Q, R\) has no stabilising solution; expected \(A, B\) "
        r"stabilisable and no unobservable mode of \(A, Q\) on the unit circle",
    ):
        lqr(A_bad, B_bad)


def test_lqr_warns_on_large_dare_residual(monkeypatch):
    A, B = _random_system(1)
    monkeypatch.setattr(classic, "DARE_RTOL", 0.0)
    with pytest.warns(SecestWarning, match="DARE residual .* exceeds DARE_RTOL=0"):
        lqr(A, B)


# --------------------------------------------------------------------------------------- cost
def test_quadratic_cost_of_lqr_is_trace_p_and_lqr_is_optimal(quad, quad_lqr):
    J = quadratic_cost(quad.A0, quad.B, quad_lqr.G, quad.Q, quad.R)
    assert J == pytest.approx(quad_lqr.cost, rel=1e-8)
    rng = np.random.default_rng(3)
    for _ in range(3):
        G = quad_lqr.G + 0.05 * rng.normal(size=quad_lqr.G.shape)
        assert quadratic_cost(quad.A0, quad.B, G, quad.Q, quad.R) >= quad_lqr.cost


def test_quadratic_cost_equals_the_series():
    A, B = _random_system(2)
    G = lqr(A, B).G + 0.01
    A_cl = A + B @ G
    S = np.eye(4) + G.T @ G
    X, Ak = np.zeros((4, 4)), np.eye(4)
    for _ in range(2000):  # Σ (Aᵏ)ᵀ S Aᵏ
        X += Ak.T @ S @ Ak
        Ak = A_cl @ Ak
    assert quadratic_cost(A, B, G) == pytest.approx(np.trace(X), rel=1e-9)


def test_quadratic_cost_unstable_is_inf_and_shape_errors():
    A = np.diag([1.5, 0.5])
    B = np.eye(2)
    assert quadratic_cost(A, B, np.zeros((2, 2))) == np.inf
    with pytest.raises(InputError, match=r"G has 3 rows; expected n_inputs=2"):
        quadratic_cost(A, B, np.zeros((3, 2)))


# -------------------------------------------------------------------------------------- place
@given(seed=st.integers(0, 2**32 - 1))
@example(seed=415443)  # scipy's default stop left these poles 2e-6 off
def test_place_puts_the_poles_where_asked(seed):
    A, B = _random_system(seed, n=5, m=2)
    rng = np.random.default_rng(seed)
    poles = np.sort(rng.uniform(0.1, 0.9, size=5))
    for i in range(1, poles.size):  # apart by 0.02 at least (cumulative: a vectorised maximum
        poles[i] = max(poles[i], poles[i - 1] + 0.02)  # compared with the unraised neighbour)
    res = place(A, B, poles)
    assert isinstance(res, PlacementResult)
    got = np.sort(np.linalg.eigvals(A + B @ res.G).real)
    np.testing.assert_allclose(got, np.sort(poles), atol=1e-6)
    np.testing.assert_allclose(res.poles.real, np.sort(poles), atol=1e-6)
    assert res.pole_error < 1e-6


def test_place_complex_pair_and_sign_convention():
    A, B = _random_system(4)
    poles = [0.5 + 0.2j, 0.5 - 0.2j, 0.3, 0.1]
    res = place(A, B, poles)
    np.testing.assert_allclose(np.sort_complex(np.linalg.eigvals(A + B @ res.G)),
                               np.sort_complex(poles), atol=1e-8)
    np.testing.assert_allclose(res.A_closed, A + B @ res.G)


def test_place_errors(monkeypatch):
    A, B = _random_system(5)
    with pytest.raises(InputError, match=r"poles has shape \(3,\); expected \(4,\)"):
        place(A, B, [0.1, 0.2, 0.3])
    with pytest.raises(InputError, match="poles must be a numeric array"):
        place(A, B, ["a", "b", "c", "d"])
    with pytest.raises(InputError, match="poles contains non-finite entries"):
        place(A, B, [0.1, 0.2, 0.3, np.inf])
    with pytest.raises(
        InputError,
        match="^poles must come in complex-conjugate "
        "pairs; got an unpaired complex pole$",
    ):
        place(A, B, [0.1 + 0.1j, 0.2, 0.3, 0.4])
    with pytest.raises(InputError, match="method must be 'YT' or 'KNV0'; got 'LQR'"):
        place(A, B, [0.1, 0.2, 0.3, 0.4], method="LQR")
    with pytest.raises(InputError, match="place_poles cannot place these poles"):
        place(A, B, [0.5, 0.5, 0.5, 0.1])  # multiplicity 3 > rank(B) = 2

    class Bad:
        gain_matrix = np.zeros((2, 4))

    monkeypatch.setattr(classic.ssig, "place_poles", lambda *a, **k: Bad())
    with pytest.warns(SecestWarning, match="placed poles differ from the requested ones"):
        place(A, B, [0.1, 0.2, 0.3, 0.4])


def test_place_alone_is_worse_than_the_secure_design(quad, designs):
    d = designs[5]
    res = place(quad.A0, quad.B, d.reference_poles)
    rep = secest.analyze(quad.closed_loop(res.G, *FIVE))
    # robust placement mixes the axes only weakly, at a higher cost
    assert rep.margins.min() < 0.5 * d.margin
    assert quadratic_cost(quad.A0, quad.B, res.G, quad.Q, quad.R) / d.lqr.cost > d.cost_ratio


# ---------------------------------------------------------------------------- reference poles
def test_reference_poles_distinct_and_close():
    ref = reference_poles([0.9, 0.9, 0.9 + 0.1j, 0.9 - 0.1j, 0.5], gap=0.01)
    assert np.all(np.diff(ref) >= 0.01 - 1e-12)
    assert ref[0] == pytest.approx(0.5)
    # the cluster at |λ| = 0.9 (three) and 0.906 keeps its mean
    assert ref[1:].mean() == pytest.approx((0.9 * 2 + 2 * np.hypot(0.9, 0.1)) / 4)
    top = reference_poles([0.999, 0.999], gap=0.01, max_pole=0.98)
    np.testing.assert_allclose(top, [0.97, 0.98])
    low = reference_poles([0.0, 0.0], gap=0.01, min_pole=0.05)
    np.testing.assert_allclose(low, [0.05, 0.06])


def test_reference_poles_errors():
    with pytest.raises(InputError, match="poles must have at least one entry"):
        reference_poles([])
    with pytest.raises(InputError, match="poles must be a numeric array; got list"):
        reference_poles(["a"])
    with pytest.raises(InputError, match="poles contains 1 non-finite entries"):
        reference_poles([0.5, np.nan])
    with pytest.raises(InputError, match="expected 0 < min_pole < max_pole < 1"):
        reference_poles([0.5], max_pole=1.2)
    with pytest.raises(InputError, match="gap must be a positive finite number"):
        reference_poles([0.5], gap=0)


# ------------------------------------------------------------------------------- secure design
def test_secure_design_five_measurements_reaches_q2(designs, quad):
    d = designs[5]
    assert isinstance(d, SecureDesign)
    assert d.success, d.message
    assert d.max_correctable == 2 == secest.max_correctable(5)
    assert d.horizon == 46
    assert d.report.theorem_applies and (d.report.supports == 5).all()
    assert d.margin >= 0.05
    assert 1.0 <= d.cost_ratio <= 2.0
    assert d.gain_ratio <= 2.0 + 1e-9
    # poles: distinct, positive, real, inside the unit circle, near the references
    lam = np.linalg.eigvals(d.A_closed)
    assert np.abs(lam.imag).max() < 1e-9
    lam = np.sort(lam.real)
    np.testing.assert_allclose(lam, d.poles, atol=1e-9)
    assert lam.min() > 0 and lam.max() < 1
    assert np.diff(lam).min() >= 0.003 - 1e-9
    assert np.abs(lam - d.reference_poles).max() <= 0.02 + 1e-9


def test_secure_design_numbers_are_independent_recomputations(designs, quad):
    d = designs[5]
    np.testing.assert_allclose(d.A_closed, quad.A0 + quad.B @ d.G)
    rep = secest.analyze(quad.closed_loop(d.G, *FIVE))
    np.testing.assert_allclose(rep.margins, d.report.margins)
    assert d.margin == pytest.approx(rep.margins.min())
    J = quadratic_cost(quad.A0, quad.B, d.G, quad.Q, quad.R)
    assert d.cost == pytest.approx(J) and d.cost_ratio == pytest.approx(J / d.lqr.cost)
    assert d.gain_norm == pytest.approx(np.linalg.norm(d.G, 2))
    assert d.lqr.cost == pytest.approx(lqr(quad.A0, quad.B, quad.Q, quad.R).cost)
    assert d.lqr_report.max_correctable == 0
    with pytest.raises(ValueError, match="read-only"):
        d.G[0, 0] = 0.0
    summary = d.to_dict()
    assert summary["secure"]["max_correctable"] == 2 and summary["lqr"]["max_correctable"] == 0


@pytest.mark.parametrize(("p", "q"), [(3, 1), (8, 3)])
def test_secure_design_three_and_eight_measurements(designs, p, q):
    d = designs[p]
    assert d.success, d.message
    assert d.max_correctable == q
    assert (d.report.supports == p).all()
    assert d.cost_ratio <= 2.0 and d.margin > 0.05


def test_secure_design_other_five_sensor_choice(quad):
    d = _design(quad, "p_x", "p_y", "p_z", "v_x", "omega_y", n_starts=1, objective="margin")
    assert d.success and d.max_correctable == 2 and d.margin >= 0.05 and d.cost_ratio <= 2


def test_secure_design_is_deterministic_for_a_seed(quad):
    kw = {"n_starts": 1, "maxiter": 60}
    a = _design(quad, *FIVE, rng=7, **kw)
    b = _design(quad, *FIVE, rng=np.random.default_rng(7), **kw)
    np.testing.assert_array_equal(a.G, b.G)


def test_secure_design_general_system_identity_weights():
    A, B = _random_system(11, n=4, m=2)
    C = np.random.default_rng(11).normal(size=(3, 4))
    d = design_secure_gain(A, B, C, n_starts=2)
    np.testing.assert_array_equal(d.lqr.Q, np.eye(4))
    np.testing.assert_array_equal(d.lqr.R, np.eye(2))
    assert d.success, d.message
    assert d.max_correctable == 1 and d.cost_ratio <= 2


def test_secure_design_explicit_reference_poles(quad):
    ref = np.linspace(0.85, 0.95, 10)
    d = _design(quad, *FIVE, poles=ref[::-1], n_starts=1, maxiter=80)
    np.testing.assert_allclose(d.reference_poles, ref)
    assert np.abs(d.poles - ref).max() <= 0.02 + 1e-9


def test_secure_design_reports_failure_when_the_budget_is_too_tight(quad):
    d = _design(quad, *FIVE, cost_budget=1.0001, n_starts=1, maxiter=40)
    assert not d.success
    assert d.cost_ratio > 1.0001  # the budget is really missed, and the message says by how much
    assert f"cost_ratio {d.cost_ratio:.4g} exceeds cost_budget=1.0001" in d.message


def _eigenstructure(quad, C, rng):
    """The optimiser's eigenstructure of ``(A0, B, C)`` about the LQR's reference poles, from a
    start drawn from ``rng``; and the LQR design."""
    ref_lqr = lqr(quad.A0, quad.B, quad.Q, quad.R)
    ref = reference_poles(ref_lqr.poles, max_pole=0.979, min_pole=0.021)
    start = eigenstructure.start_coefficients(quad.A0, quad.B, ref, rng)
    return eigenstructure.Eigenstructure(quad.A0, quad.B, C, quad.Q, quad.R, ref, start), ref_lqr


def test_secure_design_jacobian_matches_finite_differences(quad):
    """The analytic derivatives the optimiser uses agree with central differences."""
    rng = np.random.default_rng(1)
    es, _ = _eigenstructure(quad, quad.measure(*FIVE), rng)
    z = np.concatenate([rng.uniform(-0.01, 0.01, 10), rng.normal(scale=0.3, size=20)])
    ev = es.evaluate(z, jac=True)
    assert ev["cost"] == pytest.approx(quadratic_cost(quad.A0, quad.B, ev["G"], quad.Q, quad.R))
    for key, dkey in (("cost", "d_cost"), ("gain_norm", "d_gain")):
        fd = approx_derivative(lambda zz, k=key: es.evaluate(zz)[k], z, method="3-point")
        np.testing.assert_allclose(ev[dkey], fd, rtol=1e-4, atol=1e-6 * np.abs(fd).max())
    fd = approx_derivative(lambda zz: es.evaluate(zz)["entries"].ravel(), z, method="3-point")
    for i in range(10):
        cols = [i, 10 + 2 * i, 11 + 2 * i]
        block = fd[i * 5 : (i + 1) * 5]
        np.testing.assert_allclose(block[:, cols], ev["d_entries"][i], atol=1e-5)
        assert np.abs(np.delete(block, cols, axis=1)).max() < 1e-7


def test_secure_design_errors(quad):
    A, B = quad.A0, quad.B
    C = quad.measure(*FIVE)
    with pytest.raises(InputError, match=r"C has 9 columns; expected n_states=10"):
        design_secure_gain(A, B, C[:, :9])
    with pytest.raises(InputError, match="C must have at least one row"):
        design_secure_gain(A, B, np.zeros((0, 10)))
    with pytest.raises(InputError, match="cost_budget must exceed 1"):
        design_secure_gain(A, B, C, cost_budget=1.0)
    with pytest.raises(InputError, match="gain_budget must be a positive finite number; got -1"):
        design_secure_gain(A, B, C, gain_budget=-1)
    with pytest.raises(InputError, match="max_shift must be a positive finite number"):
        design_secure_gain(A, B, C, max_shift=0)
    with pytest.raises(InputError, match="n_starts must be in \\[1, inf\\]; got 0"):
        design_secure_gain(A, B, C, n_starts=0)
    with pytest.raises(InputError, match="maxiter must be an integer"):
        design_secure_gain(A, B, C, maxiter=1.5)
    with pytest.raises(InputError, match="rng must be a numpy Generator"):
        design_secure_gain(A, B, C, rng="seed")
    with pytest.raises(InputError, match="min_separation=0.02 must be below the smallest"):
        design_secure_gain(A, B, C, min_separation=0.02)
    with pytest.raises(InputError, match=r"poles has shape \(3,\); expected \(10,\)"):
        design_secure_gain(A, B, C, poles=[0.5, 0.6, 0.7])
    with pytest.raises(InputError, match="poles must be finite and real"):
        design_secure_gain(A, B, C, poles=np.full(10, 0.5 + 0.1j))
    with pytest.raises(InputError, match="poles must be a numeric array"):
        design_secure_gain(A, B, C, poles=["x"] * 10)
    with pytest.raises(InputError, match=r"poles must lie in \(0.02, 0.98\)"):
        design_secure_gain(A, B, C, poles=np.linspace(0.9, 0.99, 10))
    with pytest.raises(InputError, match="^poles must be distinct; got a repeated pole$"):
        design_secure_gain(A, B, C, poles=np.r_[np.linspace(0.5, 0.9, 9), 0.9])


def test_secure_design_needs_controllability_at_the_poles():
    # second state is driven by nothing and has its own stable pole at 0.5
    A = np.diag([0.9, 0.5])
    B = np.array([[1.0], [0.0]])
    with pytest.raises(InputError, match="not controllable at the reference pole 0.5"):
        design_secure_gain(A, B, np.eye(2), poles=[0.5, 0.8])


def test_secure_design_fails_cleanly_when_no_start_is_usable(quad, monkeypatch):
    def singular(self, z, *, jac=False):
        raise np.linalg.LinAlgError("singular")

    monkeypatch.setattr(eigenstructure.Eigenstructure, "evaluate", singular)
    with pytest.raises(InputError, match="no start gave an invertible eigenvector matrix"):
        _design(quad, *FIVE, n_starts=1, maxiter=5)


# --------------------------------------------------------------- the conditioning objective
MITM = ("p_x", "p_y", "p_z", "theta_y", "v_z")


@pytest.fixture(scope="module")
def conditioned(quad):
    """The default design (objective="conditioning", seed 0) on the MITM scenario's sensors."""
    return _design(quad, *MITM)


def _worst_loss_sigma(A, C, T, q):
    """Brute force: min over q-sensor sets of σ_min(Φ without them), Φ by matrix powers."""
    p = C.shape[0]
    best = np.inf
    for lost in itertools.combinations(range(p), q):
        keep = [i for i in range(p) if i not in lost]
        Phi = np.vstack([C[keep] @ np.linalg.matrix_power(A, k) for k in range(T)])
        best = min(best, np.linalg.svd(Phi, compute_uv=False)[-1])
    return best


def test_conditioning_design_keeps_theorem1_within_budgets(conditioned):
    d = conditioned
    assert d.objective == "conditioning" and d.success, d.message
    assert d.report.theorem_applies and (d.report.supports == 5).all()
    assert d.max_correctable == 2 and d.horizon == 46 == d.sigma_horizon and d.sigma_q == 2
    assert d.margin >= 0.01 * (1 - 1e-6)
    assert d.cost_ratio <= 2.0 * (1 + 1e-6) and d.gain_ratio <= 2.0 * (1 + 1e-6)
    lam = np.sort(np.linalg.eigvals(d.A_closed).real)
    assert np.abs(np.linalg.eigvals(d.A_closed).imag).max() < 1e-9
    assert np.diff(lam).min() >= 0.003 - 1e-9
    assert np.abs(lam - d.reference_poles).max() <= 0.02 + 1e-9


def test_conditioning_design_sees_x0_once_two_sensors_are_lost(conditioned, quad):
    """σ_min recomputed by brute force; far above the margin design's on the same sensors."""
    d = conditioned
    sigma = _worst_loss_sigma(d.A_closed, quad.measure(*MITM), 46, 2)
    assert d.sigma_min == pytest.approx(sigma, rel=1e-8)
    margin_design = _design(quad, *MITM, objective="margin", n_starts=1, polish=False)
    assert margin_design.sigma_min == pytest.approx(
        _worst_loss_sigma(margin_design.A_closed, quad.measure(*MITM), 46, 2), rel=1e-6)
    assert sigma > 100 * margin_design.sigma_min and sigma > 5e-3
    assert d.lqr_sigma_min < 1e-12  # LQR keeps the axes apart: x unseen without p_x
    summary = d.to_dict()
    assert summary["objective"] == "conditioning"
    assert summary["secure"]["sigma_min"] == pytest.approx(sigma, rel=1e-8)


def _weakly_coupled():
    """Two blocks; states 0, 1 seen by sensor 0 and, through 1e-5, by the others: losing
    sensor 0 leaves σ ~ 1e-5, a Gram matrix too ill-conditioned for λ_min (the SVD path)."""
    rng = np.random.default_rng(6)
    C = np.zeros((5, 4))
    C[0, :2] = [1.0, 0.7]
    C[1:, 2:] = rng.normal(size=(4, 2))
    C[1:, :2] = 1e-5 * rng.normal(size=(4, 2))
    V = np.eye(4)
    V[:2, :2] += 0.3 * rng.normal(size=(2, 2))  # mixing within each block only
    V[2:, 2:] += 0.3 * rng.normal(size=(2, 2))
    return V @ np.diag([0.5, 0.6, 0.7, 0.8]) @ np.linalg.solve(V, np.eye(4)), C


def _well_coupled():
    rng = np.random.default_rng(4)
    lam = np.sort(rng.uniform(0.4, 0.95, 4))
    V = rng.normal(size=(4, 4))
    return V @ np.diag(lam) @ np.linalg.solve(V, np.eye(4)), rng.normal(size=(5, 4))


@pytest.mark.parametrize("system", [_well_coupled, _weakly_coupled])
def test_sensor_loss_sigmas_and_gradient_against_brute_force_and_differences(system):
    A, C = system()
    n, p, T, q = 4, 5, 7, 2
    loss = sensor_loss.SensorLoss(C, T, q)

    def at(A):
        lam_, V_ = np.linalg.eig(A)
        order = np.argsort(lam_.real)
        lam_, V_ = lam_[order].real, V_[:, order].real
        return loss.smooth_min(lam_, V_, np.linalg.solve(V_, np.eye(n)), 0.1)

    sig, f, H = at(A)
    if system is _weakly_coupled:
        assert 1e-7 < sig.min() < 1e-4  # the SVD path
    for s, lost in enumerate(itertools.combinations(range(p), q)):
        keep = [i for i in range(p) if i not in lost]
        Phi = np.vstack([C[keep] @ np.linalg.matrix_power(A, k) for k in range(T)])
        assert sig[s] == pytest.approx(np.linalg.svd(Phi, compute_uv=False)[-1], rel=1e-9)
    logs = np.log(sig)
    assert f == pytest.approx(-0.1 * np.log(np.exp(-logs / 0.1).sum()))
    assert logs.min() - 0.1 * np.log(len(sig)) <= f <= logs.min()
    # directional central differences with a small step: σ_min is very curved where weak
    for E in np.random.default_rng(1).normal(size=(4, n, n)):
        h = 1e-9
        fd = (at(A + h * E)[1] - at(A - h * E)[1]) / (2 * h)
        assert np.sum(H * E) == pytest.approx(fd, rel=1e-3)


def test_conditioning_problem_gradients_match_finite_differences(quad):
    """The objective and constraint Jacobians SLSQP is given, through the eigenstructure."""
    C = quad.measure(*MITM)
    rng = np.random.default_rng(2)
    es, ref_lqr = _eigenstructure(quad, C, rng)
    prob = _conditioning.ConditioningProblem(
        es, sensor_loss.SensorLoss(C, 46, 1), ref_lqr, cost_budget=2.0, gain_budget=2.0,
        min_separation=0.003, margin_floor=0.01, max_shift=0.02, inner=1e-3)
    # q = 1 and strong couplings: σ_min ~ 5e-4, where differences of the Gram-based σ are
    # accurate (at 1e-5 they are not, the analytic gradient is)
    z = np.concatenate([rng.uniform(-0.01, 0.01, 10), rng.normal(scale=1.0, size=20)])
    fd = approx_derivative(prob.objective, z, method="3-point")
    np.testing.assert_allclose(prob.objective_grad(z), fd, rtol=0, atol=1e-3 * np.abs(fd).max())
    fd = approx_derivative(prob.values, z, method="3-point")
    np.testing.assert_allclose(prob.jacobian(z), fd, rtol=1e-4, atol=1e-6 * np.abs(fd).max())


def test_conditioning_design_margin_floor_and_objective_errors(quad):
    d = _design(quad, *MITM, margin_floor=0.05, n_starts=2, maxiter=60)
    assert d.success, d.message
    assert d.margin >= 0.05 * (1 - 1e-6)
    # an unattainable floor: no feasible point is kept, the margin design comes back, failed
    d = _design(quad, *MITM, margin_floor=0.9, n_starts=1, maxiter=20)
    assert not d.success and d.objective == "conditioning"
    assert d.message.startswith("no start met every requirement; the margin design instead; "
                                "margin ")
    assert "is below margin_floor=0.9" in d.message
    with pytest.raises(InputError, match=r"^objective must be one of \('conditioning', "
                       r"'margin'\); got 'sigma'$"):
        _design(quad, *MITM, objective="sigma")
    with pytest.raises(InputError, match="^margin_floor must be a positive finite number"):
        _design(quad, *MITM, margin_floor=0.0)
    with pytest.raises(InputError, match="^horizon must be"):
        _design(quad, *MITM, horizon=0)


# ------------------------------------------------------------------------ systems as the plant
def test_design_functions_take_an_ltisystem(quad, quad_lqr):
    plant = quad.open_loop(*FIVE)
    by_system = lqr(plant, Q=quad.Q, R=quad.R)
    np.testing.assert_allclose(by_system.G, quad_lqr.G)
    assert quadratic_cost(plant, G=quad_lqr.G, Q=quad.Q, R=quad.R) == pytest.approx(
        quad_lqr.cost, rel=1e-9)
    poles = np.linspace(0.5, 0.9, 10)
    np.testing.assert_allclose(place(plant, poles=poles).G, place(quad.A0, quad.B, poles).G)
    A, B = _random_system(3)
    C = np.random.default_rng(3).normal(size=(3, 4))
    kw = {"n_starts": 1, "maxiter": 30, "polish": False}
    a = design_secure_gain(A, B, C, **kw)
    b = design_secure_gain(secest.LTISystem(A, C, B=B), **kw)
    np.testing.assert_array_equal(a.G, b.G)


def test_design_functions_take_a_statespace_and_the_gain_sign_is_minus_k():
    control = pytest.importorskip("control")
    A, B = _random_system(4)
    C = np.eye(4)[:3]
    ss = control.ss(A, B, C, 0, dt=0.1)
    K, _, _ = control.dlqr(A, B, np.eye(4), np.eye(2))
    np.testing.assert_allclose(lqr(ss).G, -K, rtol=1e-8, atol=1e-10)
    poles = [0.2, 0.4, 0.6, 0.8]
    K_place = control.place(A, B, poles)
    np.testing.assert_allclose(np.sort(np.linalg.eigvals(A - B @ K_place).real), poles)
    np.testing.assert_allclose(np.sort(place(ss, poles=poles).poles.real), poles, atol=1e-8)


def test_design_functions_reject_matrices_given_twice_with_a_system(quad):
    plant = quad.open_loop(*FIVE)
    with pytest.raises(InputError, match=r"^B and C come from the system given as the first "
                       r"argument; got them again \(pass Q, R by keyword\)$"):
        lqr(plant, quad.Q)
    with pytest.raises(InputError, match=r"\(pass G, Q, R by keyword\)$"):
        quadratic_cost(plant, quad.B)
    with pytest.raises(InputError, match="^the system has no input matrix B; expected one"):
        lqr(secest.LTISystem(quad.A0, quad.measure("p_x")))
    with pytest.raises(InputError, match=r"^B is required \(the input matrix"):
        lqr(quad.A0)
    with pytest.raises(InputError, match=r"^G is required \(the gain of u = G x"):
        quadratic_cost(quad.A0, quad.B)
    with pytest.raises(InputError, match=r"^poles is required \(n_states=10 closed-loop poles\)"):
        place(plant)
    with pytest.raises(InputError, match=r"^C is required \(the sensors"):
        design_secure_gain(quad.A0, quad.B)


def test_models_do_not_import_design():
    """Imports flow one way: design works on models' plants, models know nothing of design."""
    import ast
    from pathlib import Path

    import secest.models

    imported = set()
    for path in Path(secest.models.__file__).parent.glob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom):
                imported.add("." * node.level + (node.module or ""))
                imported.update(f"{node.module}.{a.name}" for a in node.names)
            elif isinstance(node, ast.Import):
                imported.update(a.name for a in node.names)
    assert imported and not [m for m in imported if "design" in m.split(".")], imported
