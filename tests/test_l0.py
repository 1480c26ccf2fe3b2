"""The exact sparsest decoder: recovery at the bound, honest statuses where x0 is ambiguous."""

import numpy as np
import pytest

from secest import DecodeStatus, InputError, LTISystem, SecureDecoder, StreamingDecoder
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
    X0, Y, mask = attack_windows(rng, sysm, 10, 46, 2, "stealthy", 1.0, 0.0)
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
    assert res.status == DecodeStatus.NO_EXPLANATION and not res.success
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
    for bad, shown in (("x", "'x'"), (-1, "-1"), (float("nan"), "nan"), (True, "True"),
                       (1j, "1j"), (float("inf"), "inf")):
        with pytest.raises(InputError, match=rf"^tol must be a finite number >= 0; got {shown}$"):
            SecureDecoder(sysm, horizon=4, method="l0", tol=bad)
    assert SecureDecoder(sysm, horizon=4, method="l0", tol=np.float32(0.5)).full.tol == 0.5
    with pytest.raises(InputError, match=r"max_leaves must be in \[1, inf\]; got 0"):
        SecureDecoder(sysm, horizon=4, method="l0", max_leaves=0)
    with pytest.raises(
        InputError,
        match=r"method 'l0' takes options \['q', 'tol', 'max_leaves', 'exhaustive', 'budget', "
              r"'engine'\]",
    ):
        SecureDecoder(sysm, horizon=4, method="l0", gate=3)
    with pytest.raises(InputError, match=r"^engine must be one of \['auto', 'numpy', 'numba'\]; "
                                         r"got 'c'$"):
        SecureDecoder(sysm, horizon=4, method="l0", engine="c")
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


# -- Theorem-1 shortcut, warm start, streaming, noise ------------------------------------------
@pytest.fixture(scope="module")
def noisy_quadrotor():
    """The paper's quadrotor under a secure gain, 5 sensors, with the ramp-on-p_x attack."""
    from secest.design import design_secure_gain
    from secest.models import quadrotor

    quad = quadrotor()
    sens = ("p_x", "p_y", "p_z", "theta_y", "v_z")
    # the margin design, whose x axis the clean sensors see at ~1e-4 (the docstrings below);
    # under the conditioning design (the default since 4278991) state 7 is off by 0.9 here
    design = design_secure_gain(quad.open_loop(*sens), Q=quad.Q, R=quad.R, objective="margin")
    sysm = LTISystem(quad.A0 + quad.B @ design.G, quad.measure(*sens))
    dec = SecureDecoder(sysm, 46, method="l0", tol=0.04, attack_tol=0.06)
    return sysm, dec


def _ramp_window(rng, Phi, T=46, sigma=0.01):
    """Persistent ramp on p_x plus a large error on one more random sensor at every step."""
    x0 = rng.normal(size=10) * 3
    Y = (Phi @ x0).reshape(T, 5) + rng.normal(size=(T, 5)) * sigma
    E = np.zeros((T, 5))
    E[:, 0] = 0.025 * np.arange(1, T + 1) + 5 * rng.random()
    for k in range(T):
        E[k, rng.integers(1, 5)] = rng.normal() * 5
    return x0, Y + E, E


def test_theorem1_shortcut_is_used_only_where_it_holds(bound_setting):
    _, dec = bound_setting
    assert dec.full.theorem == "q=2 <= max_correctable=2, T=46 >= horizon=46"
    assert SecureDecoder(bound_setting[0], 45, method="l0").full.theorem is None  # T < horizon
    assert SecureDecoder(_two_sensor_system(), 6, method="l0", q=1).full.theorem is None
    assert SecureDecoder(bound_setting[0], 46, method="l0", exhaustive=True).full.theorem is None
    Y = np.random.default_rng(0).normal(size=(46, 5))
    Y[0, 0] = np.nan  # a window with missing entries: condition (iii) is not claimed
    dec.decode(Y)
    assert all(m is None or m.theorem is None for m in dec._by_mask.values())
    with pytest.raises(InputError, match=r"exhaustive must be True or False; got 1"):
        SecureDecoder(bound_setting[0], 46, method="l0", exhaustive=1)


