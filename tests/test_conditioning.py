"""conditioning.robustness: persistent-loss σ_min, the l0 uniqueness radius and the l1 indicator,
each against an independent derivation (brute force over sensor sets, vertex enumeration)."""

import itertools
import json
import math

import numpy as np
import pytest

import secest
from secest import InputError, LTISystem, RobustnessReport, SecureDecoder, robustness
from secest.conditioning import MAX_WINDOW_ROWS

from .helpers import random_system


def _phi(A, C, T):
    """Φ stacked by hand, with matrix powers (not LTISystem.observability)."""
    return np.vstack([C @ np.linalg.matrix_power(A, k) for k in range(T)])


def _smin(M):
    return np.linalg.svd(M, compute_uv=False)[-1]


def _top_q_sum(w, q):
    """Σ over rows of the q largest |entries| of each row (sorting, not a mask)."""
    return float(np.sort(np.abs(w), axis=1)[:, ::-1][:, :q].sum())


@pytest.fixture(scope="module")
def small():
    sys_ = random_system(np.random.default_rng(9), n=3, p=5)
    return sys_, robustness(sys_, 4, 2, noise_std=0.02, n_samples=6, rng=1)


def test_persistent_losses_match_brute_force_over_sensor_sets(small):
    sys_, rep = small
    T, p = 4, 5
    blocks = _phi(sys_.A, sys_.C, T).reshape(T, p, 3)
    for size, sigma, sensors in ((2, rep.loss_sigma_min, rep.loss_sensors),
                                 (4, rep.l0_sigma_persistent, rep.l0_sensors_persistent)):
        by_set = {S: _smin(np.delete(blocks, S, axis=1).reshape(-1, 3))
                  for S in itertools.combinations(range(p), size)}
        worst = min(by_set, key=by_set.get)
        assert sigma == pytest.approx(by_set[worst], rel=1e-9)
        assert sensors == tuple(sys_.sensor_names[i] for i in worst)
    assert rep.x0_noise == pytest.approx(0.02 / rep.loss_sigma_min)


def _exact_per_step(sys_, T, lost):
    """min σ over every choice of ``lost`` sensors at every step (brute force)."""
    p, n = sys_.n_sensors, sys_.n_states
    blocks = _phi(sys_.A, sys_.C, T).reshape(T, p, n)
    return min(_smin(np.vstack([np.delete(blocks[k], S, axis=0) for k, S in enumerate(choice)]))
               for choice in itertools.product(itertools.combinations(range(p), lost), repeat=T))


def test_per_step_row_sets_search_reaches_the_brute_force_minimum(small):
    sys_, rep = small
    T, p = 4, 5
    exact = _exact_per_step(sys_, T, 4)
    assert exact < rep.l0_sigma_persistent * 0.999  # per-step sets are worse here
    assert rep.l0_sigma_sampled == pytest.approx(exact, rel=1e-8)
    rows = (p - 4) * T
    assert rep.l0_rows == rows and rep.l0_tol == pytest.approx(4 * 0.02)
    assert rep.l0_radius == pytest.approx(2 * 0.08 * math.sqrt(rows) / exact, rel=1e-8)
    assert rep.l0_radius_persistent == pytest.approx(
        2 * 0.08 * math.sqrt(rows) / rep.l0_sigma_persistent)


def test_per_step_search_is_a_valid_bound_where_it_misses_the_minimum():
    sys_ = random_system(np.random.default_rng(10), n=3, p=5)
    rep = robustness(sys_, 5, 2, n_samples=6, rng=1)
    exact = _exact_per_step(sys_, 5, 4)
    assert exact <= rep.l0_sigma_sampled <= rep.l0_sigma_persistent
    assert rep.l0_sigma_sampled < rep.l0_sigma_persistent  # the search improved on persistence


def test_x0_noise_is_the_least_squares_spread_on_the_sensors_left():
    """Monte Carlo: least squares without the worst q sensors, noise σ on the rest."""
    rng = np.random.default_rng(2)
    sys_ = random_system(rng, n=3, p=4, lam_range=(0.6, 0.95))
    rep = robustness(sys_, 5, 1, noise_std=0.1, rng=0)
    keep = [i for i, name in enumerate(sys_.sensor_names) if name not in rep.loss_sensors]
    M = _phi(sys_.A, sys_.C[keep], 5)
    _, _, vt = np.linalg.svd(M)
    x0 = rng.normal(size=3)
    noise = rng.normal(scale=0.1, size=(4000, M.shape[0]))
    est = np.linalg.lstsq(M, (M @ x0)[:, None] + noise.T, rcond=None)[0].T
    spread = np.std((est - x0) @ vt[-1])
    assert spread == pytest.approx(rep.x0_noise, rel=0.05)


