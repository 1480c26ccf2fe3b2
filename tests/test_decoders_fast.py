"""The fast exact path (``method="fast"``): same optimum as HiGHS, certified, batched, fallback.

Every answer is compared with ``lad`` (HiGHS on the LAD dual, itself tested against the paper's
QR form and an independent LP in test_decoders.py): objectives equal to tolerance, and ``x0``
equal to the truth where the optimum is the true attack (then the optimum is unique).
"""

import importlib.util
import os
from pathlib import Path

import numpy as np
import pytest
from hypothesis import assume, given
from hypothesis import strategies as st
from scipy.optimize import linprog

from secest import DecodeStatus, InputError, SecureDecoder
from secest.decoders import _lad_numpy, certify_l1
from secest.decoders.base import Window
from secest.decoders.certificate import certify_l1_many
from secest.decoders.fast import FastLAD

from .helpers import attacked_window, attacked_windows, random_system

HAVE_NUMBA = importlib.util.find_spec("numba") is not None
ENGINES = ["numpy", pytest.param("numba", marks=pytest.mark.skipif(
    not HAVE_NUMBA, reason="numba not installed (optional extra secest[fast])"))]
FAST_PATHS = {"fast-predict", "fast-simplex"}


def _is_truth(res, E):
    """The optimum is the true attack: its objective is not above ‖E‖₁."""
    return res.objective >= np.abs(E).sum() * (1 - 1e-9)


@pytest.mark.parametrize("engine", ENGINES)
@given(seed=st.integers(0, 2**32 - 1), q=st.integers(0, 3), T=st.sampled_from([8, 16]),
       n=st.sampled_from([4, 10]), scale=st.sampled_from([1.0, 1e2, 1e4]))
def test_fast_reaches_the_highs_optimum_inside_and_outside_the_bound(engine, seed, q, T, n, scale):
    rng = np.random.default_rng(seed)
    sys = random_system(rng, n=n, p=5)
    assume(np.linalg.matrix_rank(sys.observability(T)) == n)  # not a silent pass
    x0, Y, E = attacked_window(rng, sys, T, q, scale=scale)
    res = SecureDecoder(sys, T, method="fast", engine=engine).decode(Y)
    ref = SecureDecoder(sys, T, method="lad").decode(Y)
    assert res.success and res.status == DecodeStatus.OPTIMAL
    # zero attack: both objectives are rounding, judged against the data's scale
    assert res.objective == pytest.approx(ref.objective, rel=1e-7, abs=1e-9 * np.abs(Y).sum())
    assert res.path in FAST_PATHS | {"highs-fallback"}
    if _is_truth(res, E):
        np.testing.assert_allclose(res.x0, x0, rtol=1e-6, atol=1e-6 * np.abs(x0).max())


@pytest.mark.parametrize("engine", ENGINES)
def test_paper_setting_every_window_is_the_certified_optimum(engine):
    """n = 10, p = 5, T = 46, two sensors attacked per step, the pair changing every step."""
    rng = np.random.default_rng(2016)
    sys = random_system(rng, n=10, p=5)
    T = 46
    dec = SecureDecoder(sys, T, method="fast", engine=engine)
    ref = SecureDecoder(sys, T, method="lad")
    windows = [attacked_window(rng, sys, T, 2) for _ in range(12)]
    paths = set()
    truths = 0
    for x0, Y, E in windows:
        res = dec.decode(Y)
        assert res.status == DecodeStatus.OPTIMAL
        assert res.objective == pytest.approx(ref.decode(Y).objective, rel=1e-7)
        paths.add(res.path)
        if _is_truth(res, E):
            truths += 1
            np.testing.assert_allclose(res.x0, x0, rtol=1e-6, atol=1e-6)
    assert truths == 5  # 5 of these 12 windows have the true attack as their l1 optimum
    # both a degenerate exact fit (prediction) and a generic vertex (simplex) occur here
    assert paths <= FAST_PATHS | {"highs-fallback"}
    assert "fast-predict" in paths and "fast-simplex" in paths


def test_degenerate_exact_fit_is_certified_by_the_prediction():
    """A sparse true attack: far more than n rows fit exactly; the min-norm dual certifies it."""
    rng = np.random.default_rng(7)
    sys = random_system(rng, n=6, p=5)
    T = 16
    x0, Y, E = attacked_window(rng, sys, T, 1)
    Phi = sys.observability(T)
    col_scale = np.abs(Phi).sum(0).max()
    pert = _lad_numpy.PERTURB_RTOL * _lad_numpy.perturbation(Phi.shape[0])
    sol = _lad_numpy.solve_window(Phi, Y.ravel(), pert, col_scale, x_guess=x0)
    assert sol is not None and sol.code == _lad_numpy.PREDICTED and sol.pivots == 0
    assert int((np.abs(sol.attack) < 1e-9).sum()) > sys.n_states  # degenerate
    np.testing.assert_allclose(sol.x0, x0, atol=1e-9)
    assert certify_l1(Phi, Y.ravel(), sol.x0, sol.attack, sol.w).ok


