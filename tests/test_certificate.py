"""The l1 certificate and what a decoder does when its solver's answer fails it.

Expected values come from an independent dual LP (HiGHS's interior-point method on
``max rᵀw s.t. Φᵀw = 0, |w| ≤ 1``) and from the certificate's definition, not from the
decoders' own witnesses.
"""

import sys

import numpy as np
import pytest
import scipy.linalg
import scipy.optimize

from secest import DecodeStatus, SecureDecoder
from secest.decoders import CERT_RTOL, certify_l1
from secest.decoders.certificate import certify_l1_many

from .helpers import attacked_window, independent_lad, random_system


def independent_dual(Phi, r):
    """A dual witness for min ‖r − Φx‖₁ by HiGHS's IPM on the dual LP (not the decoders' form)."""
    res = scipy.optimize.linprog(
        -r, A_eq=Phi.T, b_eq=np.zeros(Phi.shape[1]), bounds=(-1, 1), method="highs-ipm"
    )
    assert res.status == 0, res.message
    return res.x


@pytest.fixture(scope="module")
def window():
    rng = np.random.default_rng(11)
    system = random_system(rng, n=4, p=5)
    T = 10
    x0, Y, _ = attacked_window(rng, system, T, 1, scale=1.0)
    Phi = system.observability(T)
    r = Y.ravel()
    x_star = SecureDecoder(system, T, method="lad").decode(Y).x0
    w = independent_dual(Phi, r)
    return system, T, Y, Phi, r, x0, x_star, w


def _gap(Phi, r, x, w):
    """The certificate's duality gap, from its definition: (‖r − Φx‖₁ − rᵀw) / ‖r‖₁."""
    return (np.abs(r - Phi @ x).sum() - r @ w) / np.abs(r).sum()


def test_the_optimum_with_an_independent_dual_is_certified(window):
    _, _, _, Phi, r, x0, x_star, w = window
    np.testing.assert_allclose(x_star, x0, atol=1e-8)  # inside the bound: the true state
    _, fun = independent_lad(Phi, r)
    assert r @ w == pytest.approx(fun, rel=1e-9)  # strong duality between the two LPs
    cert = certify_l1(Phi, r, x_star, r - Phi @ x_star, w)
    assert cert.ok, cert.message
    assert cert.gap <= CERT_RTOL and "certified l1 optimum" in cert.message


@pytest.mark.parametrize("size", [1e-4, 1e-5])
def test_a_near_optimal_candidate_fails_the_certificate_on_its_gap(window, size):
    """x0 moved by ``size``·‖x0‖: it still reconstructs the data and w is still feasible, so only
    the gap can reject it, and the gap is far below the 1e-3 that a loose check would accept."""
    _, _, _, Phi, r, _, x_star, w = window
    u = np.random.default_rng(0).normal(size=x_star.size)
    x_near = x_star + size * np.linalg.norm(x_star) * u / np.linalg.norm(u)
    gap = _gap(Phi, r, x_near, w)
    assert CERT_RTOL < 10 * CERT_RTOL < gap < 1e-3  # the case this test is about
    cert = certify_l1(Phi, r, x_near, r - Phi @ x_near, w)
    assert cert.reconstruction <= CERT_RTOL and cert.dual_infeasibility <= CERT_RTOL
    assert cert.bound_violation <= CERT_RTOL
    assert cert.gap == pytest.approx(gap, rel=1e-6)
    assert not cert.ok and "NOT certified" in cert.message