def _exact_l1_ratio(Phi, T, p, q):
    """max over the vertices of {‖Φz‖₁ ≤ 1}: null vectors of n − 1 independent rows."""
    n = Phi.shape[1]
    best = 0.0
    for rows in itertools.combinations(range(Phi.shape[0]), n - 1):
        _, sv, vt = np.linalg.svd(Phi[list(rows)])
        if sv[-1] < 1e-10 * sv[0]:
            continue
        w = (Phi @ vt[-1]).reshape(T, p)
        best = max(best, _top_q_sum(w, q) / np.abs(w).sum())
    return best


@pytest.mark.parametrize("seed, n, p, T", [(0, 2, 3, 3), (1, 3, 4, 3), (2, 3, 5, 2)])
def test_l1_ratio_reaches_the_vertex_maximum_and_its_witness_gives_it(seed, n, p, T):
    sys_ = random_system(np.random.default_rng(seed), n=n, p=p)
    q = secest.max_correctable(p)
    rep = robustness(sys_, T, q, rng=seed)
    Phi = _phi(sys_.A, sys_.C, T)
    exact = _exact_l1_ratio(Phi, T, p, q)
    # a grid over directions never beats the vertices (the maximum of a convex ratio numerator)
    if n == 2:
        grid = [np.array([math.cos(a), math.sin(a)]) for a in np.linspace(0, math.pi, 20001)]
        by_grid = max(_top_q_sum((Phi @ z).reshape(T, p), q) / np.abs(Phi @ z).sum()
                      for z in grid)
        assert by_grid <= exact + 1e-9 and by_grid == pytest.approx(exact, abs=1e-4)
    assert rep.l1_ratio == pytest.approx(exact, rel=1e-9)
    w = (Phi @ rep.l1_witness).reshape(T, p)
    assert np.abs(w).sum() == pytest.approx(1.0)
    assert _top_q_sum(w, q) / np.abs(w).sum() == pytest.approx(rep.l1_ratio, rel=1e-12)
    assert np.array_equal(rep.l1_support.sum(axis=1), np.full(T, q))
    assert np.abs(w[rep.l1_support]).sum() == pytest.approx(_top_q_sum(w, q))
    assert rep.l1_defeated == (exact >= 0.5)


def test_a_dominant_sensor_defeats_l1_with_the_witness_attack_and_not_l0():
    """One sensor 20× louder than the others: its q = 1 attack outweighs the rest in l1."""
    rng = np.random.default_rng(3)
    A = np.diag([0.6, 0.9])
    C = np.array([[1.0, 0.7], [0.8, -1.1], [20.0, 15.0]])
    sys_ = LTISystem(A, C, sensor_names=("a", "b", "loud"))
    T = 6
    rep = robustness(sys_, T, 1, rng=0)
    assert rep.l1_defeated and rep.l1_ratio > 0.8
    assert rep.l1_sensors == ("loud",)
    scale = 50.0
    E = rep.l1_attack(sys_, scale)
    w = (_phi(A, C, T) @ rep.l1_witness).reshape(T, 3)
    np.testing.assert_allclose(E, np.where(rep.l1_support, -scale * w, 0.0))
    assert np.count_nonzero(E, axis=1).max() == 1
    x0 = rng.normal(size=2)
    Y = (_phi(A, C, T) @ x0).reshape(T, 3) + E
    lad = SecureDecoder(sys_, T, method="lad").decode(Y)
    gap = np.abs(_phi(A, C, T) @ (lad.x0 - x0)).sum()
    # LAD's optimum is no worse than x0 − scale·z: ‖Φ(x̂ − x0)‖₁ ≥ scale·(2·ratio − 1)
    assert gap >= 0.99 * scale * (2 * rep.l1_ratio - 1) > 10
    l0 = SecureDecoder(sys_, T, method="l0").decode(Y)
    np.testing.assert_allclose(l0.x0, x0, atol=1e-6)


def test_l1_is_not_flagged_on_a_well_spread_system():
    sys_ = LTISystem(np.diag([0.5, 0.8]), np.array([[1.0, 1.0], [1.0, -1.0], [1.0, 0.5],
                                                     [0.5, 1.0], [1.0, 0.2]]))
    rep = robustness(sys_, 4, 1)
    assert not rep.l1_defeated and rep.l1_ratio < 0.5
    assert "not shown defeated" in rep.summary()


