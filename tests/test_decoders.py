"""The paper's QR form and the LAD form: same optimum as an independent LP, exact recovery."""

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

import secest
from secest import DecodeStatus, InputError, SecureDecoder
from secest.decoders import certify_l1

from .helpers import attacked_window, independent_lad, random_system

EXACT_METHODS = ["qr-lp", "lad"]


@pytest.mark.parametrize("method", EXACT_METHODS)
@given(seed=st.integers(0, 2**32 - 1), q=st.integers(0, 3), T=st.sampled_from([6, 12]))
def test_optimum_matches_independent_lp_inside_and_outside_the_bound(method, seed, q, T):
    rng = np.random.default_rng(seed)
    sys = random_system(rng, n=4, p=5)
    dec = SecureDecoder(sys, horizon=T, method=method)
    _, Y, _ = attacked_window(rng, sys, T, q, scale=rng.choice([1.0, 1e3]))
    res = dec.decode(Y)
    _, best = independent_lad(dec.phi, Y.ravel())
    assert res.success and res.status == DecodeStatus.OPTIMAL
    assert res.objective == pytest.approx(best, rel=1e-6, abs=1e-9)
    # the reconstruction Φ x0 + Ê = Y holds
    np.testing.assert_allclose(
        dec.phi @ res.x0 + res.attack.ravel(), Y.ravel(), atol=1e-7 * np.abs(Y).max()
    )


@given(seed=st.integers(0, 2**32 - 1))
def test_qr_form_and_lad_form_agree(seed):
    rng = np.random.default_rng(seed)
    sys = random_system(rng, n=5, p=5)
    _, Y, _ = attacked_window(rng, sys, 14, 2)
    a = SecureDecoder(sys, 14, method="qr-lp").decode(Y)
    b = SecureDecoder(sys, 14, method="lad").decode(Y)
    assert a.objective == pytest.approx(b.objective, rel=1e-7)


@pytest.mark.parametrize("method", EXACT_METHODS)
@pytest.mark.parametrize("scale", [1.0, 1e3])
def test_exact_recovery_where_the_l1_optimum_is_the_true_attack(method, scale):
    """Random time-varying supports, q = 1 of 5 (inside the bound), attacks up to 1e3× the signal.

    Recovery is claimed only where the l1 optimum is the true attack: the true ‖E‖₁ must equal the
    optimum, which is what we check first; windows where l1 prefers another explanation (the
    paper's "spontaneous errors") are counted, not hidden.
    """
    rng = np.random.default_rng(42)
    sys = random_system(rng, n=10, p=5)
    T = 16
    dec = SecureDecoder(sys, horizon=T, method=method)
    trials = 0
    for _ in range(20):
        x0, Y, E = attacked_window(rng, sys, T, 1, scale=scale)
        res = dec.decode(Y)
        assert res.success
        if res.objective < np.abs(E).sum() * (1 - 1e-9):
            continue  # l1 finds a sparser-in-l1 explanation: a spontaneous error, not a bug
        trials += 1
        np.testing.assert_allclose(res.x0, x0, rtol=1e-7, atol=1e-7 * np.abs(x0).max())
        np.testing.assert_array_equal(res.attacked, E != 0)
    assert trials >= 15  # q = 1 of 5 is well inside the bound: l1 is the true attack almost always


@pytest.mark.parametrize("method", EXACT_METHODS)
def test_known_inputs_are_subtracted(method):
    rng = np.random.default_rng(5)
    sys = random_system(rng, n=6, p=5, m=2)
    T = 16
    U = rng.normal(size=(T, 2)) * 10
    x0, Y, E = attacked_window(rng, sys, T, 1, scale=1e3, U=U)
    res = SecureDecoder(sys, T, method=method).decode(Y, U)
    np.testing.assert_allclose(res.x0, x0, rtol=1e-7, atol=1e-8)
    np.testing.assert_array_equal(res.attacked, E != 0)
    # without U the same data is not explained by x0
    assert not np.allclose(SecureDecoder(sys, T, method=method).decode(Y).x0, x0, atol=1e-3)


