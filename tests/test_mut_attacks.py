"""The attack generators' contracts that mutation testing found unpinned: every input check's
exact message at both ends of its range, the defaults (``scale``, ``start``), the adversaries'
sensor pool, seeding and tie order, and the read-only record.

Expected values come from the docstrings: ranges are the documented ``[low, high]``, and the
adversaries' entries are ``Φ z`` on the largest ``|Φ z|`` (ties by step, then sensor), checked
against a least-squares recovery of ``z`` and against the order written out by hand.
"""

import re

import numpy as np
import pytest

from secest import InputError, LTISystem
from secest.attacks import Attack, budget_adversary, burst, combine, ramp, replay, stealthy


def _raises(message, fn, *args, **kwargs):
    with pytest.raises(InputError, match=f"^{re.escape(message)}$"):
        fn(*args, **kwargs)


def _system():
    A = np.array([[0.9, 0.2], [0.0, 0.7]])
    C = np.array([[1.0, 0.0], [0.3, 1.0], [-0.5, 0.8]])
    return LTISystem(A, C)


# -- burst ---------------------------------------------------------------------------------------

def test_burst_std_is_checked_by_name():
    _raises("std must be a positive finite number; got 0.0", burst, 5, 3, 1, 0.0, n_bursts=1)


@pytest.mark.parametrize(("kwargs", "got"), [
    ({"n_bursts": 1, "steps": [0]}, "['n_bursts', 'steps']"),
    ({"steps": [0], "budget": 2}, "['steps', 'budget']"),
    ({"n_bursts": 1, "budget": 2}, "['n_bursts', 'budget']"),
    ({}, "none"),
])
def test_burst_names_what_was_given_when_not_exactly_one_count(kwargs, got):
    _raises(f"burst needs exactly one of n_bursts, steps, budget; got {got}",
            burst, 5, 3, 1, 1.0, **kwargs)


@pytest.mark.parametrize("steps", [3, "01", 2.5])
def test_burst_steps_must_be_a_sequence(steps):
    _raises(f"steps must be a sequence of step indices; got {steps!r}",
            burst, 5, 3, 1, 1.0, steps=steps)


@pytest.mark.parametrize("bad", [-1, 5])
def test_burst_steps_entries_are_in_the_window(bad):
    _raises(f"steps entry must be in [0, 4]; got {bad}", burst, 5, 3, 1, 1.0, steps=[bad])


def test_burst_steps_at_both_ends_of_the_window_are_accepted():
    a = burst(5, 3, 2, 1.0, steps=[0, 4], rng=0)
    np.testing.assert_array_equal(a.mask.sum(axis=1), [2, 0, 0, 0, 2])


@pytest.mark.parametrize("bad", [0, 16])
def test_burst_budget_is_in_one_to_all_entries(bad):
    _raises(f"budget must be in [1, 15]; got {bad}", burst, 5, 3, 3, 1.0, budget=bad)


@pytest.mark.parametrize(("budget", "per_step"), [(1, [1]), (15, [3, 3, 3, 3, 3]),
                                                  (7, [3, 3, 1])])
def test_burst_budget_gives_exactly_that_many_entries(budget, per_step):
    """⌈budget/size⌉ steps, the last with the remainder; budget = N·size uses every step."""
    a = burst(5, 3, 3, 1.0, budget=budget, rng=1)
    counts = a.mask.sum(axis=1)
    assert int(counts.sum()) == budget
    assert sorted(counts[counts > 0].tolist(), reverse=True) == per_step


def test_burst_budget_needing_more_steps_than_the_window_is_refused():
    _raises("budget=6 in bursts of size=1 needs 6 steps; expected at most n_steps=5",
            burst, 5, 3, 1, 1.0, budget=6)


@pytest.mark.parametrize("bad", [0, 6])
def test_burst_n_bursts_is_in_one_to_the_window(bad):
    _raises(f"n_bursts must be in [1, 5]; got {bad}", burst, 5, 3, 1, 1.0, n_bursts=bad)


@pytest.mark.parametrize("n", [1, 5])
def test_burst_n_bursts_at_both_ends(n):
    a = burst(5, 3, 2, 1.0, n_bursts=n, rng=2)
    assert int((a.mask.sum(axis=1) == 2).sum()) == n and int(a.mask.sum()) == 2 * n


# -- adversaries ---------------------------------------------------------------------------------

def test_adversary_windows_are_checked_by_name():
    _raises("n_steps must be in [1, inf]; got 0", budget_adversary, _system(), 0, 1)
    _raises("n_steps must be in [1, inf]; got 0", stealthy, _system(), 0, 1)
    a = budget_adversary(_system(), 1, 1, rng=0)  # one step is a window
    assert a.mask.shape == (1, 3) and int(a.mask.sum()) == 1


@pytest.mark.parametrize("bad", [0, 4])
def test_budget_adversary_max_per_step_is_in_one_to_the_sensors(bad):
    _raises(f"max_per_step must be in [1, 3]; got {bad}",
            budget_adversary, _system(), 4, 2, max_per_step=bad)


@pytest.mark.parametrize("bad", [0, 13])
def test_budget_adversary_budget_is_in_one_to_all_entries(bad):
    _raises(f"budget must be in [1, 12]; got {bad}", budget_adversary, _system(), 4, bad)


