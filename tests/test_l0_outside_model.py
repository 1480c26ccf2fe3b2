"""``l0`` (at most ``q`` attacked sensors per step) on windows outside its model: one step with
``q + 1`` attacked sensors.

What must hold whatever the status names: a success is an explanation of the window inside the
model — at most ``q`` entries flagged per step — and its ``x0`` is one that a brute force over
every choice of ``p − q`` clean sensors per step finds; where the brute force finds none, ``l0``
does not succeed. The true ``x0`` needs ``q + 1`` attacked entries at that step, so it is not
such an explanation, and answering it as "optimal" claims a uniqueness Theorem 1 does not give
outside the model.
"""

import itertools

import numpy as np
import pytest

from secest import LTISystem, SecureDecoder, analyze


def brute_force_explanations(Phi, r, T, p, q, rtol=1e-8):
    """Every x0 with at most q inconsistent sensors per step, by trying every clean set."""
    scale = np.abs(r).max()
    found = []
    for clean in itertools.product(itertools.combinations(range(p), p - q), repeat=T):
        rows = [k * p + i for k, s in enumerate(clean) for i in s]
        x, *_ = np.linalg.lstsq(Phi[rows], r[rows], rcond=None)
        if np.abs(Phi[rows] @ x - r[rows]).max() <= rtol * scale:
            if not any(np.allclose(x, y, rtol=1e-6, atol=1e-8 * scale) for y in found):
                found.append(x)
    return found


def _system():
    A = np.diag([0.55, 0.9])
    C = np.array([[1.0, 0.4], [-0.7, 1.0], [0.3, -1.2]])
    return LTISystem(A, C)


@pytest.fixture(scope="module")
def setting():
    system = _system()
    rep = analyze(system)
    assert rep.theorem_applies and rep.max_correctable == 1
    T = rep.horizon
    return system, T, system.observability(T), rep.max_correctable


def _window(rng, system, T, q, burst_step, burst):
    n, p = system.n_states, system.n_sensors
    x0 = rng.normal(size=n)
    Y = (system.observability(T) @ x0).reshape(T, p)
    E = np.zeros((T, p))
    for k in range(T):
        count = burst if k == burst_step else q
        idx = rng.choice(p, size=count, replace=False)
        E[k, idx] = rng.normal(size=count) * 100 * (1 + np.abs(Y).max())
    return x0, Y + E


@pytest.mark.parametrize("seed", range(4))
def test_l0_never_succeeds_outside_the_model_with_an_x0_no_explanation_has(setting, seed):
    system, T, Phi, q = setting
    p = system.n_sensors
    rng = np.random.default_rng(seed)
    x0, Y = _window(rng, system, T, q, burst_step=seed % T, burst=q + 1)
    explanations = brute_force_explanations(Phi, Y.ravel(), T, p, q)
    assert not any(np.allclose(x, x0, atol=1e-6) for x in explanations)  # x0 needs q + 1
    res = SecureDecoder(system, T, method="l0").decode(Y)
    # a burst of q + 1 gross errors leaves no choice of p − q clean sensors per step consistent
    # (the brute force, for these seeds): l0 must say so, not succeed on some x0
    assert explanations == []
    assert not res.success, (res.status, res.message)


@pytest.mark.parametrize("seed", range(2))
def test_the_same_windows_inside_the_model_are_answered_exactly(setting, seed):
    """The control: with q attacked at that step the brute force finds x0 alone, and l0 too."""
    system, T, Phi, q = setting
    rng = np.random.default_rng(seed)
    x0, Y = _window(rng, system, T, q, burst_step=seed % T, burst=q)
    explanations = brute_force_explanations(Phi, Y.ravel(), T, system.n_sensors, q)
    assert len(explanations) == 1
    np.testing.assert_allclose(explanations[0], x0, atol=1e-6)
    res = SecureDecoder(system, T, method="l0").decode(Y)
    assert res.success
    np.testing.assert_allclose(res.x0, x0, atol=1e-8)
    assert res.attacked.sum(axis=1).max() <= q


def test_streaming_l0_warm_start_does_not_carry_x0_across_a_burst(setting):
    """Streaming hands l0 the previous window's x0 propagated one step: right for the windows
    holding the burst too, but not an explanation inside the model there, so no success."""
    from secest import StreamingDecoder

    system, T, Phi, q = setting
    p = system.n_sensors
    rng = np.random.default_rng(7)
    N, burst_step = 3 * T, T + 1
    x = rng.normal(size=system.n_states)
    stream = StreamingDecoder(system, T, method="l0")
    Ys, Xs = [], []
    outside = 0
    for k in range(N):
        y = system.C @ x
        idx = rng.choice(p, size=q + 1 if k == burst_step else q, replace=False)
        y[idx] += rng.normal(size=idx.size) * 100 * (1 + np.abs(y).max())
        Ys.append(y)
        Xs.append(x)
        res = stream.update(y)
        x = system.A @ x
        if res is None:
            continue
        window = np.array(Ys[-T:])
        if k - T + 1 <= burst_step <= k:  # the burst is in the window: outside the model
            outside += 1
            assert brute_force_explanations(Phi, window.ravel(), T, p, q) == [], k
            assert not res.success, (k, res.status, res.message)
        else:  # q attacked per step: inside the model, the true state
            assert res.success, (k, res.status, res.message)
            assert res.attacked.sum(axis=1).max() <= q, k
            np.testing.assert_allclose(res.x0, Xs[k - T + 1], rtol=1e-6, atol=1e-8)
    assert outside == T