@pytest.mark.parametrize("engine", ENGINES)
def test_decode_many_equals_decode_per_window(engine):
    rng = np.random.default_rng(11)
    sys = random_system(rng, n=8, p=5)
    T = 20
    data = [attacked_window(rng, sys, T, q) for q in (0, 1, 2, 3) for _ in range(5)]
    Ys = np.array([Y for _, Y, _ in data])
    Ys[3, 5, 1] = np.nan  # a window with a missing entry goes through the single path
    dec = SecureDecoder(sys, T, method="fast", engine=engine)
    batch = dec.decode_many(Ys)
    assert batch.x0.shape == (20, 8) and batch.attack.shape == (20, T, 5)
    assert batch.objective.shape == (20,) and batch.success.all()
    ref = SecureDecoder(sys, T, method="lad")
    truths = 0
    for i, Y in enumerate(Ys):
        one = dec.decode(Y)
        assert batch.objective[i] == pytest.approx(ref.decode(Y).objective, rel=1e-7)
        assert batch.objective[i] == pytest.approx(one.objective, rel=1e-7)
        assert batch.status[i] == DecodeStatus.OPTIMAL
        assert batch.path[i] in FAST_PATHS | {"highs-fallback"}
        np.testing.assert_array_equal(batch.attacked[i], one.attacked)
        if _is_truth(one, data[i][2]):
            truths += 1
            np.testing.assert_allclose(batch.x0[i], data[i][0], rtol=1e-6, atol=1e-6)
    assert truths == 8  # q = 0, 1 (and two windows of q = 2) have the true attack as optimum
    assert batch.attack[3, 5, 1] == 0.0 and np.isfinite(batch.x0).all()


def test_numpy_batch_equals_numba_batch_and_single():
    rng = np.random.default_rng(3)
    sys = random_system(rng, n=10, p=5)
    T = 30
    Phi = sys.observability(T)
    R = np.array([attacked_window(rng, sys, T, 2)[1].ravel() for _ in range(15)])
    win = Window(Phi, np.arange(Phi.shape[0]), T, 5)
    a = FastLAD(win, engine="numpy").solve_batch(R)
    b = [FastLAD(win, engine="numpy").solve(r) for r in R]
    np.testing.assert_allclose(np.abs(a.attack).sum(1), [np.abs(s.attack).sum() for s in b],
                               rtol=1e-8)
    if HAVE_NUMBA:
        c = FastLAD(win, engine="numba").solve_batch(R)
        np.testing.assert_allclose(np.abs(c.attack).sum(1), np.abs(a.attack).sum(1), rtol=1e-8)


def test_fallback_to_highs_is_taken_and_reported(monkeypatch):
    """When the fast path cannot certify, HiGHS answers and the result says so."""
    rng = np.random.default_rng(5)
    sys = random_system(rng, n=6, p=5)
    T = 12
    _, Y, _ = attacked_window(rng, sys, T, 3)
    # the numpy fast path never certifies, for one window or a batch
    monkeypatch.setattr(_lad_numpy, "solve_window", lambda *a, **k: None)
    dec = SecureDecoder(sys, T, method="fast", engine="numpy")
    res = dec.decode(Y)
    assert res.path == "highs-fallback" and res.status == DecodeStatus.OPTIMAL
    assert res.objective == pytest.approx(SecureDecoder(sys, T, method="lad").decode(Y).objective)
    batch = dec.decode_many(np.array([Y, Y]))
    assert batch.path == ("highs-fallback", "highs-fallback") and batch.success.all()


def test_fallback_when_the_pivot_limit_is_hit():
    """No pivots allowed and no IRLS: generic-vertex windows must go to HiGHS, still optimal."""
    rng = np.random.default_rng(8)
    sys = random_system(rng, n=6, p=5)
    T = 12
    dec = SecureDecoder(sys, T, method="fast", engine="numpy", max_pivots=0, irls_iters=0)
    ref = SecureDecoder(sys, T, method="lad")
    paths = []
    for _ in range(8):
        _, Y, _ = attacked_window(rng, sys, T, 3)
        res = dec.decode(Y)
        paths.append(res.path)
        assert res.objective == pytest.approx(ref.decode(Y).objective, rel=1e-7)
    assert "highs-fallback" in paths


