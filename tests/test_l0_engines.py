"""``method="l0"``'s compiled verification (numba) against its numpy reference and brute force.

The kernels of :mod:`secest.decoders._numba_l0` replace LAPACK's least squares by a Householder
QR and numpy's singular-value rank test by a certified bound; what they decide must be what
numpy decides. Each piece is checked against an independent computation (numpy's ``lstsq``,
singular values, explicit leverages ``diag(Φ (ΦᵀΦ)⁻¹ Φᵀ)``, per-step counts by reshaping),
then the decoder on both engines against a brute force over every support with at most ``q``
attacked sensors per step.
"""

import itertools

import numpy as np
import pytest

from secest import DecodeStatus, LTISystem, SecureDecoder, StreamingDecoder
from secest.decoders.l0 import CERT_RATIO, REFIT_ITERS, REFIT_SCHEDULE

from .helpers import attacked_window, random_system

k = pytest.importorskip("secest.decoders._numba_l0")


def _with_singular_values(rng, rows, sv):
    U = np.linalg.qr(rng.normal(size=(rows, len(sv))))[0]
    V = np.linalg.qr(rng.normal(size=(len(sv), len(sv))))[0]
    return U @ np.diag(sv) @ V.T


def _kernel_lstsq(M, b):
    """The kernel's least squares on all rows of ``M``: (x, certificate, R⁻¹)."""
    m, n = M.shape
    x, R, Rinv = np.empty(n), np.empty((n, n)), np.empty((n, n))
    c = k._lstsq(np.ascontiguousarray(M.T), np.arange(m), m, b, np.empty((n, m)), np.empty(m),
                 R, Rinv, x)
    return x, c, Rinv


@pytest.mark.parametrize("log_ratio", [0.0, -2.0, -5.0, -7.5])
def test_the_qr_least_squares_is_lstsq_and_its_certificate_a_lower_bound(log_ratio):
    rng = np.random.default_rng(int(-log_ratio * 10))
    for rows, n in ((12, 10), (40, 6), (7, 7)):
        sv = np.logspace(0.0, log_ratio, n) * rng.uniform(0.1, 10.0)
        M = _with_singular_values(rng, rows, sv)
        b = rng.normal(size=rows)
        x, c, Rinv = _kernel_lstsq(M, b)
        want = np.linalg.lstsq(M, b, rcond=None)[0]
        np.testing.assert_allclose(x, want, rtol=0, atol=1e-9 * 10.0**-log_ratio
                                   * np.abs(want).max())
        true = sv.min() / sv.max()
        assert true / n * (1 - 1e-9) <= c <= true * (1 + 1e-9)  # within a factor n below
        # the leverages h_j = ‖R⁻ᵀ φ_j‖² are diag(M (MᵀM)⁻¹ Mᵀ)
        h = ((M @ Rinv) ** 2).sum(axis=1)
        np.testing.assert_allclose(h, np.diag(M @ np.linalg.pinv(M)), atol=1e-8)


def test_a_zero_column_gives_no_certificate():
    M = np.random.default_rng(0).normal(size=(8, 3))
    M[:, 1] = 0.0
    assert _kernel_lstsq(M, np.ones(8))[1] == 0.0


def _noisy_setting(seed, n=4, p=5, T=8):
    rng = np.random.default_rng(seed)
    sysm = random_system(rng, n=n, p=p)
    return rng, sysm, SecureDecoder(sysm, T, method="l0", q=2, tol=0.04)


def _near_tol_window(rng, sysm, T, sigma=0.01):
    """Noise plus attacks of a few tol on two sensors a step: rows a refit or the polish may
    call either way, so the windows exercise every branch of both."""
    x0 = rng.normal(size=sysm.n_states)
    Y = (sysm.observability(T) @ x0).reshape(T, -1) + rng.normal(size=(T, sysm.n_sensors)) * sigma
    for s in range(T):
        idx = rng.choice(sysm.n_sensors, size=2, replace=False)
        Y[s, idx] += rng.choice([-1, 1], size=2) * rng.uniform(0.02, 0.3, size=2)
    return x0, Y.ravel()


