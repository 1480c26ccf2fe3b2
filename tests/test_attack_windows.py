"""Every attack generator is silent outside its active steps ``start <= k < stop`` and complete
inside them: the true support is what a decoder's exactness is scored against, so an entry
marked attacked before the attack starts (or after it stops) scores a correct decoder as wrong.
"""

import numpy as np
import pytest

from secest import LTISystem
from secest.attacks import bias, gaussian_noise, ramp, replay, sinusoid

N, P, START, STOP = 40, 5, 12, 31


def _recorded():
    return np.random.default_rng(1).normal(size=(N, P)) + 10.0


GENERATORS = {
    "ramp": lambda **w: ramp(N, P, [0, 3], 0.5, **w),
    "sinusoid": lambda **w: sinusoid(N, P, [1], 2.0, period=7.0, phase=0.4, **w),
    "bias": lambda **w: bias(N, P, [2, 4], -3.0, **w),
    "gaussian_noise": lambda **w: gaussian_noise(N, P, [0, 1, 2, 4], 2.0, count=2, rng=9, **w),
    "replay": lambda **w: replay(_recorded(), [1, 2], **w),
}


@pytest.mark.parametrize("name", sorted(GENERATORS))
def test_nothing_is_attacked_outside_the_active_steps(name):
    a = GENERATORS[name](start=START, stop=STOP)
    outside = np.ones(N, dtype=bool)
    outside[START:STOP] = False
    assert not a.mask[outside].any(), f"{name} marks entries outside [{START}, {STOP})"
    assert np.all(a.values[outside] == 0.0)
    assert a.mask[START:STOP].any(axis=1).all(), f"{name} misses active steps"


def test_noise_attacks_count_sensors_at_every_active_step_and_none_before():
    a = gaussian_noise(N, P, [0, 1, 2, 4], 2.0, count=2, start=START, stop=STOP, rng=9)
    per_step = a.mask.sum(axis=1)
    np.testing.assert_array_equal(per_step[:START], 0)
    np.testing.assert_array_equal(per_step[START:STOP], 2)
    np.testing.assert_array_equal(per_step[STOP:], 0)
    assert a.max_per_step == 2
    # inside the window it is the same draw as the attack active throughout
    full = gaussian_noise(N, P, [0, 1, 2, 4], 2.0, count=2, rng=9)
    np.testing.assert_array_equal(a.mask[START:STOP], full.mask[START:STOP])
    np.testing.assert_array_equal(a.values[START:STOP], full.values[START:STOP])


def test_signals_restart_at_their_start_step():
    k = np.arange(START, STOP)
    r = ramp(N, P, 0, 0.5, start=START, stop=STOP)
    np.testing.assert_allclose(r.values[START:STOP, 0], 0.5 * (k - START + 1))
    s = sinusoid(N, P, 1, 2.0, period=7.0, phase=0.4, start=START, stop=STOP)
    np.testing.assert_allclose(
        s.values[START:STOP, 1], 2.0 * np.sin(2 * np.pi * (k - START) / 7.0 + 0.4)
    )
    rep = replay(_recorded(), [1, 2], start=START, stop=STOP)
    np.testing.assert_array_equal(rep.values[START:STOP, 1:3], _recorded()[START:STOP, 1:3])
    assert rep.replaced[START:STOP, 1:3].all() and not rep.replaced[:START].any()


def test_a_late_attack_does_not_make_an_early_window_attacked():
    """What the scores see: a ramp + noise starting at step 20 leaves the windows before it
    clean, so the decoder's exact answer there is 'no attack'."""
    from secest import SecureDecoder

    rng = np.random.default_rng(3)
    A = np.diag([0.6, 0.75, 0.9])
    C = rng.normal(size=(P, 3))
    system = LTISystem(A, C)
    attack = ramp(N, P, 0, 1.0, start=20) + gaussian_noise(N, P, [1, 2, 3, 4], 5.0, start=20,
                                                            rng=4)
    x0 = rng.normal(size=3)
    Y = attack.apply((system.observability(N) @ x0).reshape(N, P))
    T = 8
    res = SecureDecoder(system, T, method="lad").decode(Y[:T])
    assert not attack.mask[:T].any()
    assert not res.attacked.any() and res.success
    np.testing.assert_allclose(res.x0, x0, atol=1e-9)