def test_budget_adversary_budget_and_cap_at_their_smallest():
    a = budget_adversary(_system(), 4, 1, max_per_step=1, rng=0)
    assert int(a.mask.sum()) == 1


def test_budget_adversary_default_scale_is_a_unit_offset():
    """With every entry attacked the values are Φ z itself: z recovered by least squares has
    the documented default norm, scale = 1."""
    system, N = _system(), 6
    a = budget_adversary(system, N, N * 3, rng=4)
    assert a.mask.all()
    z = np.linalg.lstsq(system.observability(N), a.values.ravel(), rcond=None)[0]
    assert np.linalg.norm(z) == pytest.approx(1.0, rel=1e-12)
    b = budget_adversary(system, N, N * 3, scale=2.5, rng=4)
    np.testing.assert_allclose(b.values, 2.5 * a.values, rtol=1e-12)


def test_budget_adversary_is_reproducible_from_its_seed():
    a, b = (budget_adversary(_system(), 5, 4, rng=9) for _ in range(2))
    np.testing.assert_array_equal(a.values, b.values)
    np.testing.assert_array_equal(a.mask, b.mask)


def test_budget_adversary_uses_only_the_given_sensors():
    a = budget_adversary(_system(), 5, 5, sensors=[1], rng=3)
    assert a.mask[:, 1].all() and not a.mask[:, [0, 2]].any()


def test_stealthy_attacks_q_sensors_at_every_step_even_when_q_equals_the_window():
    """budget = q·N entries: q per step whatever N (here N = q = 2)."""
    a = stealthy(_system(), 2, 2, rng=0)
    np.testing.assert_array_equal(a.mask.sum(axis=1), [2, 2])


def test_ties_in_phi_z_are_broken_by_step_then_sensor():
    """A = −1 and C = (1, 1, 2)ᵀ: |Φ z| is 2 on sensor 2 and 1 on sensors 0 and 1 at every
    step. With a budget of N + 3 the attack takes sensor 2 at all N steps, then the first three
    of the ties in (step, sensor) order: (0, 0), (0, 1), (1, 0)."""
    system = LTISystem(-np.eye(1), np.array([[1.0], [1.0], [2.0]]))
    N = 12
    a = budget_adversary(system, N, N + 3, z=[1.0])
    expected = np.zeros((N, 3), dtype=bool)
    expected[:, 2] = True
    expected[0, :2] = True
    expected[1, 0] = True
    np.testing.assert_array_equal(a.mask, expected)
    signs = (-1.0) ** np.arange(N)
    np.testing.assert_array_equal(a.values[:, 2], 2 * signs)


def test_phi_z_overflow_is_an_input_error():
    system = LTISystem(np.eye(2), np.array([[1e200, 1e200]]))
    _raises("Φ z overflows float64 (max |z| = 1e+200); expected a smaller z or scale",
            budget_adversary, system, 2, 1, z=[1e200, -1e200])


# -- the attack record ---------------------------------------------------------------------------

def test_attack_checks_are_named():
    _raises("values must be a 2-D array; got shape (3,)", Attack, np.zeros(3), np.zeros(3, bool))
    _raises("values is non-zero outside mask; expected zeros where mask is False",
            Attack, np.ones((2, 2)), np.zeros((2, 2), bool))
    _raises("replaced has entries outside mask; expected a subset of mask",
            Attack, np.zeros((2, 2)), np.zeros((2, 2), bool), np.eye(2, dtype=bool))
    _raises("combine needs at least one Attack; got none", combine)


def test_attack_arrays_are_read_only():
    a = Attack(np.zeros((2, 2)), np.eye(2, dtype=bool), np.eye(2, dtype=bool))
    for name in ("values", "mask", "replaced"):
        assert not getattr(a, name).flags.writeable, name


def test_apply_one_step_checks_its_row():
    a = Attack(np.zeros((2, 2)), np.zeros((2, 2), bool))
    _raises("y has 3 entries; expected n_sensors=2 (shape (2), got (3,))", a.apply, np.zeros(3),
            k=0)
    _raises("y must be a 1-D array; got shape (1, 2)", a.apply, np.zeros((1, 2)), k=0)


def test_replay_starts_at_step_0_by_default():
    rec = np.arange(8.0).reshape(4, 2)
    a = replay(rec, 1)
    np.testing.assert_array_equal(a.replaced[:, 1], True)
    np.testing.assert_array_equal(a.apply(np.zeros((4, 2)))[:, 1], rec[:, 1])


def test_replay_needs_its_sensors_named():
    """Unlike the generators whose sensors default to all, replay has no default: None is an
    error, not every sensor."""
    _raises("sensors must be a sensor index or a sequence of them; got None",
            replay, np.zeros((4, 2)), None)


def test_attack_sizes_up_to_max_attack_are_accepted_and_the_reach_is_named():
    """|value| · steps <= MAX_ATTACK passes at equality; the message names the steps when there
    are more than one (a ramp over 2 steps reaches 2·slope)."""
    from secest.attacks import MAX_ATTACK, bias

    assert bias(3, 2, 0, MAX_ATTACK).values[0, 0] == MAX_ATTACK
    _raises("slope=6e+299 is too large; expected |slope| · 2 steps <= MAX_ATTACK=1e+300 (the "
            "attack must stay inside the float range)", ramp, 4, 2, 0, 6e299, start=2)
