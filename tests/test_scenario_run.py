"""Scenario runs: the checks that stop a run before it simulates, each with its message."""

import dataclasses

import numpy as np
import pytest

from secest import InputError, LTISystem
from secest.experiments import scenario as run
from secest.scenarios import load_scenario


def test_attack_target_or_noise_sensor_not_measured_is_named():
    s = load_scenario("mitm")
    sensors = ("p_x", "p_y", "p_z")
    rng = np.random.default_rng(0)
    bad_target = s.replace(attack=dataclasses.replace(s.attack, target="p_q"))
    with pytest.raises(InputError, match=r"\[attack\].target names 'p_q', which is not measured; "
                                         r"measured: \('p_x', 'p_y', 'p_z'\)"):
        run._attack(bad_target, sensors, 10, 0.1, rng)
    bad_pool = s.replace(attack=dataclasses.replace(s.attack, target="p_x", noise_from=("v_x",)))
    with pytest.raises(
        InputError,
        match=r"\[attack\].noise_from names 'v_x', "
        r"which is not measured",
    ):
        run._attack(bad_pool, sensors, 10, 0.1, rng)


def test_no_theorem_horizon_asks_for_one():
    s = load_scenario("mitm").replace(duration=0.5)
    # repeated eigenvalues: Theorem 1 does not apply, so it gives no horizon
    system = LTISystem(np.eye(2) * 0.5, np.eye(2))
    with pytest.raises(InputError, match=r"Theorem 1 gives no horizon for the test design \(.*\); "
                                         r"set \[estimator\].horizon to a number"):
        run._q_and_horizon(s, system, "the test design")


def test_too_many_random_extra_sensors_is_rejected_before_simulating():
    s = load_scenario("mitm").replace(duration=0.5)
    s = s.replace(model=dataclasses.replace(s.model, random_extra=99))
    with pytest.raises(InputError, match=r"\[model\].random_extra must be at most \d+; got 99"):
        run.run_scenario(s)