def _steps_count(clean, T):
    bad = (~clean).reshape(T, -1).sum(axis=1)
    return int(bad.max()), int(bad.sum())


@pytest.mark.parametrize("schedule", [REFIT_SCHEDULE, (1.0,)])
def test_the_compiled_refit_is_the_numpy_refit(schedule):
    rng, sysm, dec = _noisy_setting(1)
    m, T = dec.full, 8
    Phi = m.window.Phi
    sched = np.array(schedule)
    outcomes = set()
    for _ in range(150):
        x0, r = _near_tol_window(rng, sysm, T)
        start = x0 + rng.normal(size=x0.size) * rng.choice([0.0, 0.05, 1.0])
        x, pred, clean, counts = (np.empty(4), np.empty(r.size), np.empty(r.size, bool),
                                  np.empty(2, np.int64))
        code = k.refit(m._PhiT, r, start, 0.04, sched, REFIT_ITERS, CERT_RATIO, m._starts64, x,
                       pred, clean, counts)
        want = m._refit_numpy(start, r, 0.04, schedule)
        outcomes.add(code)
        if want is None:
            assert code == k.NONE
            continue
        assert code == k.OK
        np.testing.assert_array_equal(clean, want.clean)
        np.testing.assert_allclose(x, want.x, rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(pred, Phi @ x, rtol=1e-12, atol=1e-12)
        assert (counts[0], counts[1]) == (want.worst, want.total) == _steps_count(clean, T)
    assert outcomes == {k.OK, k.NONE}  # both branches met


def test_the_compiled_polish_is_the_numpy_polish():
    """Windows with rows attacked by a few tol: the refit calls some of them clean, the polish
    drops them (in a quarter or so of the windows), and both engines drop the same rows."""
    rng, sysm, dec = _noisy_setting(2)
    m, T = dec.full, 8
    polished = 0
    for _ in range(200):
        x0, r = _near_tol_window(rng, sysm, T)
        e = m._refit_numpy(x0, r, 0.04, (1.0,))
        if e is None:
            continue
        want = m._polish_numpy(e, r, 0.04)
        x, pred, clean = e.x.copy(), e.pred.copy(), e.clean.copy()
        counts = np.array([e.worst, e.total], np.int64)
        assert k.polish(m._PhiT, r, 0.04, 3, CERT_RATIO, m._starts64, x, pred, clean,
                        counts) == k.OK
        np.testing.assert_array_equal(clean, want.clean)
        np.testing.assert_allclose(x, want.x, rtol=1e-9, atol=1e-12)
        assert (counts[0], counts[1]) == (want.worst, want.total) == _steps_count(clean, T)
        polished += not np.array_equal(want.clean, e.clean)
    assert polished >= 10


def test_the_fused_guess_is_the_numpy_refit_then_polish():
    """``guess``: the refit of a guess and, within ``polish_within`` per step, its polish (the
    first round on the refit's own factorization) — numpy's ``_refit`` then ``_polish``."""
    rng, sysm, dec = _noisy_setting(4)
    m, T, N = dec.full, 8, 40
    sched = np.array([1.0])
    ran = polished = 0
    for _ in range(200):
        x0, r = _near_tol_window(rng, sysm, T)
        start = x0 + rng.normal(size=x0.size) * rng.choice([0.0, 0.02, 0.5])
        within = int(rng.integers(0, 3))
        out = [a for _ in range(2)
               for a in (np.empty(4), np.empty(N), np.empty(N, bool), np.empty(2, np.int64))]
        code, pcode = k.guess(m._PhiT, r, start, 0.04, sched, REFIT_ITERS, CERT_RATIO,
                              m._starts64, within, 3, *out)
        want = m._refit_numpy(start, r, 0.04, (1.0,))
        if want is None:
            assert (code, pcode) == (k.NONE, k.NONE)
            continue
        assert code == k.OK
        np.testing.assert_array_equal(out[2], want.clean)
        np.testing.assert_allclose(out[0], want.x, rtol=1e-9, atol=1e-12)
        if want.worst > within:
            assert pcode == k.NONE
            continue
        assert pcode == k.OK
        ran += 1
        pol = m._polish_numpy(want, r, 0.04)
        np.testing.assert_array_equal(out[6], pol.clean)
        np.testing.assert_allclose(out[4], pol.x, rtol=1e-9, atol=1e-12)
        assert (out[7][0], out[7][1]) == (pol.worst, pol.total) == _steps_count(out[6], T)
        polished += not np.array_equal(pol.clean, want.clean)
    assert ran >= 30 and polished >= 5


def test_the_fused_guess_factors_again_where_the_refit_did_not_settle(monkeypatch):
    """One refit iteration: the final clean rows are not those of the refit's last stack, so
    the polish must factor them itself (numpy, with the same single iteration, is the
    reference)."""
    import secest.decoders.l0 as l0mod

    monkeypatch.setattr(l0mod, "REFIT_ITERS", 1)
    rng, sysm, dec = _noisy_setting(4)
    m, N = dec.full, 40
    unsettled = 0
    for _ in range(150):
        x0, r = _near_tol_window(rng, sysm, 8)
        start = x0 + rng.normal(size=x0.size) * 0.05
        out = [a for _ in range(2)
               for a in (np.empty(4), np.empty(N), np.empty(N, bool), np.empty(2, np.int64))]
        code, pcode = k.guess(m._PhiT, r, start, 0.04, np.array([1.0]), 1, CERT_RATIO,
                              m._starts64, 2, 3, *out)
        want = m._refit_numpy(start, r, 0.04, (1.0,))
        if want is None or want.worst > 2:
            continue
        pol = m._polish_numpy(want, r, 0.04)
        assert (code, pcode) == (k.OK, k.OK)
        np.testing.assert_array_equal(out[6], pol.clean)
        np.testing.assert_allclose(out[4], pol.x, rtol=1e-9, atol=1e-12)
        first = np.abs(r - m.window.Phi @ start) <= 0.04  # the rows of the one refit
        unsettled += not np.array_equal(first, want.clean)
    assert unsettled >= 10


def _nearly_parallel(eps, rows):
    """Rows (1, 0) and (1, c·ε) for the given c, then (0, 1): the first ones barely see x₂."""
    C = np.array([[1.0, c * eps] for c in rows] + [[0.0, 1.0]])
    return C, LTISystem(np.eye(2) * 0.9, C)


def _kernel_refit(m, r, start, tol):
    out = np.empty(2), np.empty(r.size), np.empty(r.size, bool), np.empty(2, np.int64)
    return k.refit(m._PhiT, r, start, tol, np.array([1.0]), REFIT_ITERS, CERT_RATIO,
                   m._starts64, *out)


def test_a_refit_the_kernel_cannot_certify_is_numpy_s():
    """Rows 0–2 nearly parallel (ε = 2e-9) and row 3 attacked: the refit from a start only rows
    0–2 and 4 fit meets their stack, σ_min/σ_max above RANK_RTOL but its certificate not above
    CERT_RATIO. The kernel hands it back, and the numba engine's refit is numpy's explanation
    (not None: the guess is a valid one)."""
    C, sysm = _nearly_parallel(2e-9, (0.0, 1.0, -1.0))
    C = np.vstack([C, [3.0, 1.0]])
    m = SecureDecoder(LTISystem(sysm.A, C), 1, method="l0", q=1, engine="numba").full
    r = C @ np.array([1.0, 2.0])
    r[3] += 50.0
    start, tol = np.array([1.0, 3.0]), m._tol(r)
    assert _kernel_refit(m, r, start, tol) == k.AMBIGUOUS
    got, want = m._refit(start, r, tol, (1.0,)), m._refit_numpy(start, r, tol, (1.0,))
    assert want is not None
    np.testing.assert_array_equal(got.clean, want.clean)
    np.testing.assert_allclose(got.x, want.x, rtol=1e-12)
    assert (got.worst, got.total) == (want.worst, want.total) == (1, 1)


def test_a_survivor_the_kernel_cannot_certify_is_verified_in_numpy():
    """Rows 0–3 nearly parallel (ε = 4e-9), row 4 attacked, tol = 1e-12: the one level-1 leaf
    without row 4 is rows 0–3, whose stack the kernel cannot certify. The survivor is handed
    back and verified in numpy: the answer is numpy's (the explanation with row 4 attacked),
    not a window without explanation."""
    C, sysm = _nearly_parallel(4e-9, (0.0, 1.0, -1.0, 2.0))
    decs = {e: SecureDecoder(sysm, 1, method="l0", q=1, tol=1e-12, engine=e)
            for e in ("numpy", "numba")}
    r = C @ np.array([1.0, 2.0])
    r[4] += 50.0
    m = decs["numba"].full
    level = m._level(1)
    (leaves,) = level.rows
    alive = np.array([set(c) == {0, 1, 2, 3} for c in leaves])
    out = np.empty(2), np.empty(5), np.empty(5, bool), np.empty(2, np.int64)
    assert k.verify(m._PhiT, r, 1e-12, np.array(REFIT_SCHEDULE), REFIT_ITERS, CERT_RATIO,
                    m._starts64, 1, leaves, alive, *out) == k.AMBIGUOUS
    a, b = (d.full.solve_guess(r, None) for d in (decs["numba"], decs["numpy"]))
    assert (a.status, a.path, a.message) == (b.status, b.path, b.message)
    assert a.status == DecodeStatus.OPTIMAL and a.path == "l0-level1"
    np.testing.assert_allclose(a.x0, b.x0, rtol=1e-12)
    np.testing.assert_allclose(a.x0, [1.0, 2.0], atol=1e-7)
    np.testing.assert_array_equal(np.abs(a.attack) > 1e-12, [False] * 4 + [True])


def test_a_polish_the_kernel_hands_back_is_numpy_s_from_the_explanation_itself(monkeypatch):
    """A kernel that scribbles over its arrays and then hands back: the decoder polishes the
    explanation it had (its own arrays, untouched) in numpy."""
    rng, sysm, dec = _noisy_setting(2)
    m = dec.full

    def scribble(PhiT, r, tol, rounds, cert, starts, x, pred, clean, counts):
        x[:], pred[:], clean[:], counts[:] = 7.0, 7.0, False, 9
        return k.AMBIGUOUS

    monkeypatch.setattr(k, "polish", scribble)
    changed = 0
    for _ in range(60):
        x0, r = _near_tol_window(rng, sysm, 8)
        e = m._refit_numpy(x0, r, 0.04, (1.0,))
        if e is None:
            continue
        want = m._polish_numpy(e, r, 0.04)
        got = m._polish(e, r, 0.04)
        np.testing.assert_array_equal(got.clean, want.clean)
        np.testing.assert_array_equal(got.x, want.x)
        assert (got.worst, got.total) == (want.worst, want.total)
        changed += not np.array_equal(want.clean, e.clean)
    assert changed >= 3


def _brute_force(Phi, r, T, p, q, tol):
    """Every x0 explaining r with at most q rows beyond tol per step, by every clean set of
    p − q sensors per step (least squares on it), with its count of rows beyond tol."""
    found = []
    for clean in itertools.product(itertools.combinations(range(p), p - q), repeat=T):
        rows = [s * p + i for s, c in enumerate(clean) for i in c]
        x = np.linalg.lstsq(Phi[rows], r[rows], rcond=None)[0]
        if np.abs(Phi[rows] @ x - r[rows]).max() <= tol:
            found.append((int((np.abs(r - Phi @ x) > tol).sum()), x))
    return found


@pytest.mark.parametrize("engine", ["numpy", "numba"])
def test_both_engines_give_the_brute_force_s_unique_sparsest_x0(engine):
    """n = 2, p = 5, q = 2, T = 3: every one of the C(5, 3)³ = 1000 clean sets tried."""
    rng = np.random.default_rng(5)
    sysm = random_system(rng, n=2, p=5)
    T = 3
    dec = SecureDecoder(sysm, T, method="l0", q=2, exhaustive=True, engine=engine)
    assert dec.full.engine == engine
    Phi = dec.phi
    verdicts = set()
    for _ in range(12):
        x0, Y, E = attacked_window(rng, sysm, T, rng.integers(0, 3), scale=3.0)
        r = Y.ravel()
        tol = 1e-6 * np.abs(r).max()
        found = _brute_force(Phi, r, T, 5, 2, tol)
        res = dec.decode(Y)
        best = min(t for t, _ in found)
        xs = [x for t, x in found if t == best]
        if all(np.allclose(x, xs[0], atol=1e-6 * np.abs(r).max()) for x in xs):
            assert res.status == DecodeStatus.OPTIMAL, res.message
            np.testing.assert_allclose(res.x0, xs[0], atol=1e-6 * np.abs(r).max())
            assert int(res.attacked.sum()) == best
        else:
            assert res.status == DecodeStatus.NOT_UNIQUE
        verdicts.add(res.status)
    assert DecodeStatus.OPTIMAL in verdicts


@pytest.fixture(scope="module")
def bound_pair():
    rng = np.random.default_rng(2016)
    sysm = random_system(rng, n=10, p=5)
    return sysm, {e: SecureDecoder(sysm, 46, method="l0", engine=e) for e in ("numpy", "numba")}


def test_searched_windows_are_answered_alike_at_the_bound(bound_pair):
    """Cold decodes (every window searches level 2's tree and verifies its survivors)."""
    sysm, decs = bound_pair
    rng = np.random.default_rng(7)
    for _ in range(6):
        x0, Y, E = attacked_window(rng, sysm, 46, 2)
        a, b = decs["numba"].decode(Y), decs["numpy"].decode(Y)
        assert a.status == b.status == DecodeStatus.OPTIMAL
        assert a.path == b.path == "l0-level2"
        np.testing.assert_allclose(a.x0, b.x0, atol=1e-9 * np.abs(x0).max())
        np.testing.assert_allclose(a.x0, x0, atol=1e-8 * np.abs(x0).max())
        np.testing.assert_array_equal(a.attacked, E != 0)


def test_a_level_s_clean_leaf_whose_fit_needs_more_attacks_is_not_that_level_s_answer(bound_pair):
    """One attacked sensor at the steps the level trees search, two at every other step: level
    1 holds clean leaves, whose fit (the true x0) has two inconsistent rows at other steps, so
    it is no level-1 explanation. Both engines must go on to level 2 and answer there."""
    sysm, decs = bound_pair
    rng = np.random.default_rng(9)
    searched = decs["numba"].full._order[:3]
    for _ in range(3):
        x0, Y, E = attacked_window(rng, sysm, 46, 2)
        for step in searched:
            hit = np.flatnonzero(E[step])
            Y[step, hit[0]] -= E[step, hit[0]]
            E[step, hit[0]] = 0.0
        for res in (decs["numba"].decode(Y), decs["numpy"].decode(Y)):
            assert res.status == DecodeStatus.OPTIMAL and res.path == "l0-level2", res.message
            np.testing.assert_allclose(res.x0, x0, atol=1e-8 * np.abs(x0).max())
            np.testing.assert_array_equal(res.attacked, E != 0)


def test_the_exhaustive_search_is_answered_alike_with_noise():
    """No shortcut: every survivor verified, explanations grouped; with a tol, as a user
    would pass it for 1 cm noise."""
    rng, sysm, _ = _noisy_setting(3, n=3, T=6)
    decs = {e: SecureDecoder(sysm, 6, method="l0", q=2, tol=0.04, exhaustive=True, engine=e)
            for e in ("numpy", "numba")}
    statuses = set()
    for _ in range(10):
        x0, Y, E = attacked_window(rng, sysm, 6, 2, scale=3.0)
        Y = Y + rng.normal(size=Y.shape) * 0.01
        a, b = decs["numba"].decode(Y), decs["numpy"].decode(Y)
        assert (a.status, a.path, a.message) == (b.status, b.path, b.message)
        np.testing.assert_allclose(a.x0, b.x0, rtol=1e-8, atol=1e-10)
        statuses.add(a.status)
    assert DecodeStatus.OPTIMAL in statuses


def test_streams_are_answered_alike_on_both_engines():
    """A noisy stream with the warm start (``l0-guess``), polish and the occasional search."""
    rng = np.random.default_rng(8)
    sysm = random_system(rng, n=6, p=5)
    T = 26  # Theorem 1's horizon for this system at q = 2: the guess is the answer when it fits
    streams = {e: StreamingDecoder(sysm, T, method="l0", q=2, tol=0.04, engine=e)
               for e in ("numpy", "numba")}
    x = rng.normal(size=6)
    paths = set()
    for step in range(T + 40):
        y = sysm.C @ x + rng.normal(size=5) * 0.01
        idx = rng.choice(5, size=2, replace=False)
        y[idx] += rng.normal(size=2) * (50.0 if step % 7 else 0.1)
        x = sysm.A @ x
        a, b = (s.update(y) for s in streams.values())
        if a is None:
            assert b is None
            continue
        assert (a.status, a.path, a.message) == (b.status, b.path, b.message)
        np.testing.assert_allclose(a.x0, b.x0, rtol=1e-8, atol=1e-10)
        np.testing.assert_array_equal(a.attacked, b.attacked)
        paths.add(a.path)
    assert "l0-guess" in paths


def test_the_compiled_leaf_test_keeps_numpy_s_survivors_in_numpy_s_order(bound_pair):
    """``leaf_test`` on numba (a compiled pass drops the leaves no order of the sums could
    pass, numpy tests the rest) gives ``survivors``' arrays, in the same order: on attacked,
    noisy and clean windows, at levels 1 and 2, with thresholds set to leaves' own scores
    (numpy's ``‖L_S r_S‖∞``: a leaf exactly at the threshold passes, one an ulp above does
    not, whatever the compiled pass computes)."""
    from secest.decoders.l0_search import leaf_test
    from secest.decoders.l0_tree import survivors

    sysm, decs = bound_pair
    m = decs["numba"].full
    rng = np.random.default_rng(11)
    at_threshold = 0
    for trial in range(8):
        x0, Y, E = attacked_window(rng, sysm, 46, (0, 1, 2)[trial % 3])
        r = (Y + rng.normal(size=Y.shape) * (0.01 if trial % 2 else 0.0)).ravel()
        for q in (1, 2):
            level = m._level(q)
            scores = np.concatenate([
                np.abs(np.matmul(L, r[rows][:, :, None])[:, :, 0]).max(axis=1)
                for rows, L in zip(level.rows, level.nulls, strict=True)])
            picks = np.sort(scores)[[0, 1, 5, 50, scores.size // 3, -1]]
            for tol in [*picks, *np.nextafter(picks, 0.0), 1e-6 * np.abs(r).max()]:
                want = survivors(level.rows, level.nulls, r, tol)
                got = leaf_test(m, level.rows, level.nulls, r, tol)
                assert len(got) == len(want)
                for g, w in zip(got, want, strict=True):
                    np.testing.assert_array_equal(g, w)
                at_threshold += sum(w.shape[0] for w in want)
    assert at_threshold > 1000


def test_the_compiled_leaf_bound_drops_only_leaves_beyond_the_threshold():
    """``leaf_bound`` against each leaf's score by hand (its rows' sums in float128 where the
    platform has it, else float64): it keeps every leaf within ``leaf_tol`` and drops those
    whose every ordering is beyond it; the dropped ones are beyond it by more than the slack."""
    rng = np.random.default_rng(12)
    N, kk, s = 400, 2, 12
    L = np.linalg.qr(rng.normal(size=(N, s, s)))[0][:, :kk, :].copy()
    rows = np.array([rng.choice(60, size=s, replace=False) for _ in range(N)])
    r = rng.normal(size=60)
    z = np.abs(np.einsum("iaj,ij->ia", L.astype(np.longdouble), r[rows].astype(np.longdouble)))
    score = z.max(axis=1).astype(float)
    slack = 2.0 * (s + 2) * np.finfo(float).eps
    for leaf_tol in np.quantile(score, [0.1, 0.5, 0.9]):
        out = np.empty(N, dtype=np.intp)
        kept = out[: k.leaf_bound(L, rows, r, leaf_tol, slack, out)]
        assert set(np.flatnonzero(score <= leaf_tol)) <= set(kept.tolist())
        assert list(kept) == sorted(kept)
        dropped = np.setdiff1d(np.arange(N), kept)
        assert (score[dropped] > leaf_tol).all() and dropped.size > 0
