"""The exact support check, the budget form and the sensor-loss report at the edges mutation
testing found unpinned: zero rows, tiny late rows of a one-state system, the default
enumeration limit, and every horizon check's message.

Expected supports are counted by hand from Φ's exact structure (which rows are zero), not from
the function under test.
"""

import re

import numpy as np
import pytest

from secest import InputError, LTISystem
from secest.analysis import certified_budget, min_support_over_window, sensor_loss_conditioning


def _raises(message, fn, *args, **kwargs):
    with pytest.raises(InputError, match=f"^{re.escape(message)}$"):
        fn(*args, **kwargs)


def test_a_one_state_system_counts_tiny_late_rows_relative_to_themselves():
    """A = 0.01: row k of sensor j is c_j·0.01^k, down to 3e-10 at T = 6 — never zero, so every
    z ≠ 0 (a scalar) has Φz non-zero on both non-zero sensors at every step: 2T. The rule is
    the docstring's, |Φ_j z| > SUPPORT_RTOL·‖Φ_j‖‖z‖, the same for n = 1 as for n ≥ 2."""
    system = LTISystem(np.array([[0.01]]), np.array([[1.0], [0.0], [3.0]]))
    for T in (1, 4, 6):
        assert min_support_over_window(system, T) == 2 * T


def test_zero_rows_are_outside_every_support():
    """Sensor 1 reads nothing (C row 0): Φz is 0 there for every z. z = (0, 1) is seen by sensor
    2 alone, so the minimum is T."""
    system = LTISystem(np.diag([0.5, 0.7]), np.array([[1.0, 0.0], [0.0, 0.0], [0.0, 1.0]]))
    for T in (1, 2, 5):
        assert min_support_over_window(system, T) == T


def test_the_default_enumeration_limit_is_200_000_subsets():
    rng = np.random.default_rng(0)
    system = LTISystem(np.diag([0.5, 0.6, 0.7]), rng.normal(size=(7, 3)))
    _raises("horizon=100 gives 244650 row subsets for n=3; expected at most max_subsets=200000 "
            "(the exact check is for small systems)", min_support_over_window, system, 100)


def test_certified_budget_checks_its_horizon():
    system = LTISystem(np.array([[0.5]]), np.array([[1.0], [2.0], [3.0]]))
    _raises("horizon must be in [1, inf]; got 0", certified_budget, system, 0)
    # one step is a horizon: p = 3, q = 1, supports 3: Theorem 1's horizon for q = 1 is 1
    assert certified_budget(system, 1) == (1, 1)


def test_sensor_loss_conditioning_checks_its_horizon():
    system = LTISystem(np.diag([0.5, 0.7]), np.eye(2))
    _raises("horizon must be in [1, inf]; got 0", sensor_loss_conditioning, system, 0, 1)
