"""The exact sparsest decoder: recovery at the bound, honest statuses where x0 is ambiguous."""

import numpy as np
import pytest

from secest import DecodeStatus, InputError, LTISystem, SecureDecoder
from secest.experiments.sweep import attack_windows

from .helpers import attacked_window, random_system


@pytest.fixture(scope="module")
def bound_setting():
    """n = 10, p = 5, q = 2 (= ⌈p/2 − 1⌉), T = 46 (Theorem 1's horizon for full supports)."""
    rng = np.random.default_rng(2016)
    sysm = random_system(rng, n=10, p=5)
    return sysm, SecureDecoder(sysm, horizon=46, method="l0")


def test_exact_on_random_windows_at_the_bound(bound_setting):
    sysm, dec = bound_setting
    rng = np.random.default_rng(1)
    lad = SecureDecoder(sysm, horizon=46, method="lad")
    lad_ok = 0
    for _ in range(25):
        x0, Y, E = attacked_window(rng, sysm, 46, 2, scale=rng.choice([1.0, 1e2]))
        res = dec.decode(Y)
        assert res.status == DecodeStatus.OPTIMAL, res.message
        np.testing.assert_allclose(res.x0, x0, atol=1e-8 * np.abs(x0).max())
        np.testing.assert_array_equal(res.attacked, E != 0)
        lad_ok += np.allclose(lad.decode(Y).x0, x0, atol=1e-6)
    assert lad_ok < 25  # the windows are not all easy: plain l1 misses some of them


def test_exact_against_the_stealthy_adversary_that_defeats_l1(bound_setting):
    sysm, dec = bound_setting
    rng = np.random.default_rng(2)
    X0, Y, mask = attack_windows(rng, dec.phi, 10, 46, 5, 2, "stealthy", 1.0, 0.0)
    lad = SecureDecoder(sysm, horizon=46, method="lad")
    lad_ok = 0
    for x0, y, m in zip(X0, Y, mask, strict=True):
        res = dec.decode(y)
        assert res.status == DecodeStatus.OPTIMAL, res.message
        np.testing.assert_allclose(res.x0, x0, atol=1e-8 * np.abs(x0).max())
        np.testing.assert_array_equal(res.attacked, m)
        lad_ok += np.allclose(lad.decode(y).x0, x0, atol=1e-6)
    assert lad_ok <= 2


@pytest.mark.parametrize("q", [0, 1])
def test_exact_below_the_bound_and_with_sparser_attacks(bound_setting, q):
    sysm, dec = bound_setting
    rng = np.random.default_rng(3 + q)
    for _ in range(5):
        x0, Y, E = attacked_window(rng, sysm, 46, q)
        res = dec.decode(Y)
        assert res.status == DecodeStatus.OPTIMAL
        assert res.path == f"l0-level{q}"  # the cheapest level that explains the window
        np.testing.assert_allclose(res.x0, x0, atol=1e-8 * np.abs(x0).max())


def test_missing_entries_at_the_bound(bound_setting):
    sysm, dec = bound_setting
    x0, Y, E = attacked_window(np.random.default_rng(5), sysm, 46, 2)
    clean = np.argwhere(E == 0)
    Y[tuple(clean[:4].T)] = np.nan
    res = dec.decode(Y)
    assert res.status == DecodeStatus.OPTIMAL, res.message
    np.testing.assert_allclose(res.x0, x0, atol=1e-8 * np.abs(x0).max())


def test_noise_with_a_threshold():
    rng = np.random.default_rng(6)
    sysm = random_system(rng, n=6, p=5)
    sigma = 1e-3
    dec = SecureDecoder(sysm, horizon=20, method="l0", tol=4 * sigma, attack_tol=4 * sigma)
    for _ in range(5):
        x0, Y, E = attacked_window(rng, sysm, 20, 2)
        Yn = Y + rng.normal(size=Y.shape) * sigma
        res = dec.decode(Yn)
        assert res.status == DecodeStatus.OPTIMAL, res.message
        # as good as the oracle that knows the clean rows (least squares on them)
        keep = (E == 0).ravel()
        oracle = np.linalg.lstsq(dec.phi[keep], Yn.ravel()[keep], rcond=None)[0]
        assert np.linalg.norm(res.x0 - x0) <= 2 * np.linalg.norm(oracle - x0)
        np.testing.assert_array_equal(res.attacked, E != 0)


def _two_sensor_system():
    return LTISystem(np.diag([0.6, 0.9]), np.array([[1.0, 0.4], [0.3, 1.0]]))