def test_shortcut_equals_the_exhaustive_search_noise_free(bound_setting):
    sysm, dec = bound_setting
    full = SecureDecoder(sysm, horizon=46, method="l0", exhaustive=True)
    rng = np.random.default_rng(11)
    for _ in range(3):
        x0, Y, E = attacked_window(rng, sysm, 46, 2)
        a, b = dec.decode(Y), full.decode(Y)
        assert a.status == b.status == DecodeStatus.OPTIMAL
        np.testing.assert_allclose(a.x0, b.x0, atol=1e-8 * np.abs(x0).max())
        assert "Theorem 1" in a.message and "Theorem 1" not in b.message


def test_warm_start_equals_the_cold_path(bound_setting):
    sysm, dec = bound_setting
    method = dec.full
    rng = np.random.default_rng(12)
    for guess_kind in ("near", "wrong", "nan"):
        x0, Y, E = attacked_window(rng, sysm, 46, 2)
        r = Y.ravel()
        guess = {"near": x0 + 1e-3 * rng.normal(size=10), "wrong": rng.normal(size=10) * 5,
                 "nan": np.full(10, np.nan)}[guess_kind]
        cold, warm = method.solve(r), method.solve_guess(r, guess)
        assert cold.status == warm.status == DecodeStatus.OPTIMAL
        np.testing.assert_allclose(warm.x0, cold.x0, atol=1e-8 * np.abs(x0).max())
        np.testing.assert_allclose(warm.x0, x0, atol=1e-8 * np.abs(x0).max())
        assert (warm.path == "l0-guess") == (guess_kind == "near")


def test_noisy_quadrotor_ramp_attack(noisy_quadrotor):
    """Plain l1 is pulled off on every window; l0 stays at noise level on the identifiable part.

    The x axis is seen by the four unattacked sensors only at ~1e-4 (p_x is attacked at every
    step), so no estimator, not even least squares on the true clean rows, recovers it at
    noise level; the y and z axes (states 4-9) and the outputs of the clean rows it does."""
    sysm, dec = noisy_quadrotor
    lad = SecureDecoder(sysm, 46, method="lad")
    rng = np.random.default_rng(13)
    for _ in range(8):
        x0, Y, E = _ramp_window(rng, dec.phi)
        res = dec.decode(Y)
        assert res.status == DecodeStatus.OPTIMAL, res.message
        keep = (E == 0).ravel()
        assert np.abs(dec.phi[keep] @ (res.x0 - x0)).max() <= 2 * 0.04  # no wrong answer
        assert np.abs(res.x0 - x0)[4:].max() < 0.5
        assert np.abs(lad.decode(Y).x0 - x0)[4:].max() > 0.5
    # the exhaustive search groups its many tolerance-level explanations into one answer
    res = SecureDecoder(sysm, 46, method="l0", tol=0.04, exhaustive=True).decode(Y)
    assert res.status == DecodeStatus.OPTIMAL and "agree up to the tolerance" in res.message
    assert np.abs(res.x0 - x0)[4:].max() < 0.5


def test_streaming_l0_equals_decode_noise_free(bound_setting):
    sysm, dec = bound_setting
    rng = np.random.default_rng(14)
    T, steps = 46, 70
    stream = StreamingDecoder(sysm, T, method="l0")
    x = rng.normal(size=10)
    Y, paths = [], set()
    for k in range(steps):
        y = sysm.C @ x
        idx = rng.choice(5, size=2, replace=False)
        y[idx] += rng.normal(size=2) * 100
        x = sysm.A @ x
        Y.append(y)
        res = stream.update(y)
        if res is None:
            continue
        want = dec.decode(np.array(Y[k - T + 1 : k + 1]))
        assert res.status == want.status == DecodeStatus.OPTIMAL, res.message
        np.testing.assert_allclose(res.x0, want.x0, atol=1e-8 * np.abs(want.x0).max())
        np.testing.assert_array_equal(res.attacked, want.attacked)
        paths.add(res.path)
    assert "l0-guess" in paths