def test_q0_and_report_serialisation(small):
    sys_, rep = small
    zero = robustness(sys_, 4, 0)
    assert zero.l1_ratio == 0.0 and not zero.l1_defeated and zero.loss_sensors == ()
    assert zero.l0_sigma_persistent == pytest.approx(_smin(_phi(sys_.A, sys_.C, 4)))
    d = json.loads(json.dumps(rep.to_dict()))
    assert d["loss_sensors"] == list(rep.loss_sensors) and d["l1_ratio"] == rep.l1_ratio
    assert isinstance(rep, RobustnessReport)
    lines = rep.summary().splitlines()
    assert lines[0] == "robustness at q=2, T=4, noise std 0.02:"
    assert lines[2].startswith(f"  l0 unique up to {rep.l0_radius:.3g} (tol 0.08;")
    with pytest.raises(AttributeError):
        rep.q = 1  # type: ignore[misc]
    with pytest.raises(ValueError, match="read-only"):
        rep.l1_witness[0] = 1.0


def test_deterministic_for_a_seed(small):
    sys_, rep = small
    again = robustness(sys_, 4, 2, noise_std=0.02, n_samples=6, rng=1)
    assert again.l0_sigma_sampled == rep.l0_sigma_sampled
    np.testing.assert_array_equal(again.l1_witness, rep.l1_witness)


def test_errors(small):
    sys_, _ = small
    with pytest.raises(InputError, match="^system must be an LTISystem or a python-control "
                                         "StateSpace; got ndarray$"):
        robustness(np.eye(2), 4, 1)
    with pytest.raises(InputError, match="^q must be"):
        robustness(sys_, 4, 3)
    with pytest.raises(InputError, match="^noise_std must be"):
        robustness(sys_, 4, 1, noise_std=0.0)
    with pytest.raises(InputError, match="^horizon must be"):
        robustness(sys_, 0, 1)
    with pytest.raises(InputError, match="^n_ascents must be"):
        robustness(sys_, 4, 1, n_ascents=0)
    # a window too long to answer fast is refused up front (it used to take minutes and GBs:
    # a dense LP quadratic in the window and a full SVD building a (rows × rows) U)
    T = MAX_WINDOW_ROWS // 5 + 1
    with pytest.raises(InputError, match=rf"^horizon={T} gives a window of {5 * T} rows on 5 "
                                         rf"sensors; expected at most MAX_WINDOW_ROWS="
                                         rf"{MAX_WINDOW_ROWS} \(horizon <= {T - 1}\)$"):
        robustness(sys_, T, 1)


def test_a_python_control_statespace_gives_the_report_of_its_ltisystem(small):
    sys_, rep = small
    again = robustness(sys_.to_statespace(), 4, 2, noise_std=0.02, n_samples=6, rng=1)
    assert again.to_dict() == rep.to_dict()
    np.testing.assert_array_equal(again.l1_attack(sys_.to_statespace(), 2.0),
                                  rep.l1_attack(sys_, 2.0))


@pytest.mark.parametrize("seed", range(6))
def test_each_ascent_step_solves_the_linearised_lp_as_the_primal_form_does(seed):
    """The step's LP, max cᵀz over ‖Φz‖₁ ≤ 1, solved in its dual form (n rows), against the
    primal form (Φz ≤ t, −Φz ≤ t, Σt ≤ 1) solved independently by HiGHS."""
    import scipy.optimize as sopt

    from secest.conditioning import _max_over_l1_ball

    rng = np.random.default_rng(seed)
    n, R = int(rng.integers(2, 6)), int(rng.integers(8, 40))
    Phi = rng.normal(size=(R, n)) * 10.0 ** rng.uniform(-3, 3)
    c = (np.sign(rng.normal(size=R)) * (rng.random(R) < 0.4)) @ Phi
    A_ub = np.block([[Phi, -np.eye(R)], [-Phi, -np.eye(R)], [np.zeros((1, n)), np.ones((1, R))]])
    b_ub = np.concatenate([np.zeros(2 * R), [1.0]])
    primal = sopt.linprog(np.concatenate([-c, np.zeros(R)]), A_ub=A_ub, b_ub=b_ub,
                          bounds=[(None, None)] * n + [(0, None)] * R, method="highs")
    z = _max_over_l1_ball(Phi, c)
    assert c @ z / np.abs(Phi @ z).sum() == pytest.approx(-primal.fun, rel=1e-9)