@pytest.mark.parametrize("method", EXACT_METHODS)
def test_missing_entries_are_dropped_from_the_program(method):
    rng = np.random.default_rng(9)
    sys = random_system(rng, n=4, p=5)
    T = 10
    x0, Y, E = attacked_window(rng, sys, T, 1, scale=1e2)
    Y[3, :] = np.nan  # a whole step lost
    Y[5, 2] = np.nan
    res = SecureDecoder(sys, T, method=method).decode(Y)
    assert res.success
    np.testing.assert_allclose(res.x0, x0, rtol=1e-7, atol=1e-8)
    assert res.missing[3].all() and res.missing[5, 2] and res.missing.sum() == 6
    assert np.all(res.attack[res.missing] == 0) and not res.attacked[res.missing].any()
    assert np.isfinite(res.attack).all()


def test_too_many_missing_entries_is_reported_not_guessed():
    rng = np.random.default_rng(2)
    sys = random_system(rng, n=4, p=5)
    Y = np.full((6, 5), np.nan)
    Y[0, :2] = 1.0
    res = SecureDecoder(sys, 6).decode(Y)
    assert not res.success and res.status == DecodeStatus.UNOBSERVABLE
    assert np.isnan(res.x0).all()


def test_attacked_flags_follow_the_documented_tolerance():
    rng = np.random.default_rng(1)
    sys = random_system(rng, n=3, p=5)
    x0, Y, _ = attacked_window(rng, sys, 8, 0)
    Y[2, 0] += 0.5
    Y[4, 1] += 1e-3
    default = SecureDecoder(sys, 8).decode(Y)
    assert default.attacked[2, 0] and default.attacked[4, 1] and default.attacked.sum() == 2
    coarse = SecureDecoder(sys, 8, attack_tol=1e-2).decode(Y)
    assert coarse.attacked[2, 0] and not coarse.attacked[4, 1]


def test_result_is_frozen():
    rng = np.random.default_rng(0)
    sys = random_system(rng, n=3, p=4)
    res = SecureDecoder(sys, 6).decode(attacked_window(rng, sys, 6, 1)[1])
    with pytest.raises(ValueError, match="read-only"):
        res.x0[0] = 1.0
    with pytest.raises(AttributeError):
        res.objective = 0.0
    assert res.last_attack.shape == (4,)


def test_certificate_rejects_a_wrong_answer():
    rng = np.random.default_rng(0)
    sys = random_system(rng, n=3, p=5)
    dec = SecureDecoder(sys, 8)
    _, Y, _ = attacked_window(rng, sys, 8, 1)
    r = Y.ravel()
    x_bad = np.zeros(3)
    cert = certify_l1(dec.phi, r, x_bad, r - dec.phi @ x_bad, np.zeros(r.size))
    assert not cert.ok and cert.gap > 1e-3 and "NOT certified" in cert.message


def test_decode_many_matches_decode():
    rng = np.random.default_rng(4)
    sys = random_system(rng, n=4, p=5)
    dec = SecureDecoder(sys, 10)
    Ys = np.stack([attacked_window(rng, sys, 10, 1)[1] for _ in range(4)])
    Ys[1, 2, 3] = np.nan
    batch = dec.decode_many(Ys)
    assert batch.x0.shape == (4, 4) and batch.attack.shape == (4, 10, 5) and len(batch) == 4
    for i in range(4):
        one = dec.decode(Ys[i])
        np.testing.assert_allclose(batch.x0[i], one.x0, atol=1e-9)
        assert batch.objective[i] == pytest.approx(one.objective)


