"""One conformance suite over every registered decoding method (``secest.decoders.METHODS``).

Each method must return a well-formed ``DecodeResult``, recover ``x0`` exactly on easy windows,
drop missing (NaN) entries, subtract known inputs, and reject bad shapes with the argument named.
Methods that claim to solve the l1 program (``exact_l1``) must reach the optimum of an
independent LP, formulated here in t-form and solved by HiGHS's interior-point method.
"""

import numpy as np
import pytest
from scipy.optimize import linprog

import secest
from secest import DecodeResult, DecodeStatus, InputError, SecureDecoder
from secest.decoders import METHODS

from .helpers import attacked_window, random_system

ALL = sorted(METHODS)
EXACT_L1 = [m for m in ALL if METHODS[m].exact_l1]
N, P, T = 4, 5, 10


def _t_form_lad(Phi, r):
    """min Σ t  s.t.  −t ≤ r − Φx ≤ t  (x free, t ≥ 0): the l1 program in t-form."""
    rows, n = Phi.shape
    c = np.concatenate([np.zeros(n), np.ones(rows)])
    eye = np.eye(rows)
    A_ub = np.block([[-Phi, -eye], [Phi, -eye]])  # r − Φx ≤ t  and  Φx − r ≤ t
    b_ub = np.concatenate([-r, r])
    res = linprog(c, A_ub=A_ub, b_ub=b_ub, bounds=[(None, None)] * n + [(0, None)] * rows,
                  method="highs-ipm")
    assert res.status == 0, res.message
    return res.fun


def _easy_window(rng, system, horizon, U=None):
    """x0 and Y with one sensor attacked at two steps (q = 1 of 5; a small attack count)."""
    x0 = rng.normal(size=system.n_states)
    Y = (system.observability(horizon) @ x0).reshape(horizon, system.n_sensors)
    if U is not None:
        Y = Y + system.forced_response(U)
    E = np.zeros_like(Y)
    E[[2, 6], 1] = [50.0, -80.0]
    return x0, Y + E, E


@pytest.fixture(scope="module")
def system():
    return random_system(np.random.default_rng(7), n=N, p=P)


@pytest.mark.parametrize("method", ALL)
def test_result_has_the_right_shapes_and_dtypes(method, system):
    dec = SecureDecoder(system, horizon=T, method=method)
    _, Y, _ = _easy_window(np.random.default_rng(1), system, T)
    res = dec.decode(Y)
    assert isinstance(res, DecodeResult)
    assert res.x0.shape == (N,) and res.x0.dtype == np.float64
    assert res.attack.shape == (T, P) and res.attack.dtype == np.float64
    assert res.attacked.shape == (T, P) and res.attacked.dtype == bool
    assert res.missing.shape == (T, P) and not res.missing.any()
    assert isinstance(res.objective, float) and isinstance(res.success, bool)
    assert isinstance(res.status, DecodeStatus) and isinstance(res.message, str) and res.message
    assert res.method == method and isinstance(res.path, str)
    assert not res.x0.flags.writeable and not res.attack.flags.writeable


@pytest.mark.parametrize("method", ALL)
def test_exact_recovery_on_easy_windows(method, system):
    dec = SecureDecoder(system, horizon=T, method=method)
    rng = np.random.default_rng(2)
    for _ in range(5):
        x0, Y, E = _easy_window(rng, system, T)
        res = dec.decode(Y)
        assert res.success, res.message
        np.testing.assert_allclose(res.x0, x0, atol=1e-8 * np.abs(x0).max())
        np.testing.assert_array_equal(res.attacked, E != 0)
        assert res.objective == pytest.approx(np.abs(E).sum(), rel=1e-8)


@pytest.mark.parametrize("method", ALL)
def test_missing_entries_are_left_out(method, system):
    dec = SecureDecoder(system, horizon=T, method=method)
    x0, Y, E = _easy_window(np.random.default_rng(3), system, T)
    Y[0, 0] = Y[4, 3] = np.nan
    res = dec.decode(Y)
    assert res.success, res.message
    np.testing.assert_allclose(res.x0, x0, atol=1e-8 * np.abs(x0).max())
    assert res.missing[0, 0] and res.missing[4, 3] and res.missing.sum() == 2
    assert res.attack[0, 0] == 0.0 and res.attack[4, 3] == 0.0
    assert np.isfinite(res.attack).all() and np.isfinite(res.objective)


@pytest.mark.parametrize("method", ALL)
def test_known_inputs_are_subtracted(method):
    rng = np.random.default_rng(4)
    sys_u = random_system(rng, n=N, p=P, m=2)
    U = rng.normal(size=(T, 2))
    x0, Y, _ = _easy_window(rng, sys_u, T, U=U)
    res = SecureDecoder(sys_u, horizon=T, method=method).decode(Y, U)
    assert res.success, res.message
    np.testing.assert_allclose(res.x0, x0, atol=1e-8 * np.abs(x0).max())
    # without U the inputs' response looks like an attack on every row: a different answer
    assert not np.allclose(SecureDecoder(sys_u, horizon=T, method=method).decode(Y).x0, x0,
                           atol=1e-6)


@pytest.mark.parametrize("method", ALL)
def test_bad_shapes_are_rejected_naming_the_argument(method, system):
    dec = SecureDecoder(system, horizon=T, method=method)
    with pytest.raises(InputError, match=r"Y has 9 rows; expected horizon=10"):
        dec.decode(np.zeros((T - 1, P)))
    with pytest.raises(InputError, match=r"Y has 4 columns; expected n_sensors=5"):
        dec.decode(np.zeros((T, P - 1)))
    with pytest.raises(InputError, match=r"Y contains infinite entries"):
        dec.decode(np.full((T, P), np.inf))
    with pytest.raises(InputError, match=r"U has 1 columns; expected n_inputs=0"):
        dec.decode(np.zeros((T, P)), np.zeros((T, 1)))


@pytest.mark.parametrize("method", ALL)
def test_decode_many_matches_decode(method, system):
    dec = SecureDecoder(system, horizon=T, method=method)
    rng = np.random.default_rng(5)
    Ys = np.stack([_easy_window(rng, system, T)[1] for _ in range(3)])
    batch = dec.decode_many(Ys)
    for i in range(3):
        one = dec.decode(Ys[i])
        np.testing.assert_allclose(batch.x0[i], one.x0, rtol=1e-10, atol=1e-12)
        assert batch.status[i] == one.status


@pytest.mark.parametrize("method", EXACT_L1)
@pytest.mark.parametrize("seed", range(6))
def test_exact_l1_methods_reach_the_independent_lp_optimum(method, seed):
    rng = np.random.default_rng(100 + seed)
    sysm = random_system(rng, n=N, p=P)
    q = seed % 4  # inside and beyond the bound
    _, Y, _ = attacked_window(rng, sysm, T, q, scale=[1.0, 1e3][seed % 2])
    dec = SecureDecoder(sysm, horizon=T, method=method)
    res = dec.decode(Y)
    assert res.status == DecodeStatus.OPTIMAL, res.message
    assert res.objective == pytest.approx(_t_form_lad(dec.phi, Y.ravel()), rel=1e-6, abs=1e-9)


def test_every_method_is_in_the_suite():
    # the registry the suite is parametrised over holds the paper's method and the new ones
    assert {"qr-lp", "lad", "l0", "irl1", "group"} <= set(ALL)
    assert secest.SecureDecoder is SecureDecoder