# -- survivors of mutmut on attacks.py ---------------------------------------------------------
def test_noise_is_zero_mean_and_drawn_per_sensor():
    a = gaussian_noise(4000, P, [0, 1, 2, 4], 2.0, count=2, rng=3)
    v = a.values[a.mask]
    assert abs(v.mean()) < 5 * 2.0 / np.sqrt(v.size)  # zero mean (a shifted mean fails)
    assert v.std() == pytest.approx(2.0, rel=0.05)
    per_step = a.values[a.mask].reshape(-1, 2)  # two noisy sensors per step: independent draws
    assert np.all(per_step[:, 0] != per_step[:, 1])
    assert abs(np.corrcoef(per_step.T)[0, 1]) < 0.1


def test_sinusoid_defaults_start_at_step_0_with_phase_0():
    s = sinusoid(N, P, 1, 2.0, period=8.0)
    np.testing.assert_allclose(s.values[:, 1], 2.0 * np.sin(2 * np.pi * np.arange(N) / 8.0))
    assert s.mask[:, 1].all() and not s.mask[:, [0, 2, 3, 4]].any()


def test_replay_of_a_single_sensor_record():
    rec = np.arange(12.0).reshape(12, 1)
    a = replay(rec, [0], start=2, n_steps=12)
    np.testing.assert_array_equal(a.values[:, 0], np.where(np.arange(12) >= 2, rec[:, 0], 0.0))
    assert a.replaced[2:].all() and not a.replaced[:2].any()


@pytest.mark.parametrize(("call", "message"), [
    (lambda: ramp(5, 0, 0, 1.0), r"n_sensors must be in \[1, inf\]; got 0"),
    (lambda: sinusoid(5, 3, 0, np.inf, 4.0), "amplitude must be a finite number; got inf"),
    (lambda: sinusoid(5, 3, 0, 1.0, 4.0, phase=np.nan), "phase must be a finite number; got nan"),
    (lambda: replay(np.ones((5, 3)), [0], n_steps=0), r"n_steps must be in \[1, inf\]; got 0"),
])
def test_bad_attack_parameters_are_named(call, message):
    from secest import InputError

    with pytest.raises(InputError, match=message):
        call()


def test_apply_keeps_missing_measurements_missing():
    a = bias(4, 3, [1], 2.0)
    Y = np.ones((4, 3))
    Y[2, 0] = np.nan
    out = a.apply(Y)
    assert np.isnan(out[2, 0]) and np.all(out[:, 1] == 3.0)
    y = np.array([np.nan, 1.0, 1.0])
    out1 = a.apply(y, k=1)
    assert np.isnan(out1[0]) and out1[1] == 3.0
    with pytest.raises(ValueError, match="read-only"):
        a.mask[0, 0] = True


def test_stealthy_defaults_and_sensor_pool():
    from secest.attacks import stealthy

    A = np.diag([0.6, 0.75, 0.9])
    C = np.random.default_rng(2).normal(size=(P, 3))
    system = LTISystem(A, C)
    a = stealthy(system, 10, 2, rng=4)
    z = np.linalg.lstsq(system.observability(10)[a.mask.ravel()], a.values[a.mask], rcond=None)[0]
    assert np.linalg.norm(z) == pytest.approx(1.0)  # default scale: a unit offset
    b = stealthy(system, 10, 1, sensors=[3, 4], rng=4)
    assert not b.mask[:, :3].any() and np.all(b.mask.sum(axis=1) == 1)