def test_batched_certificate_matches_certify_l1():
    rng = np.random.default_rng(1)
    Phi = rng.normal(size=(30, 4))
    R = rng.normal(size=(6, 30))
    X = rng.normal(size=(6, 4))
    W = rng.uniform(-1.2, 1.2, size=(6, 30))
    E = R - X @ Phi.T
    E[2] += 1e-3
    ok, gap = certify_l1_many(Phi, R, X, E, W)
    for i in range(6):
        c = certify_l1(Phi, R[i], X[i], E[i], W[i])
        assert ok[i] == c.ok and gap[i] == pytest.approx(c.gap)


@pytest.mark.skipif(not HAVE_NUMBA, reason="numba not installed")
def test_numba_certificate_figures_match_certify_l1():
    from secest.decoders import _fast_numba as k

    rng = np.random.default_rng(2)
    Phi = rng.normal(size=(40, 5))
    PhiT = np.ascontiguousarray(Phi.T)
    col_scale = float(np.abs(Phi).sum(0).max())
    for i in range(6):
        r, x, w = rng.normal(size=40), rng.normal(size=5), rng.uniform(-1.1, 1.1, 40)
        if i % 2:  # a feasible witness with a small gap: the verdict must agree both ways
            w = np.clip(w, -1, 1)
            w -= Phi @ np.linalg.lstsq(Phi, w, rcond=None)[0]
            w /= np.abs(w).max()
        c = certify_l1(Phi, r, x, r - Phi @ x, w)
        attack, out, dual = np.empty(40), np.empty(6), np.empty(5)
        ok = k._figures_ok(PhiT, r, x, w, col_scale, attack, out, 1e-7, dual)
        np.testing.assert_allclose(out[1:4], [c.dual_infeasibility, c.bound_violation, c.gap],
                                   rtol=1e-9, atol=1e-15)
        assert ok == (max(c.dual_infeasibility, c.bound_violation, c.gap) <= 1e-7)
        np.testing.assert_allclose(attack, r - Phi @ x, rtol=1e-12, atol=1e-12)
        assert out[4] == pytest.approx(np.abs(r - Phi @ x).sum())
        assert out[5] == pytest.approx(np.abs(r).max())


def test_witness_farkas_exit_changes_no_verdict(monkeypatch):
    """The witness search stops at an iterate proving no witness exists (hᵀλ > ‖Φ_Z λ‖₁): on
    windows whose true-state fit is and is not the l1 optimum, the verdict and the refitted
    ``x`` are those of the search without that exit; HiGHS checks the verdict both ways (a
    witness found is feasible, none found is infeasible) on every window: the damped Newton
    search misses no witness that exists (the undamped one missed one in these 16); both
    kinds occur. With numba the kernel's path (predicted or not) agrees."""
    rng = np.random.default_rng(5)
    sys = random_system(rng, n=10, p=5)
    T = 30
    Phi = sys.observability(T)
    col_scale = np.abs(Phi).sum(0).max()
    win = Window(Phi, np.arange(T * 5), T, 5)
    verdicts = []
    farkas = 0
    for i in range(16):
        x0, Y, _ = attacked_window(rng, sys, T, 2 if i % 4 else 1)
        r = Y.ravel()
        res = r - Phi @ x0
        ztol = _lad_numpy.ZERO_RTOL * np.abs(r).max()
        got = _lad_numpy.witness(Phi, r, x0.copy(), res.copy(), ztol, _lad_numpy.NEWTON_ITERS,
                                 col_scale)
        with monkeypatch.context() as mp:
            mp.setattr(_lad_numpy, "FARKAS_RTOL", np.inf)  # the exit disabled
            ref = _lad_numpy.witness(Phi, r, x0.copy(), res.copy(), ztol,
                                     _lad_numpy.NEWTON_ITERS, col_scale)
        found = got[2] is not None
        assert found == (ref[2] is not None)
        np.testing.assert_allclose(got[0], ref[0], rtol=1e-12, atol=1e-12)
        Z = np.abs(res) <= ztol
        h = -(Phi[~Z].T @ np.sign(res[~Z]))
        lp = linprog(np.zeros(Z.sum()), A_eq=Phi[Z].T, b_eq=h, bounds=(-1, 1), method="highs")
        assert lp.status in (0, 2)  # feasible or infeasible, never a solver failure
        assert (lp.status == 0) == found
        if got[4] is not None:  # the exit's proof, checked here: hᵀλ > ‖Φ_Z λ‖₁ on its Z
            lam, Zf = got[4]
            assert not found and np.array_equal(Zf, Z)
            assert h @ lam > np.abs(Phi[Z] @ lam).sum() * (1 + 1e-9)
            score = _lad_numpy.farkas_score(Phi, got[4], _lad_numpy.inverse_row_norms(Phi))
            want = np.abs(Phi[Z] @ lam) / np.linalg.norm(Phi[Z], axis=1)
            np.testing.assert_allclose(score[Z], want, rtol=1e-9, atol=1e-12 * want.max())
            assert np.isinf(score[~Z]).all()
            farkas += 1
        if HAVE_NUMBA:
            fb = FastLAD(win, engine="numba").solve_fast(r, x0, None)
            assert fb is not None and (fb.code == _lad_numpy.PREDICTED) == found
        verdicts.append(found)
    assert any(verdicts) and not all(verdicts)
    assert farkas > 0