def test_not_unique_when_two_explanations_tie():
    """p = 2, q = 1: one sensor agrees with x0 and the other with x0 + z at every step, so both
    explanations have one attacked sensor per step — x0 is not identifiable."""
    sysm = _two_sensor_system()
    T = 6
    Phi = sysm.observability(T)
    x0, z = np.array([1.0, -2.0]), np.array([3.0, 1.0])
    a, b = (Phi @ x0).reshape(T, 2), (Phi @ (x0 + z)).reshape(T, 2)
    Y = a.copy()
    Y[:, 1] = b[:, 1]  # sensor 1 tells the story of x0 + z at every step
    Y[::2] = np.column_stack([b[::2, 0], a[::2, 1]])  # ... alternating with sensor 0
    dec = SecureDecoder(sysm, horizon=T, method="l0", q=1)
    res = dec.decode(Y)
    assert res.status == DecodeStatus.NOT_UNIQUE, res.message
    assert not res.success and np.isnan(res.x0).all()
    assert "distinct explanations" in res.message
    assert np.isfinite(res.attack).all()


def test_not_unique_when_a_clean_set_leaves_x0_undetermined():
    """With C = I and q = 1 the branch "sensor 0 clean at every step" never sees x_1."""
    sysm = LTISystem(np.diag([0.6, 0.9]), np.eye(2))
    T = 5
    Y = (sysm.observability(T) @ np.array([1.0, 2.0])).reshape(T, 2)
    Y[:, 1] += np.arange(1.0, T + 1) * 7.0  # sensor 1 attacked at every step
    res = SecureDecoder(sysm, horizon=T, method="l0", q=1).decode(Y)
    assert res.status == DecodeStatus.NOT_UNIQUE
    assert "undetermined" in res.message


def test_no_explanation_within_q_is_reported(bound_setting):
    sysm, dec = bound_setting
    _, Y, _ = attacked_window(np.random.default_rng(7), sysm, 46, 3)
    res = dec.decode(Y)
    assert res.status == DecodeStatus.SOLVER_FAILED
    assert "at most q=2 attacked sensors per step" in res.message
    assert np.isnan(res.x0).all()


def test_search_budget_is_reported():
    rng = np.random.default_rng(8)
    sysm = random_system(rng, n=6, p=5)
    _, Y, _ = attacked_window(rng, sysm, 12, 2)
    res = SecureDecoder(sysm, horizon=12, method="l0", max_leaves=50).decode(Y)
    assert res.status == DecodeStatus.SOLVER_FAILED
    assert "max_leaves=50" in res.message


def test_options_are_validated():
    sysm = _two_sensor_system()
    with pytest.raises(InputError, match=r"q must be in \[0, 1\]; got 2"):
        SecureDecoder(sysm, horizon=4, method="l0", q=2)
    with pytest.raises(InputError, match=r"tol must be a number >= 0; got 'x'"):
        SecureDecoder(sysm, horizon=4, method="l0", tol="x")
    with pytest.raises(InputError, match=r"tol must be a finite number >= 0; got -1.0"):
        SecureDecoder(sysm, horizon=4, method="l0", tol=-1)
    with pytest.raises(InputError, match=r"max_leaves must be in \[1, inf\]; got 0"):
        SecureDecoder(sysm, horizon=4, method="l0", max_leaves=0)
    with pytest.raises(
        InputError, match=r"method 'l0' takes options \['q', 'tol', 'max_leaves', 'exhaustive'\]"
    ):
        SecureDecoder(sysm, horizon=4, method="l0", gate=3)
    for method in ("irl1", "group"):
        with pytest.raises(InputError, match=r"max_iter must be in \[1, inf\]; got 0"):
            SecureDecoder(sysm, horizon=4, method=method, max_iter=0)


def test_irl1_and_group_report_max_iter():
    rng = np.random.default_rng(9)
    sysm = random_system(rng, n=4, p=5)
    _, Y, _ = attacked_window(rng, sysm, 10, 2)
    assert SecureDecoder(sysm, 10, method="group", max_iter=2).decode(Y).status == "max_iter"
    res = SecureDecoder(sysm, 10, method="irl1", max_iter=1).decode(Y)
    assert res.status == DecodeStatus.MAX_ITER and "max_iter=1" in res.message


def test_group_reaches_its_optimum_on_fixed_supports():
    """Sum of per-sensor l2 norms: compared with an independent smooth minimiser (BFGS)."""
    from scipy.optimize import minimize

    rng = np.random.default_rng(10)
    sysm = random_system(rng, n=4, p=5)
    T = 10
    dec = SecureDecoder(sysm, T, method="group")

    def obj(x, r, eps=0.0):
        res = (r - dec.phi @ x).reshape(T, 5)
        return np.sqrt((res**2).sum(axis=0) + eps).sum()

    for _ in range(4):
        x0 = rng.normal(size=4)
        Y = (dec.phi @ x0).reshape(T, 5)
        Y[:, rng.integers(5)] += rng.normal(size=T) * 10
        r = Y.ravel()
        res = dec.decode(Y)
        assert res.status == DecodeStatus.CONVERGED
        ref = minimize(obj, np.zeros(4), args=(r, 1e-14), method="BFGS").x
        assert obj(res.x0, r) <= obj(ref, r) * (1 + 1e-6)