@pytest.mark.parametrize(
    ("kwargs", "exc", "message"),
    [
        ({"horizon": 1}, InputError, r"horizon=1 gives rank\(Phi\)=\d; expected n_states=4"),
        ({"horizon": 0}, InputError, r"horizon must be in \[1, inf\]; got 0"),
        ({"horizon": 5, "method": "magic"}, InputError, "method must be one of .*; got 'magic'"),
        ({"horizon": 5, "attack_tol": -1.0}, InputError, "attack_tol must be a finite number >= 0"),
        ({"horizon": 5, "method": "lad", "bogus": 1}, InputError,
         r"method 'lad' takes options none; got \['bogus'\]"),
    ],
)
def test_bad_decoder_arguments(kwargs, exc, message):
    sys = random_system(np.random.default_rng(0), n=4, p=3)
    with pytest.raises(exc, match=message):
        SecureDecoder(sys, **kwargs)


def test_unobservable_pair_is_rejected_at_construction():
    sys = secest.LTISystem(np.diag([0.5, 0.7]), [[1.0, 0.0], [2.0, 0.0]])
    with pytest.raises(InputError, match=r"rank\(Phi\)=1; expected n_states=2"):
        SecureDecoder(sys, horizon=20)


def test_bad_windows_are_rejected():
    sys = random_system(np.random.default_rng(0), n=3, p=4, m=1)
    dec = SecureDecoder(sys, 6)
    with pytest.raises(InputError, match=r"Y has 3 columns; expected n_sensors=4"):
        dec.decode(np.zeros((6, 3)))
    with pytest.raises(InputError, match=r"Y has 5 rows; expected horizon=6"):
        dec.decode(np.zeros((5, 4)))
    with pytest.raises(InputError, match="Y contains infinite entries"):
        dec.decode(np.full((6, 4), np.inf))
    with pytest.raises(InputError, match=r"U has 2 columns; expected n_inputs=1"):
        dec.decode(np.zeros((6, 4)), np.zeros((6, 2)))
    with pytest.raises(InputError, match=r"Ys must be a 3-D array"):
        dec.decode_many(np.zeros((6, 4)))
    with pytest.raises(InputError, match="system must be an LTISystem or a python-control "
                       "StateSpace; got str"):
        SecureDecoder("sys", 6)


@pytest.mark.parametrize("bad", ["abc", [1.0, 2.0], -1.0, float("nan")])
def test_attack_tol_that_is_not_a_number_is_an_input_error(bad):
    sys = secest.LTISystem(np.diag([0.5, 0.9]), np.ones((3, 2)) + np.eye(3, 2))
    with pytest.raises(secest.InputError, match="attack_tol must be a finite number >= 0; got"):
        secest.SecureDecoder(sys, horizon=4, method="lad", attack_tol=bad)


@pytest.mark.parametrize(("method", "module", "path"), [("lad", "lad", "highs-dual"),
                                                         ("qr-lp", "qr_lp", "highs-qr")])
@pytest.mark.parametrize(("status", "message", "has_x"), [(4, "numerical difficulties", False),
                                                          (1, "iteration limit reached", True)])
def test_lp_solver_failure_is_reported_with_nan_x0(method, module, path, status, message, has_x,
                                                   monkeypatch):
    """A HiGHS status other than 0 is a failure even when the solver hands back some x."""
    import importlib
    from types import SimpleNamespace

    mod = importlib.import_module(f"secest.decoders.{module}")
    monkeypatch.setattr(mod, "linprog", lambda c, *a, **k: SimpleNamespace(
        status=status, message=message, x=np.zeros(len(c)) if has_x else None))
    rng = np.random.default_rng(0)
    sys = random_system(rng, n=3, p=4)
    res = SecureDecoder(sys, 6, method=method).decode(attacked_window(rng, sys, 6, 1)[1])
    assert res.status == DecodeStatus.SOLVER_FAILED and not res.success
    assert res.message == f"HiGHS status {status}: {message}"
    assert res.path == path
    assert np.isnan(res.x0).all() and res.x0.shape == (3,)
    assert not res.attacked.any()