def test_streaming_l0_on_the_noisy_quadrotor(noisy_quadrotor):
    sysm, dec = noisy_quadrotor
    rng = np.random.default_rng(15)
    T = 46
    stream = StreamingDecoder(sysm, T, method="l0", tol=0.04, attack_tol=0.06)
    x = rng.normal(size=10) * 3
    xs, guessed = [], 0
    for k in range(T + 20):
        y = sysm.C @ x + rng.normal(size=5) * 0.01
        y[0] += 0.025 * (k + 1) + 2.0
        y[rng.integers(1, 5)] += rng.normal() * 5
        xs.append(x)
        x = sysm.A @ x
        res = stream.update(y)
        if res is None:
            continue
        assert res.status == DecodeStatus.OPTIMAL, res.message
        assert np.abs(res.x0 - xs[k - T + 1])[4:].max() < 0.5
        guessed += res.path == "l0-guess"
    assert guessed >= 15


# -- windows with missing entries, against a brute force over supports --------------------------
def _brute_force(Phi, r, groups, q, tol):
    """The l0 verdict by enumerating every support with at most q' attacked rows per step.

    Returns ("unobservable" | "not_unique" | "no_explanation", None) or ("optimal", x0).
    """
    import itertools

    n = Phi.shape[1]
    if np.linalg.matrix_rank(Phi) < n:
        return "unobservable", None
    for level in range(q + 1):
        per_step = [
            [c for s in range(min(level, g.size) + 1) for c in itertools.combinations(g, s)]
            for g in groups
        ]
        found = []  # (attacked rows of x, x)
        for pick in itertools.product(*per_step):
            clean = np.ones(Phi.shape[0], dtype=bool)
            clean[[i for c in pick for i in c]] = False
            M = Phi[clean]
            x = np.linalg.lstsq(M, r[clean], rcond=None)[0]
            if np.abs(M @ x - r[clean]).max(initial=0.0) > tol:
                continue
            if np.linalg.matrix_rank(M) < n:
                return "not_unique", None  # a consistent clean set leaving x0 free: a continuum
            found.append((int((np.abs(Phi @ x - r) > tol).sum()), x))
        if found:
            best = min(t for t, _ in found)
            xs = [x for t, x in found if t == best]
            if any(np.abs(x - xs[0]).max() > 1e-6 for x in xs):
                return "not_unique", None
            return "optimal", xs[0]
    return "no_explanation", None


def test_windows_with_dropouts_agree_with_a_brute_force():
    """Random missing patterns (whole steps included) on a tiny system: every verdict of l0 is
    the brute force's. Before the rank guard, leaves of exactly n rows raised ValueError."""
    rng = np.random.default_rng(11)
    sysm = LTISystem(np.array([[1.0, 0.1], [0.0, 1.0]]),
                     np.array([[1.0, 0.0], [0.0, 1.0], [1.0, 0.3]]))
    T, p, q = 3, 3, 1
    dec = SecureDecoder(sysm, horizon=T, method="l0", q=q)
    seen = set()
    for _ in range(60):
        x0, Y, E = attacked_window(rng, sysm, T, q, scale=3.0)
        Y[rng.random(Y.shape) < 0.35] = np.nan
        obs = ~np.isnan(Y.ravel())
        Phi, r = dec.phi[obs], Y.ravel()[obs]
        steps = np.flatnonzero(obs) // p
        groups = [np.flatnonzero(steps == k) for k in range(T)]
        tol = 1e-6 * np.abs(r).max()
        verdict, x = _brute_force(Phi, r, groups, q, tol)
        res = dec.decode(Y)
        assert res.status == verdict, (res.message, Y)
        seen.add(verdict)
        if verdict == "optimal":
            np.testing.assert_allclose(res.x0, x, atol=1e-6 * np.abs(r).max())
        else:
            assert np.isnan(res.x0).all() and not res.success
    assert {"optimal", "not_unique"} <= seen