def test_each_figure_of_the_certificate_is_checked_on_its_own(window):
    """One defect at a time, built to leave the other three figures at zero (the gap included),
    each just above the tolerance: each alone rejects."""
    _, _, _, Phi, r, _, x_star, w = window
    E = r - Phi @ x_star
    r_inf, r_one = np.abs(r).max(), np.abs(r).sum()
    col = np.abs(Phi).sum(axis=0).max()
    base = certify_l1(Phi, r, x_star, E, w)
    assert base.ok

    # reconstruction: move δ between two attacked entries of the same sign, ‖Ê‖₁ unchanged
    pos = np.flatnonzero(E > 1e-3 * r_inf)
    j, k = pos[:2]
    delta = 1e-5 * r_inf
    E_bad = E.copy()
    E_bad[j] += delta
    E_bad[k] -= delta
    c = certify_l1(Phi, r, x_star, E_bad, w)
    assert c.gap == pytest.approx(base.gap, abs=1e-12)
    assert c.reconstruction == pytest.approx(1e-5, rel=1e-6)
    assert not c.ok

    # bound: w + t·d with Φᵀd = 0 and rᵀd = 0 (same lower bound), pushed past 1 at one entry
    N = scipy.linalg.null_space(np.vstack([Phi.T, r]))
    j = int(np.argmax(np.abs(w)))
    d = N @ N[j]  # the null-space direction closest to e_j
    t = (1 + 1e-5 - abs(w[j])) / abs(d[j])
    w_bad = w + np.sign(w[j]) * np.sign(d[j]) * t * d
    c = certify_l1(Phi, r, x_star, E, w_bad)
    assert c.dual_infeasibility <= CERT_RTOL and c.gap <= CERT_RTOL
    assert c.bound_violation == pytest.approx(np.abs(w_bad).max() - 1, rel=1e-9)
    assert c.bound_violation >= 1e-5 * (1 - 1e-6)
    assert not c.ok

    # dual feasibility: move w on two unsaturated entries with rᵀv = 0 (same lower bound)
    free = np.flatnonzero(np.abs(w) < 0.9)
    j, k = free[:2]
    v = np.zeros_like(w)
    v[j], v[k] = r[k], -r[j]
    v *= 1e-3 / np.abs(v).max()
    c = certify_l1(Phi, r, x_star, E, w + v)
    expected = np.abs(Phi.T @ (w + v)).max() / col
    assert expected > 100 * CERT_RTOL
    assert c.dual_infeasibility == pytest.approx(expected, rel=1e-6)
    assert c.bound_violation == 0.0 and c.gap == pytest.approx(base.gap, abs=1e-12)
    assert not c.ok

    # gap: the zero witness is feasible, but its lower bound 0 is far below ‖Ê‖₁
    c = certify_l1(Phi, r, x_star, E, np.zeros_like(w))
    assert not c.ok and c.gap == pytest.approx(np.abs(E).sum() / r_one, rel=1e-9)


# -- the uncertified path ----------------------------------------------------------------------
@pytest.fixture
def degraded_linprog(monkeypatch):
    """Every secest module's ``linprog`` returns HiGHS's answer scaled by 0.9: a feasible but
    suboptimal dual for the LAD form (w → 0.9 w), an infeasible primal for the QR form."""
    real = scipy.optimize.linprog
    calls = []

    def degraded(*args, **kwargs):
        res = real(*args, **kwargs)
        calls.append(res.status)
        if res.status == 0:
            res.x = 0.9 * res.x
            res.eqlin.marginals = res.eqlin.marginals + 1e-3 * np.abs(res.eqlin.marginals).max()
        return res

    patched = 0
    for name, module in list(sys.modules.items()):
        if name.startswith("secest") and getattr(module, "linprog", None) is real:
            monkeypatch.setattr(module, "linprog", degraded)
            patched += 1
    assert patched, "no secest module calls scipy.optimize.linprog any more: rewrite this fixture"
    return calls


@pytest.mark.parametrize("method", ["lad", "qr-lp"])
def test_a_solver_answer_that_fails_the_certificate_is_uncertified(window, degraded_linprog,
                                                                   method):
    system, T, Y, *_ = window
    res = SecureDecoder(system, T, method=method).decode(Y)
    assert degraded_linprog, f"{method} did not call linprog"
    assert res.status == DecodeStatus.UNCERTIFIED and res.status == "uncertified"
    assert res.success is False
    assert "NOT certified" in res.message
    assert not np.isfinite(res.gap) or res.gap > CERT_RTOL


@pytest.mark.parametrize("method", ["lad", "qr-lp"])
def test_the_same_window_undegraded_is_optimal(window, method):
    """The control for the test above: only the degraded solver makes it uncertified."""
    system, T, Y, *_ = window
    res = SecureDecoder(system, T, method=method).decode(Y)
    assert res.status == DecodeStatus.OPTIMAL and res.success
    assert 0.0 <= res.gap <= CERT_RTOL  # the certificate's gap is reported, not NaN
    assert res.path == {"lad": "highs-dual", "qr-lp": "highs-qr"}[method]