def test_next_rows_shifts_the_basis_one_step():
    """Rows of step k+1 in the next window are rows of step k here: ``b − p``; step 0 leaves
    (rows 0 and 4 of a window of 4 steps of 5 rows); the entering step's rows are not
    candidates."""
    got = _lad_numpy.next_rows(np.array([12, 0, 7, 4, 5]), 5)
    assert got.tolist() == [7, 2, 0]


@pytest.mark.parametrize("engine", ENGINES)
def test_pick_basis_takes_the_candidates_first_by_score(engine):
    """The candidates (duplicates, −1 and out-of-range entries ignored) by increasing score,
    ties by index, then every row by score; dependent rows skipped. The compiled pick is the
    numpy one."""
    rng = np.random.default_rng(8)
    Phi = rng.normal(size=(40, 6))
    Phi[5] = 2 * Phi[3]  # dependent on row 3
    score = rng.uniform(size=40)
    score[[3, 5, 9]] = 0.25  # a tie: by index
    pref = np.array([9, -1, 5, 40, 3, 9, 30], np.int64)
    want = [3, 9, 30] if score[30] > 0.25 else [30, 3, 9]
    rest = [int(i) for i in np.argsort(score, kind="stable") if i not in (3, 5, 9, 30)]
    want = want + rest[:3]
    if engine == "numpy":
        got = _lad_numpy.pick_basis(Phi, score, pref)
    else:
        from secest.decoders import _fast_numba
        got = np.empty(6, np.int64)
        assert _fast_numba._pick_basis(Phi, score, pref, got)
    assert list(got) == want
    # no candidates: the score order alone (row 5 is skipped as dependent if reached)
    plain = [int(i) for i in np.argsort(score, kind="stable") if i != 5][:6]
    assert list(_lad_numpy.pick_basis(Phi, score)) == plain


@pytest.mark.skipif(not HAVE_NUMBA, reason="numba not installed")
@given(seed=st.integers(0, 2**32 - 1), m=st.sampled_from([12, 60, 230]),
       rank=st.sampled_from([3, 10]), ties=st.booleans(), infs=st.floats(0.0, 0.9),
       nans=st.sampled_from([0, 1, 5]), spread=st.sampled_from([0.0, 6.0]))
def test_compiled_pick_takes_the_rows_a_stable_sort_would(seed, m, rank, ties, infs, nans,
                                                          spread):
    """The compiled pick (its sorted order made a value range at a time) against the numpy
    pick (a stable argsort): the same rows, with ties, infinite scores (the Farkas score's rows
    off the exact fit), NaN scores (past the candidates), scores over many decades, dependent
    rows (Φ of rank ``rank`` < n when 3) and candidates first."""
    from secest.decoders import _fast_numba

    rng = np.random.default_rng(seed)
    n = 10
    Phi = rng.normal(size=(m, rank)) @ rng.normal(size=(rank, n))
    Phi += 1e-3 * rng.normal(size=(m, n)) * (rng.uniform(size=(m, 1)) < 0.5)
    score = rng.uniform(size=m) * 10.0 ** rng.uniform(-spread, spread, size=m)
    if ties:
        score = np.round(score, 1)
    score[rng.uniform(size=m) < infs] = np.inf
    score[rng.choice(m, size=min(nans, m), replace=False)] = np.nan
    # candidates with a score (a NaN among them is ordered differently by the two engines'
    # candidate sorts; the kernels' scores are never NaN)
    pref = rng.choice(np.flatnonzero(~np.isnan(score)), size=int(rng.integers(0, 15)))
    want = _lad_numpy.pick_basis(Phi, score, pref)
    got = np.empty(n, np.int64)
    ok = _fast_numba._pick_basis(Phi, score, pref.astype(np.int64), got)
    assert ok == (want is not None)
    if ok:
        assert list(got) == list(want)