def test_gps_dropout_window_from_a_flight_log():
    """One 11-step window of a real flight (tests/data/README.md): q = 1 per step with the GPS
    mostly missing. Every row but step 1's can be the one attacked sensor of its step, so x0 is
    not identifiable — shown here by two explanations with different velocities."""
    from pathlib import Path

    d = np.load(Path(__file__).parent / "data" / "l0_dropout_window.npz")
    sysm = LTISystem(d["A"], d["C"], B=d["B"], dt=float(d["dt"]))
    dec = SecureDecoder(sysm, horizon=11, method="l0", q=1, tol=4.0)
    res = dec.decode(d["Y"], d["U"])
    assert res.status == DecodeStatus.NOT_UNIQUE, res.message
    assert np.isnan(res.x0).all()
    # independent check: the rows of step 1 (2 position, 1 velocity sensors) with the velocity
    # row attacked leave the velocity free; every other step has one row, which may be attacked
    r = (d["Y"] - sysm.forced_response(d["U"])).ravel()
    obs = ~np.isnan(r)
    Phi = dec.phi[obs]
    steps = np.flatnonzero(obs) // 4
    pos_rows = np.flatnonzero(obs)[steps == 1][:2]  # sensors 0 and 2 at step 1
    fits = []
    for v in (0.0, 5.0):  # x0 = (p0, v): p0 fitted to step 1's two position rows given v
        M = dec.phi[pos_rows]
        p0 = np.linalg.lstsq(M[:, :1], r[pos_rows] - M[:, 1] * v, rcond=None)[0][0]
        x = np.array([p0, v])
        bad = np.abs(r[obs] - Phi @ x) > 4.0
        assert np.bincount(steps[bad], minlength=11).max() <= 1  # a valid explanation
        fits.append(x)
    assert np.abs(fits[0] - fits[1]).max() >= 5.0


def test_integer_measurements_get_an_honest_status():
    """Y in whole centimetres: noise-free tolerance finds no explanation (said so, not
    ``solver_failed``); a tolerance above the rounding recovers x0 to the rounding."""
    rng = np.random.default_rng(12)
    sysm = random_system(rng, n=4, p=5)
    x0, Y, E = attacked_window(rng, sysm, 10, 2)
    Yi = np.round(100 * Y).astype(np.int64)
    res = SecureDecoder(sysm, horizon=10, method="l0").decode(Yi)
    assert res.status == DecodeStatus.NO_EXPLANATION, res.message
    assert "residual tolerance" in res.message and np.isnan(res.x0).all()
    dec = SecureDecoder(sysm, horizon=10, method="l0", tol=2.0, attack_tol=2.0)
    res = dec.decode(Yi)
    assert res.status == DecodeStatus.OPTIMAL, res.message
    np.testing.assert_array_equal(res.attacked, E != 0)
    keep = (E == 0).ravel()  # the oracle: least squares on the truly clean rows
    oracle = np.linalg.lstsq(dec.phi[keep], Yi.ravel()[keep], rcond=None)[0]
    np.testing.assert_allclose(res.x0, oracle, atol=0.5)
    np.testing.assert_allclose(res.x0 / 100, x0, atol=0.05)