# ------------------------------------------------------------------------------------- the CLI
def test_analyze_prints_and_writes_the_robustness_figures(capsys):
    from secest.cli import main
    from secest.io import load_model

    toy = __import__("pathlib").Path(__file__).resolve().parents[1] / "examples" / "toy_model.toml"
    assert main(["analyze", str(toy), "--noise-std", "0.05", "--horizon", "8"]) == 0
    lines = capsys.readouterr().out.splitlines()
    rep = robustness(load_model(toy), 8, 2, noise_std=0.05)
    assert lines[-4:] == rep.summary().splitlines()
    assert lines[-4] == "robustness at q=2, T=8, noise std 0.05:"
    assert main(["analyze", str(toy), "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["robustness"]["horizon"] == data["horizon"] == 16
    assert data["robustness"]["noise_std"] == 0.01
    assert main(["analyze", str(toy), "--noise-std", "-1"]) == 2
    assert capsys.readouterr().err == "secest: error: --noise-std must be > 0; got -1.0\n"


def test_a_window_of_rank_below_n_has_no_finite_l0_radius():
    """One sensor left (p = 3, 2q = 2 lost) that sees one of two modes: Φ of rank 1, whose
    second singular value is rounding only (~1e-17), not a radius of ~1e16."""
    R = np.linalg.qr(np.random.default_rng(3).normal(size=(2, 2)))[0]
    A = R @ np.diag([0.5, 0.8]) @ R.T
    C = np.vstack([R.T[0] + R.T[1], R.T[0] - 0.5 * R.T[1], R.T[0]])  # the last: mode 0 only
    sys_ = LTISystem(A, C, sensor_names=["a", "b", "c"])
    assert np.linalg.matrix_rank(_phi(A, C[2:], 6)) == 1
    rep = robustness(sys_, 6, 1, noise_std=0.01)
    assert rep.l0_sensors_persistent == ("a", "b")
    assert rep.l0_sigma_persistent == 0.0 and math.isinf(rep.l0_radius)
    assert "  l0 not unique at any noise: losing a, b all window" in rep.summary()
    d = json.loads(json.dumps(rep.to_dict(), allow_nan=False))
    assert d["l0_radius"] is None and d["l0_radius_persistent"] is None


@pytest.mark.parametrize("scale", [1e-300, 1e-150, 1e150, 1e300])
def test_the_l1_ratio_does_not_depend_on_the_scale_of_c(small, scale):
    """``Σ top_q |Φz| / ‖Φz‖₁`` is homogeneous in Φ; the ascent's LPs are not (the solver's
    tolerances are absolute): at C ~ 1e-300 every step looked optimal and the ascent stopped at
    its best start (0.616 against 0.657 on a 3-state example, before)."""
    sys_, rep = small
    scaled = LTISystem(sys_.A, sys_.C * scale, sensor_names=sys_.sensor_names)
    again = robustness(scaled, 4, 2, noise_std=0.02, n_samples=6, rng=1)
    assert again.l1_ratio == pytest.approx(rep.l1_ratio, rel=1e-9)
    # and σ, found by a descent on Gram matrices that overflowed at 1e300 (a RuntimeWarning)
    # and underflowed to 0 at 1e-300
    for name in ("loss_sigma_min", "l0_sigma_persistent", "l0_sigma_sampled"):
        assert getattr(again, name) == pytest.approx(getattr(rep, name) * scale, rel=1e-9)
    assert again.l0_radius == pytest.approx(rep.l0_radius / scale, rel=1e-9)
    assert again.l1_sensors == rep.l1_sensors
    np.testing.assert_array_equal(again.l1_support, rep.l1_support)
    w = scaled.observability(4) @ again.l1_witness
    assert np.abs(w).sum() == pytest.approx(1.0)


def test_a_subnormal_window_is_refused_for_its_witness_not_answered_with_nonsense(small):
    """At C ~ 1e-310 the witness (‖Φz‖₁ = 1) needs |z| ~ 1e310: it used to answer an l1 ratio
    of -1 (no start survived), now an InputError says why."""
    sys_, _ = small
    tiny = LTISystem(sys_.A, sys_.C * 1e-310)
    with pytest.raises(InputError, match=r"^the window's Φ is too small for the l1 witness "
                                         r"\(max \|C A\^k\| = [0-9.e-]+: z with ‖Φz‖₁ = 1 "
                                         r"exceeds the float range\); expected a model"):
        robustness(tiny, 4, 2)