@pytest.mark.skipif(not HAVE_NUMBA, reason="numba not installed")
def test_numba_kernel_is_the_numpy_algorithm_compiled():
    """Window by window the two engines take the same path, pivot as often, end on the same
    basis and answer the same x0 (cold IRLS starts, propagated guesses and simplex starts)."""
    rng = np.random.default_rng(21)
    sys = random_system(rng, n=10, p=5)
    T = 30
    win = Window(sys.observability(T), np.arange(T * 5), T, 5)
    a, b = FastLAD(win, engine="numpy"), FastLAD(win, engine="numba")
    x = rng.normal(size=10)
    same = 0
    kinds = set()
    for i in range(24):
        _, Y, _ = attacked_window(rng, sys, T, 2 if i % 3 else 1, x0=x)
        r = Y.ravel()
        guess = alt = None
        if i % 4 == 1:
            guess = x + 1e-3 * rng.normal(size=10)  # near: snapped to a vertex
        elif i % 4 == 2:
            guess = x  # the exact fit
        elif i % 4 == 3:
            alt = x + 1e-2 * rng.normal(size=10)
        pref = rng.choice(T * 5, size=12) if i % 2 else None  # candidate rows for the start
        fa, fb = a.solve_fast(r, guess, alt, pref), b.solve_fast(r, guess, alt, pref)
        assert (fa is None) == (fb is None)
        if fa is None:
            continue
        kinds.add(fa.code)
        same += (fa.code, fa.pivots, fa.zeros) == (fb.code, fb.pivots, fb.zeros)
        np.testing.assert_allclose(fa.x0, fb.x0, rtol=1e-9, atol=1e-9 * np.abs(fa.x0).max())
        np.testing.assert_allclose(fa.figures[1:4] <= 1e-7, True)
        if fa.basis is not None and (fa.code, fa.pivots) == (fb.code, fb.pivots):
            assert sorted(fa.basis) == sorted(fb.basis)
    assert kinds == {_lad_numpy.PREDICTED, _lad_numpy.SIMPLEX}
    assert same >= 22  # rounding may tip a tie in pricing once in a while, not the algorithm


@pytest.mark.parametrize("engine", ENGINES)
def test_a_guess_that_fits_no_vertex_is_snapped_to_the_simplex_start_near_x_alt(engine):
    """With ``x_alt`` given and a guess that is not an exact fit, the one pick that snaps the
    guess is the rows nearest ``x_alt``, and a simplex that follows starts from them: its
    pivots are those of the dual simplex from ``pick_basis`` by ``x_alt``'s distances (run
    here on its own), not those from the guess's rows (which differ on some of these windows:
    a kernel that snapped by the guess and kept that start would fail); the answer is HiGHS's
    optimum."""
    rng = np.random.default_rng(8)
    sys = random_system(rng, n=10, p=5)
    T = 30
    Phi = sys.observability(T)
    win = Window(Phi, np.arange(T * 5), T, 5)
    fast = FastLAD(win, engine=engine)
    pert = _lad_numpy.PERTURB_RTOL * _lad_numpy.perturbation(T * 5)
    rinv = _lad_numpy.inverse_row_norms(Phi)
    simplex = differ = 0
    for _ in range(12):
        x0, Y, _ = attacked_window(rng, sys, T, 2)
        r = Y.ravel()
        guess = x0 + 1e-3 * rng.normal(size=10)  # near the truth, fits none of its rows
        alt = x0 + rng.normal(size=10)  # a vertex of another window, propagated
        pref = rng.choice(T * 5, size=8)
        fs = fast.solve_fast(r, guess, alt, pref)
        assert fs is not None
        assert fs.x0 is not None and np.abs(fs.attack).sum() == pytest.approx(
            SecureDecoder(sys, T, method="lad").decode(Y).objective, rel=1e-8)
        if fs.code != _lad_numpy.SIMPLEX:
            continue
        simplex += 1
        runs = []
        for point in (alt, guess):
            start = _lad_numpy.pick_basis(Phi, _lad_numpy.fit_score(r - Phi @ point, rinv), pref)
            runs.append(_lad_numpy.dual_simplex(Phi, r, pert, start,
                                                _lad_numpy.DEFAULT_MAX_PIVOTS)[1])
        assert fs.pivots == runs[0]
        differ += runs[0] != runs[1]
    assert simplex >= 6 and differ >= 1