# -- scale, boundaries and batches --------------------------------------------------------------
def _defects(Phi, r, x_star, w):
    """Four candidates, each with one figure non-zero (as in the test above, smaller)."""
    E = r - Phi @ x_star
    pos = np.flatnonzero(E > 1e-3 * np.abs(r).max())
    E_rec = E.copy()
    E_rec[pos[0]] += 1e-6 * np.abs(r).max()
    E_rec[pos[1]] -= 1e-6 * np.abs(r).max()
    N = scipy.linalg.null_space(np.vstack([Phi.T, r]))
    j = int(np.argmax(np.abs(w)))
    d = N @ N[j]
    w_bound = w + np.sign(w[j]) * np.sign(d[j]) * (1 + 1e-6 - abs(w[j])) / abs(d[j]) * d
    free = np.flatnonzero(np.abs(w) < 0.9)
    v = np.zeros_like(w)
    v[free[0]], v[free[1]] = r[free[1]], -r[free[0]]
    w_dual = w + 1e-4 * v / np.abs(v).max()
    x_gap = x_star + 1e-6 * np.linalg.norm(x_star) * np.ones_like(x_star)
    return {
        "reconstruction": (x_star, E_rec, w),
        "bound_violation": (x_star, E, w_bound),
        "dual_infeasibility": (x_star, E, w_dual),
        "gap": (x_gap, r - Phi @ x_gap, w),
    }


@pytest.mark.parametrize("scale", [1e-3, 1e3])
def test_the_figures_are_relative_to_the_data_s_scale(window, scale):
    """Scaling the data (r, x0, Ê) or the model (Φ, with x0 / scale) changes no figure."""
    _, _, _, Phi, r, _, x_star, w = window
    for name, (x, E, ww) in _defects(Phi, r, x_star, w).items():
        base = certify_l1(Phi, r, x, E, ww)
        data = certify_l1(Phi, scale * r, scale * x, scale * E, ww)
        model = certify_l1(scale * Phi, r, x / scale, E, ww)
        for c in (data, model):
            for fig in ("reconstruction", "dual_infeasibility", "bound_violation", "gap"):
                assert getattr(c, fig) == pytest.approx(getattr(base, fig), rel=1e-6, abs=1e-15), (
                    name, fig)
            assert c.ok == base.ok is False


def test_a_figure_equal_to_the_tolerance_passes(window):
    """Each figure passes at ``<= rtol``: at rtol equal to the figure the answer is certified, a
    hair below it is not."""
    _, _, _, Phi, r, _, x_star, w = window
    for name, (x, E, ww) in _defects(Phi, r, x_star, w).items():
        fig = getattr(certify_l1(Phi, r, x, E, ww), name)
        assert fig > 1e-8, name  # the defect dominates the other figures (all < 1e-10)
        assert certify_l1(Phi, r, x, E, ww, rtol=fig).ok, name
        assert not certify_l1(Phi, r, x, E, ww, rtol=fig * (1 - 1e-9)).ok, name
        ok, _ = certify_l1_many(Phi, r[None], x[None], E[None], ww[None], rtol=fig)
        assert ok.tolist() == [True], name  # the batched form judges with the same <=
        ok, _ = certify_l1_many(Phi, r[None], x[None], E[None], ww[None], rtol=fig * (1 - 1e-9))
        assert ok.tolist() == [False], name


def test_many_windows_at_once_are_certified_one_by_one(window):
    """The batched certificate judges each window on its own scale: windows of scales 1e-3 to
    1e3, certified and defective, give each window's own ok and gap."""
    from secest.decoders.certificate import certificate_figures

    _, _, _, Phi, r, _, x_star, w = window
    cases = [(x_star, r - Phi @ x_star, w)] + list(_defects(Phi, r, x_star, w).values())
    scales = [1e-3, 1.0, 1e3, 3e-2, 50.0]
    R = np.array([s * r for s in scales])
    X = np.array([s * c[0] for s, c in zip(scales, cases, strict=True)])
    E = np.array([s * c[1] for s, c in zip(scales, cases, strict=True)])
    W = np.array([c[2] for c in cases])
    ok, gap = certify_l1_many(Phi, R, X, E, W)
    figs = certificate_figures(Phi, R, X, E, W)
    assert figs.shape == (4, len(cases))
    singles = [certify_l1(Phi, R[i], X[i], E[i], W[i]) for i in range(len(cases))]
    assert list(ok) == [c.ok for c in singles] == [True, False, False, False, False]
    np.testing.assert_allclose(gap, [c.gap for c in singles], rtol=1e-9, atol=1e-15)
    for i, c in enumerate(singles):
        np.testing.assert_allclose(
            figs[:, i], [c.reconstruction, c.dual_infeasibility, c.bound_violation, c.gap],
            rtol=1e-9, atol=1e-15)
