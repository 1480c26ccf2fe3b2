"""GPS spoofing on the 8-measurement set, short: the default KF+SE is at least as good as the
gated Kalman filter in both estimator models, and every row flies on the same noise."""

import dataclasses

import numpy as np
import pytest

from secest.experiments.gps import run_gps
from secest.scenarios import load_scenario


def _eight(duration: float, **estimator):
    s = load_scenario("gps_spoofing")
    sets = {"8": s.model.measurement_sets["8"]}
    return s.replace(duration=duration, model=dataclasses.replace(s.model, measurement_sets=sets),
                     estimator=dataclasses.replace(s.estimator, **estimator))


@pytest.fixture(scope="module")
def runs():
    s = _eight(5.0)  # 200 steps, T = 37: the first window at step 36
    return {model: run_gps(s, model=model).metrics["8"] for model in ("closed-loop", "open-loop")}


def test_kfse_is_not_behind_the_gated_kf_in_the_closed_loop_model(runs):
    # the paper's model: every window is off-model by B G (x_hat - x) and its l1 answer flags
    # more than q = 3 sensors at a step; the filter does not act on it and flies as the gated
    # KF (before the bound, the windows' flags dropped 7 of 8 sensors and it fell behind)
    m = runs["closed-loop"]
    for key in ("path_error", "max_deviation"):
        assert m["KF+SE"][key] <= m["KF (gated)"][key] * (1 + 1e-9)


def test_kfse_beats_the_gated_kf_in_the_open_loop_model(runs):
    # the exact model: the first window's fusion from the prior drops the p_z entry the gate let
    # in at step 0 (the gated KF keeps its 1.1 m z error for good: the gate then rejects every
    # clean p_z) and leaves p_x, attacked at every step, out (before, the start from the window
    # took p_x from its attacked rows and fell behind)
    m = runs["open-loop"]
    assert m["KF+SE"]["path_error"] < 0.6 * m["KF (gated)"]["path_error"]
    assert m["KF+SE"]["max_deviation"] < m["KF (gated)"]["max_deviation"]


def test_every_row_flies_on_the_same_noise():
    # with a gate no innovation reaches, KF (gated) is the KF: the same path to the last bit
    # only if both rows drew the same noise (a spent SeedSequence gave each row other noise)
    r = run_gps(_eight(1.0, gate=1e6), model="open-loop")
    np.testing.assert_array_equal(r.arrays["states_KF_8"], r.arrays["states_KF_gated_8"])
