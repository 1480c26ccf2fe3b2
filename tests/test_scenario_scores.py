"""A scenario's decoder scores where the answer is known: the paper's random-sensor attack alone.

Gaussian noise (5 m) on one randomly chosen sensor per step, nothing else (the target's signal
has amplitude 0), q = 1 on five sensors: inside what the l1 decoder handles, so nearly every
window is decoded exactly — its attack estimate within ``attack_tol`` (6σ) of the true attack
on every entry — and the SE's position error is at the noise level. Measured on this seed: 0.889
of the SE windows exact with the default (conditioning) design, 0.978 with the earlier margin
design; 1.0 on the LQR loop. A score computed wrongly (hard-wired, or from the wrong windows)
fails here. The CLI's metrics.json is what is read.
"""

import dataclasses
import json

import pytest

from secest.cli import main
from secest.experiments.scenario import scenario_toml
from secest.scenarios import load_scenario


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    s = load_scenario("mitm").replace(duration=1.5)
    s = s.replace(
        attack=dataclasses.replace(s.attack, signal="sinusoid", amplitude=0.0, period=1.0,
                                   noise_std=5.0, noise_count=1, noise_from=()),
        estimator=dataclasses.replace(s.estimator, q=1, compare_methods=()),
    )
    tmp = tmp_path_factory.mktemp("scores")
    cfg = tmp / "random_sensor.toml"
    cfg.write_text(scenario_toml(s))
    assert main(["run", str(cfg), "--out", str(tmp / "o")]) == 0
    return json.loads((tmp / "o" / "metrics.json").read_text())


def test_l1_decodes_nearly_every_window_exactly(run):
    metrics = run["metrics"]
    se = metrics["SE"]
    assert se["exact_window_fraction"] > 0.8
    assert se["position_rmse"] < 0.05  # noise level (σ = 0.01 m), not the attack's 5 m
    # Algorithm 1 decodes with the SE's l1 (the default KF+SE decodes with l0)
    assert metrics["KF+SE (paper)"]["exact_window_fraction"] == se["exact_window_fraction"]
    assert run["info"]["exact_window_fraction_lqr_loop"] > 0.9


def test_the_kf_without_the_decoder_is_pulled_away(run):
    metrics = run["metrics"]
    assert metrics["KF"]["position_rmse"] > 10 * metrics["SE"]["position_rmse"]