# -- window budget -------------------------------------------------------------------------------
def _budget_brute_force(Phi, r, K, tol):
    """Every x0 with at most K inconsistent rows, by enumerating supports of size K (a clean
    complement determines x0 when its rank is n). Returns the sparsest explanations found."""
    import itertools

    n = Phi.shape[1]
    out = []
    for support in itertools.combinations(range(Phi.shape[0]), K):
        keep = np.ones(Phi.shape[0], dtype=bool)
        keep[list(support)] = False
        x = np.linalg.lstsq(Phi[keep], r[keep], rcond=None)[0]
        if np.abs(Phi[keep] @ x - r[keep]).max() <= tol and np.linalg.matrix_rank(Phi[keep]) == n:
            out.append((int((np.abs(Phi @ x - r) > tol).sum()), x))
    best = min((t for t, _ in out), default=None)
    return [x for t, x in out if t == best]


def test_budget_on_a_tiny_system_agrees_with_a_brute_force_over_supports():
    """n = 2, p = 3, T = 4: Theorem 1 gives q = 1, so any K = 4 attacked entries are
    correctable — condition (iii) checked independently by enumeration — including 2 sensors at
    2 steps, which per-step l0 (q = 1) cannot explain."""
    from secest.analysis import certified_budget, min_support_over_window

    rng = np.random.default_rng(21)
    sysm = random_system(rng, n=2, p=3)
    T = 4
    assert certified_budget(sysm, T) == (1, 4)
    assert min_support_over_window(sysm, T) > 2 * 4  # condition (iii) at K = qT
    dec = SecureDecoder(sysm, horizon=T, method="l0", budget=4)
    per_step = SecureDecoder(sysm, horizon=T, method="l0")
    bursts = 0
    for _ in range(25):
        x0 = rng.normal(size=2)
        Y = (dec.phi @ x0).reshape(T, 3)
        hit = rng.choice(T * 3, size=int(rng.integers(1, 5)), replace=False)
        E = np.zeros(T * 3)
        E[hit] = rng.normal(size=hit.size) * 10
        Ya = Y + E.reshape(T, 3)
        r = Ya.ravel()
        tol = 1e-6 * np.abs(r).max()
        sparsest = _budget_brute_force(dec.phi, r, 4, tol)
        assert len(sparsest) >= 1 and all(np.allclose(x, x0, atol=1e-6) for x in sparsest)
        res = dec.decode(Ya)
        assert res.status == DecodeStatus.OPTIMAL, res.message
        np.testing.assert_allclose(res.x0, x0, atol=1e-8 * max(1.0, np.abs(x0).max()))
        np.testing.assert_array_equal(res.attacked, E.reshape(T, 3) != 0)
        ps = per_step.decode(Ya)
        bursts += (E.reshape(T, 3) != 0).sum(axis=1).max() > 1
        assert not ps.success or np.allclose(ps.x0, x0, atol=1e-6)
    assert bursts >= 5  # the windows include attacks per-step l0 is not built for


def test_budget_beyond_theorem_1_never_claims_a_wrong_x0():
    """K = 7 > qT = 4: two explanations can tie; the decoder says so or gives no estimate,
    and whatever it calls a success is the brute force's unique sparsest explanation."""
    rng = np.random.default_rng(22)
    sysm = random_system(rng, n=2, p=3)
    T = 4
    dec = SecureDecoder(sysm, horizon=T, method="l0", budget=7)
    seen = set()
    for _ in range(12):
        x0 = rng.normal(size=2)
        z = rng.normal(size=2)
        Y = (dec.phi @ x0).reshape(T, 3)
        Yz = (dec.phi @ (x0 + z)).reshape(T, 3)
        hit = rng.choice(T * 3, size=int(rng.integers(5, 8)), replace=False)
        Ya = Y.copy().ravel()
        Ya[hit] = Yz.ravel()[hit]  # these entries tell the story of x0 + z
        res = dec.decode(Ya.reshape(T, 3))
        seen.add(str(res.status))
        assert res.status != DecodeStatus.OPTIMAL, res.message  # nothing certified beyond qT
        assert not res.success
    assert seen <= {"not_unique", "uncertified", "solver_failed"} and len(seen) >= 1


