"""What ``l0`` says about the explanation it found: exact messages, path and attack.

On noise-free windows with a known attack (at most one sensor per step of a 3-sensor system,
q = 1), the numbers in the message are fixed by the window: the attacked entries counted here,
the level (most attacked per step), the default tolerance ``L0_RTOL·‖r‖∞``, Theorem 1's horizon
from ``analyze`` and — for the exhaustive search — how many other explanations a brute force over
every choice of clean sensors finds.
"""

import numpy as np
import pytest

from secest import SecureDecoder, analyze
from secest.decoders.l0 import L0_RTOL

from .test_l0_outside_model import _system, brute_force_explanations


def _window(seed, T, attacked_steps):
    rng = np.random.default_rng(seed)
    system = _system()
    x0 = rng.normal(size=2)
    Y = (system.observability(T) @ x0).reshape(T, 3)
    E = np.zeros_like(Y)
    for k in attacked_steps:
        E[k, rng.integers(3)] = rng.choice([-1.0, 1.0]) * rng.uniform(5.0, 10.0)
    return system, x0, Y + E, E


@pytest.mark.parametrize("seed", range(3))
def test_the_shortcut_s_message_counts_the_attack_and_names_theorem_1(seed):
    rep = analyze(_system())
    T = rep.horizon
    system, x0, Y, E = _window(seed, T, attacked_steps=range(0, T, 2))
    res = SecureDecoder(system, T, method="l0").decode(Y)
    tol = L0_RTOL * np.abs(Y).max()
    K = int((E != 0).sum())
    assert res.message == (
        f"sparsest explanation: {K} attacked entries, at most 1 per step, from level 1; unique by "
        f"Theorem 1 (q=1 <= max_correctable={rep.max_correctable}, T={T} >= "
        f"horizon={rep.horizon}) up to the residual tolerance {tol:.3g}"
    )
    assert res.path == "l0-level1"
    np.testing.assert_allclose(res.x0, x0, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(res.attack, E, rtol=1e-9, atol=1e-9)


@pytest.mark.parametrize("seed", range(3))
def test_the_exhaustive_search_s_message_counts_the_other_explanations(seed):
    T = analyze(_system()).horizon
    system, x0, Y, E = _window(seed, T, attacked_steps=range(0, T, 2))
    res = SecureDecoder(system, T, method="l0", exhaustive=True).decode(Y)
    tol = L0_RTOL * np.abs(Y).max()
    K = int((E != 0).sum())
    found = brute_force_explanations(system.observability(T), Y.ravel(), T, 3, 1)
    assert any(np.allclose(x, x0, atol=1e-8) for x in found)
    others = len(found) - 1
    tail = f"; {others} less sparse explanation(s) also fit" if others else ""
    assert res.message == (
        f"unique sparsest explanation: {K} attacked entries, at most 1 per step (residual "
        f"tolerance {tol:.3g}{tail})"
    )
    assert res.path == "l0-level1"
    np.testing.assert_allclose(res.x0, x0, rtol=1e-10, atol=1e-12)


def test_a_clean_window_is_explained_at_level_0():
    T = analyze(_system()).horizon
    system, x0, Y, E = _window(0, T, attacked_steps=())
    for exhaustive in (False, True):
        res = SecureDecoder(system, T, method="l0", exhaustive=exhaustive).decode(Y)
        assert res.path == "l0-level0" and not res.attacked.any()
        assert "0 attacked entries, at most 0 per step" in res.message
        np.testing.assert_allclose(res.x0, x0, rtol=1e-10, atol=1e-12)


@pytest.mark.parametrize("T", [2, 3])
def test_the_shortcut_uses_the_horizon_of_the_q_it_decodes_with(T):
    """q = 0 below max_correctable = 1: Theorem 1's horizon for q = 0 (2 here, from analyze) is
    shorter than for q = 1 (4), so windows of 2 and 3 steps already get the shortcut."""
    system = _system()
    h0 = analyze(system, 0).horizon
    assert h0 <= T < analyze(system).horizon
    x0 = np.random.default_rng(0).normal(size=2)
    Y = (system.observability(T) @ x0).reshape(T, 3)
    res = SecureDecoder(system, T, method="l0", q=0).decode(Y)
    tol = L0_RTOL * np.abs(Y).max()
    assert res.message == (
        "sparsest explanation: 0 attacked entries, at most 0 per step, from level 0; unique by "
        f"Theorem 1 (q=0 <= max_correctable=1, T={T} >= horizon={h0}) up to the residual "
        f"tolerance {tol:.3g}"
    )


def test_a_one_step_window_counts_every_tying_explanation():
    """T = 1, p = 3, q = 1: any two rows fit some x0 exactly, so the brute force finds three
    explanations with one attacked entry each — all of them must be seen (leaves of exactly n
    rows, which have no leaf test)."""
    system = _system()
    Y = (system.C @ np.array([0.3, -1.1]))[None].copy()
    Y[0, 1] += 5.0
    assert len(brute_force_explanations(system.C, Y.ravel(), 1, 3, 1)) == 3
    res = SecureDecoder(system, 1, method="l0").decode(Y)
    assert res.message == ("3 distinct explanations with 1 attacked entries (at most 1 per step) "
                           "fit the window: x0 is not identifiable")
    assert res.status == "not_unique" and np.isnan(res.x0).all()