def _ratio_test_by_sorting(alpha, u, res, slack):
    """The long step as the numpy engine states it: the candidates' breakpoints stably sorted,
    weights summed in that order; (entering row, its breakpoint, the rows passed)."""
    cand = np.flatnonzero(u * alpha > 0.0)
    t = np.maximum(res[cand] / alpha[cand], 0.0)
    order = np.argsort(t, kind="stable")
    cum = np.cumsum(2.0 * np.abs(alpha[cand[order]]))
    k = int(np.searchsorted(cum, slack, side="left"))
    if k >= cand.size:
        return -1, 0.0, set()
    return int(cand[order[k]]), float(t[order[k]]), set(cand[order[:k]].tolist())


@pytest.mark.skipif(not HAVE_NUMBA, reason="numba not installed")
@given(seed=st.integers(0, 2**32 - 1), m=st.sampled_from([3, 12, 60, 230]),
       ties=st.sampled_from([0, 2, 8]), zeros=st.floats(0.0, 0.6),
       share=st.sampled_from([1e-3, 0.05, 0.3, 0.9, 1.5]))
def test_compiled_long_step_enters_the_row_a_sort_would(seed, m, ties, zeros, share):
    """The compiled ratio test (a bisection over vectorised passes, no sort) against a stable
    sort and running sum: the same entering row and breakpoint, the same rows passed — with
    ties (breakpoints rounded to ``ties`` digits), zero breakpoints (a degenerate vertex), basis
    rows (u = 0), breakpoints spread over many decades, and a slack that no weight reaches."""
    from secest.decoders._numba_simplex import _long_step

    rng = np.random.default_rng(seed)
    alpha = rng.normal(size=m) * 10.0 ** rng.uniform(-3, 3, size=m)
    u = rng.choice([-1.0, 1.0, 0.0], size=m, p=[0.45, 0.45, 0.1])
    t = 10.0 ** rng.uniform(-6, 6, size=m)
    if ties:
        t = np.round(rng.uniform(0, 1, size=m), ties // 4 + 1)  # few distinct values
    t[rng.uniform(size=m) < zeros] = 0.0
    res = t * alpha * np.sign(u * alpha)  # dual feasible: res·u ≥ 0, breakpoint t on a candidate
    res[u == 0.0] = 0.0
    cand = u * alpha > 0.0
    slack = share * 2.0 * np.abs(alpha[cand]).sum()
    want = _ratio_test_by_sorting(alpha, u, res, slack)
    flips = np.empty(m, np.int64)
    q, tq, F = _long_step(alpha, u, res, slack, np.empty(m), np.empty(m), np.empty(m, np.int64),
                          flips)
    if want[0] < 0:
        assert q < 0
        return
    assert (q, tq) == want[:2]
    assert set(flips[:F].tolist()) == want[2] and F == len(want[2])


@pytest.mark.skipif(not HAVE_NUMBA, reason="numba not installed")
def test_batch_threads_order_and_shift_guess_agree():
    """Consecutive windows (the shift guess), shuffled ones (cold starts) and 2 threads agree."""
    rng = np.random.default_rng(12)
    sys = random_system(rng, n=10, p=5)
    T = 46
    x = rng.normal(size=10)
    Y = np.empty((T + 40, 5))
    for k in range(T + 40):
        y = sys.C @ x
        idx = rng.choice(5, size=2, replace=False)
        y[idx] += rng.normal(size=2) * 100 * (1 + np.abs(y).max())
        Y[k], x = y, sys.A @ x
    W = np.array([Y[i : i + T] for i in range(40)])
    ref = SecureDecoder(sys, T, method="lad")
    want = np.array([ref.decode(w).objective for w in W])
    one = SecureDecoder(sys, T, method="fast", engine="numba").decode_many(W)
    two = SecureDecoder(sys, T, method="fast", engine="numba", threads=2).decode_many(W)
    perm = rng.permutation(40)
    shuf = SecureDecoder(sys, T, method="fast", engine="numba").decode_many(W[perm])
    for batch, order in ((one, slice(None)), (two, slice(None)), (shuf, perm)):
        np.testing.assert_allclose(batch.objective, want[order], rtol=1e-7)
        assert all(st == DecodeStatus.OPTIMAL for st in batch.status)
        assert set(batch.path) <= FAST_PATHS | {"highs-fallback"}
    # consecutive windows find the exact fits by the shift guess, not by IRLS
    assert one.path.count("fast-predict") >= shuf.path.count("fast-predict")


@pytest.mark.skipif(not HAVE_NUMBA, reason="numba not installed")
def test_one_decoder_on_two_python_threads_gives_each_batch_its_own_answer():
    """The compiled batch releases the GIL, so its scratch must be its own: one decoder shared
    by two threads decoding different batches at once gives, every time, the answers it gives
    each batch alone (a workspace shared between runs would mix the two)."""
    import threading

    from secest.decoders import _fast_numba

    repeats = 25  # a buffer shared between runs shows in most of them, not every one
    # nogil is what lets the threads run at once: the batch kernels must keep it
    assert _fast_numba.batch_kernel.targetoptions.get("nogil") is True
    assert _fast_numba.batch_kernel_parallel.targetoptions.get("nogil") is True
    rng = np.random.default_rng(5)
    sys = random_system(rng, n=10, p=5)
    T = 46
    dec = SecureDecoder(sys, T, method="fast", engine="numba")
    batches = [attacked_windows(rng, sys, T, 60) for _ in range(2)]
    alone = [dec.decode_many(W) for W in batches]
    got = [[], []]
    start = threading.Barrier(2)

    def run(i):
        start.wait()  # both threads decode from the same moment
        for _ in range(repeats):
            got[i].append(dec.decode_many(batches[i]))

    threads = [threading.Thread(target=run, args=(i,)) for i in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    for i in range(2):
        assert len(got[i]) == repeats
        for res in got[i]:
            np.testing.assert_array_equal(res.x0, alone[i].x0)
            np.testing.assert_array_equal(res.attack, alone[i].attack)
            np.testing.assert_array_equal(res.objective, alone[i].objective)
            assert res.path == alone[i].path


def test_one_decoder_on_threads_keeps_its_missing_row_cache():
    """Windows with missing entries go through the decoder's cache of methods by missing pattern
    (Python, between the compiled batches): threads sharing a decoder evict from it at once, and
    one must not pop the oldest key another thread popped already (KeyError, or 'dictionary
    changed size during iteration'). A short switch interval makes the interleaving likely."""
    import sys as _sys
    import threading

    from secest.decoders import secure

    rng = np.random.default_rng(0)
    system = random_system(rng, n=4, p=5)
    T = 8
    dec = SecureDecoder(system, T, method="fast")
    Y = rng.normal(size=(20, T, 5))
    errors = []

    def run(i):
        r = np.random.default_rng(i)
        try:
            for _ in range(150):
                W = Y.copy()
                for k in range(W.shape[0]):
                    W[k, r.integers(T), r.integers(5)] = np.nan
                dec.decode_many(W)
        except Exception as e:  # noqa: BLE001  (any error on a thread is the failure)
            errors.append(repr(e))

    interval = _sys.getswitchinterval()
    _sys.setswitchinterval(1e-6)
    try:
        threads = [threading.Thread(target=run, args=(i,)) for i in range(4)]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
    finally:
        _sys.setswitchinterval(interval)
    assert errors == []
    assert len(dec._by_mask) <= secure._MASK_CACHE_SIZE


@pytest.mark.skipif(not HAVE_NUMBA, reason="numba not installed")
@pytest.mark.parametrize("caller", [None, "ACTIVE"])
def test_numba_pool_starts_asleep_unless_the_caller_chose(monkeypatch, caller):
    """libgomp spins an idle pool thread for milliseconds by default (a core taken from the
    next batch) and reads OMP_WAIT_POLICY once, when numba's pool first launches: the first
    threads=2 batch runs with PASSIVE unless the caller set the variable, and the caller's
    environment is as it was afterwards (no PASSIVE left for child processes)."""
    from secest.decoders import _fast_numba, fast

    seen = []
    real = _fast_numba.batch_kernel_parallel

    def spy(*args):
        seen.append(os.environ.get("OMP_WAIT_POLICY"))
        real(*args)

    monkeypatch.setattr(_fast_numba, "batch_kernel_parallel", spy)
    monkeypatch.setattr(fast, "_POOL_STARTED", False)
    if caller is None:
        monkeypatch.delenv("OMP_WAIT_POLICY", raising=False)
    else:
        monkeypatch.setenv("OMP_WAIT_POLICY", caller)
    rng = np.random.default_rng(2)
    sys = random_system(rng, n=4, p=5)
    W = attacked_windows(rng, sys, 8, 6)
    dec = SecureDecoder(sys, 8, method="fast", engine="numba", threads=2)
    if fast._numba_threads() < 2:
        pytest.skip("numba has one thread here: no parallel batch")
    for _ in range(2):
        dec.decode_many(W)
    assert seen == [caller or "PASSIVE", caller]  # the first launch only
    assert os.environ.get("OMP_WAIT_POLICY") == caller


def test_bad_options_raise():
    sys = random_system(np.random.default_rng(0), n=4, p=5)
    with pytest.raises(InputError, match=r"engine must be one of \['auto', 'numpy', 'numba'\]"):
        SecureDecoder(sys, 8, method="fast", engine="cuda")
    with pytest.raises(InputError, match=r"max_pivots must be in \[0, inf\]; got -1"):
        SecureDecoder(sys, 8, method="fast", max_pivots=-1)
    with pytest.raises(InputError, match=r"threads must be in \[1, inf\]; got 0"):
        SecureDecoder(sys, 8, method="fast", threads=0)
    with pytest.raises(InputError, match="irls_iters must be an integer"):
        SecureDecoder(sys, 8, method="fast", irls_iters=1.5)
    with pytest.raises(InputError, match="takes options"):
        SecureDecoder(sys, 8, method="fast", pivots=3)
    with pytest.raises(InputError, match=r"Ys has 7 rows; expected horizon=8"):
        SecureDecoder(sys, 8, method="fast").decode_many(np.zeros((2, 7, 5)))


def test_fast_is_the_default():
    sys = random_system(np.random.default_rng(0), n=4, p=5)
    assert SecureDecoder(sys, 8).method == "fast"


def test_the_cache_stamp_covers_every_module_the_kernels_import():
    """numba's cache keys a kernel on its own file; the joint stamp must cover every module of
    the package a compiled module imports (their functions are compiled in, their constants
    frozen), or an edit there would leave stale kernels running."""
    import ast
    from pathlib import Path

    from secest.decoders import _numba_cache

    here = Path(_numba_cache.__file__).parent
    missing = set()
    for name in _numba_cache.FILES:
        if name == "_lad_numpy.py":  # the numpy engine: no kernels of its own
            continue
        for node in ast.walk(ast.parse((here / name).read_text())):
            if isinstance(node, ast.ImportFrom) and node.level == 1:
                mods = [node.module] if node.module else [a.name for a in node.names]
                for mod in mods:
                    if mod != "_numba_cache" and f"{mod}.py" not in _numba_cache.FILES:
                        missing.add(f"{name} imports {mod}")
    assert not missing


def test_a_second_copy_of_the_kernels_gets_its_own_joint_stamp(tmp_path):
    """Two checkouts in one process (``bench.profile_simplex --against``): the copy imported
    second must register a joint-stamp locator for its own files; one registration for
    both left the second copy's kernels on numba's per-file stamps, so a kernel whose own file
    was unchanged could load a stale compiled helper."""
    import importlib.util

    from numba.core import caching

    from secest.decoders import _numba_cache

    if not _numba_cache.REGISTERED:
        pytest.skip("this numba keeps its cache locators elsewhere")
    impl = getattr(caching, "CacheImpl", None) or caching._CacheImpl
    before = list(impl._locator_classes)
    src = Path(_numba_cache.__file__)
    (tmp_path / src.name).write_text(src.read_text())
    spec = importlib.util.spec_from_file_location("secest_copy_numba_cache", tmp_path / src.name)
    copy = importlib.util.module_from_spec(spec)
    try:
        spec.loader.exec_module(copy)
        heres = [getattr(c, "secest_here", None) for c in impl._locator_classes]
        assert copy.REGISTERED
        assert tmp_path.resolve() in heres and src.resolve().parent in heres
        # and a file of the copy is the copy's: its locator stamps it, the original's does not
        ours = [c for c in impl._locator_classes if getattr(c, "secest_here", None) is not None]
        py = tmp_path / "_fast_numba.py"
        py.write_text("")
        py = str(py)
        takes = [c.secest_here for c in ours if c.from_function(_numba_cache._stamp, py)]
        assert takes and set(takes) == {tmp_path.resolve()}
    finally:
        impl._locator_classes[:] = before


def test_the_start_pick_scores_a_row_by_the_distance_to_its_hyperplane():
    """``fit_score``: how far x is from the nearest point z with φ_iᵀz = r_i (found here by
    projection, checked to lie on the hyperplane); a zero row scores 0 (no basis takes it)."""
    rng = np.random.default_rng(3)
    Phi = rng.normal(size=(12, 4)) * rng.uniform(1e-3, 10.0, size=(12, 1))
    Phi[7] = 0.0
    r, x = rng.normal(size=12), rng.normal(size=4)
    got = _lad_numpy.fit_score(r - Phi @ x, _lad_numpy.inverse_row_norms(Phi))
    for i in range(12):
        if i == 7:
            assert got[i] == 0.0
            continue
        phi = Phi[i]
        z = x + (r[i] - phi @ x) * phi / (phi @ phi)
        assert phi @ z == pytest.approx(r[i], abs=1e-9 * (1 + abs(r[i])))
        assert got[i] == pytest.approx(np.linalg.norm(z - x), rel=1e-12)