def test_budget_and_q_are_exclusive_and_validated():
    sysm = _two_sensor_system()
    with pytest.raises(InputError, match=r"q and budget are mutually exclusive .* got q=1 and "
                                         r"budget=3"):
        SecureDecoder(sysm, horizon=4, method="l0", q=1, budget=3)
    with pytest.raises(InputError, match=r"budget must be in \[0, 8\]; got 9"):
        SecureDecoder(sysm, horizon=4, method="l0", budget=9)


@pytest.fixture(scope="module")
def burst_windows(bound_setting):
    """Issue 13's setting: bursts of 4 sensors on 23 random steps (K = qT = 92), noise-free."""
    from secest.attacks import burst

    sysm, dec = bound_setting
    rng = np.random.default_rng(23)
    out = []
    for _ in range(20):
        x0 = rng.normal(size=10)
        Y = (dec.phi @ x0).reshape(46, 5)
        a = burst(46, 5, 4, 100 * np.abs(Y).max(), n_bursts=23, rng=rng)
        out.append((x0, a.apply(Y), a.mask))
    return out


def test_budget_recovers_bursts_at_qT_and_per_step_l0_claims_nothing_wrong(bound_setting,
                                                                          burst_windows):
    sysm, per_step = bound_setting
    dec = SecureDecoder(sysm, horizon=46, method="l0", budget=92)
    fast = SecureDecoder(sysm, horizon=46, method="fast")
    exact = fast_exact = 0
    for x0, Y, mask in burst_windows:
        res = dec.decode(Y)
        ok = res.success and np.allclose(res.x0, x0, atol=1e-6 * np.linalg.norm(x0))
        exact += ok
        assert ok or not res.success, res.message  # never a wrong x0 with success
        if ok:
            np.testing.assert_array_equal(res.attacked, mask)
        ps = per_step.decode(Y)
        assert ps.status == DecodeStatus.NO_EXPLANATION, ps.message  # > 2 per step at bursts
        f = fast.decode(Y)
        fast_exact += f.success and np.allclose(f.x0, x0, atol=1e-6 * np.linalg.norm(x0))
    assert exact >= 19
    assert fast_exact < exact  # l1 is not enough for bursts (issue 13: about half)


def test_budget_adversary_is_recovered_or_honestly_not_found(bound_setting):
    from secest.attacks import budget_adversary

    sysm, _ = bound_setting
    dec = SecureDecoder(sysm, horizon=46, method="l0", budget=92)
    rng = np.random.default_rng(24)
    statuses = set()
    for _ in range(4):
        x0 = rng.normal(size=10)
        Y = (dec.phi @ x0).reshape(46, 5)
        a = budget_adversary(sysm, 46, 92, max_per_step=4, z=rng.normal(size=10))
        res = dec.decode(a.apply(Y))
        statuses.add(str(res.status))
        if res.success:
            np.testing.assert_allclose(res.x0, x0, atol=1e-6 * np.linalg.norm(x0))
        else:
            assert res.status == DecodeStatus.SOLVER_FAILED and "not exhaustive" in res.message


def test_streaming_budget_warm_starts_from_the_propagated_x0(bound_setting):
    """52 steps, bursts of 4 sensors on 23 of them: every 46-step window holds at most 92
    attacked entries; after the first window the propagated x0 is the answer (path l0-guess)."""
    from secest.attacks import burst

    sysm, _ = bound_setting
    rng = np.random.default_rng(25)
    x = rng.normal(size=10)
    X = [x]
    for _ in range(51):
        X.append(sysm.A @ X[-1])
    Y = np.array(X) @ sysm.C.T
    Ya = burst(52, 5, 4, 100 * np.abs(Y).max(), n_bursts=23, rng=rng).apply(Y)
    stream = StreamingDecoder(sysm, horizon=46, method="l0", budget=92)
    results = [stream.update(y) for y in Ya]
    paths = []
    for k, res in enumerate(results[45:]):
        assert res.success, res.message
        np.testing.assert_allclose(res.x0, X[k], atol=1e-6 * np.linalg.norm(X[k]))
        paths.append(res.path)
    assert paths[0] != "l0-guess" and set(paths[1:]) == {"l0-guess"}


def test_certified_budget_follows_theorem_1s_horizons(bound_setting):
    from secest.analysis import analyze, certified_budget, theorem1_horizon

    sysm, _ = bound_setting
    rep = analyze(sysm)
    h1, h2 = (theorem1_horizon(rep.supports, 5, q) for q in (1, 2))
    assert certified_budget(sysm, h1 - 1) is None
    assert certified_budget(sysm, h1) == (1, h1)
    assert certified_budget(sysm, h2 - 1) == (1, h2 - 1)
    assert certified_budget(sysm, h2) == (2, 2 * h2) and h2 == 46
    complex_eigs = LTISystem(np.array([[0.5, -0.5], [0.5, 0.5]]), np.ones((5, 2)))
    assert certified_budget(complex_eigs, 40) is None  # Theorem 1 does not apply


def test_analyze_states_the_budget_form_of_the_guarantee(capsys):
    """The toy model at q = 1 (T = 6): K = 6 entries anywhere in the window, and condition (iii)
    checked by enumeration — every z ≠ 0 has |supp(Φz)| > 2K."""
    import json
    from pathlib import Path

    from secest.analysis import min_support_over_window
    from secest.cli import main
    from secest.io import load_model

    toy = Path(__file__).resolve().parents[1] / "examples" / "toy_model.toml"
    assert main(["analyze", str(toy), "--q", "1", "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["budget"] == {"horizon": 6, "q": 1, "K": 6}
    assert min_support_over_window(load_model(toy), 6) > 2 * data["budget"]["K"]
    assert main(["analyze", str(toy)]) == 0
    assert ("window budget:  any K = q*T = 32 attacked entries in T=16 steps"
            in capsys.readouterr().out)


def test_with_a_noise_tolerance_none_found_is_not_called_none_exists():
    """With a user ``tol`` the level search fits candidate clean sets by least squares and can
    miss an explanation: on these noisy quadrotor windows the stream's warm start finds an
    ``x0`` that keeps all but q rows a step within tol (checked here row by row), and the cold
    decode of the same window must not answer ``no_explanation`` (it says ``solver_failed``)
    nor a success with an ``x0`` that is no explanation."""
    from secest.design import design_secure_gain
    from secest.models import quadrotor

    quad = quadrotor()
    sensors = ("p_x", "p_y", "p_z", "theta_x", "theta_y")
    design = design_secure_gain(quad.open_loop(*sensors), Q=quad.Q, R=quad.R, n_starts=1)
    system = LTISystem(design.A_closed, quad.measure(*sensors))
    T, q, tol = 46, 2, 0.04
    rng = np.random.default_rng(5)
    x, rows = rng.normal(size=system.n_states), []
    for k in range(80):
        y = system.C @ x + 0.01 * rng.normal(size=system.n_sensors)
        y[[(k // 20) % 5, (k // 20 + 2) % 5]] += 5.0 * rng.normal(size=2)
        rows.append(y)
        x = system.A @ x
    Y = np.array(rows)
    stream = StreamingDecoder(system, T, method="l0", q=q, tol=tol)
    cold = SecureDecoder(system, T, method="l0", q=q, tol=tol)
    Phi = cold.full.window.Phi

    def explains(x0, W):
        return (np.abs(W.ravel() - Phi @ x0) > tol).reshape(T, -1).sum(axis=1).max() <= q

    missed = 0
    for k, y in enumerate(Y):
        s = stream.update(y)
        if s is None:
            continue
        W = Y[k - T + 1: k + 1]
        c = cold.decode(W)
        if s.success and explains(s.x0, W):  # an explanation exists
            assert c.status != DecodeStatus.NO_EXPLANATION, (k, c.message)
            assert not c.success or explains(c.x0, W), k
            missed += not c.success
    assert missed >= 1  # the case the status is about occurs on these windows
