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
        run.make_attack(bad_target, sensors, 10, 0.1, rng)
    bad_pool = s.replace(attack=dataclasses.replace(s.attack, target="p_x", noise_from=("v_x",)))
    with pytest.raises(
        InputError,
        match=r"\[attack\].noise_from names 'v_x', "
        r"which is not measured",
    ):
        run.make_attack(bad_pool, sensors, 10, 0.1, rng)


def test_no_theorem_horizon_asks_for_one():
    s = load_scenario("mitm").replace(duration=0.5)
    # repeated eigenvalues: Theorem 1 does not apply, so it gives no horizon
    system = LTISystem(np.eye(2) * 0.5, np.eye(2))
    with pytest.raises(InputError, match=r"Theorem 1 gives no horizon for the test design \(.*\); "
                                         r"set \[estimator\].horizon to a number"):
        run.q_and_horizon(s, system, "the test design")


def test_too_many_random_extra_sensors_is_rejected_before_simulating():
    s = load_scenario("mitm").replace(duration=0.5)
    s = s.replace(model=dataclasses.replace(s.model, random_extra=99))
    with pytest.raises(InputError, match=r"\[model\].random_extra must be at most \d+; got 99"):
        run.run_scenario(s)


def test_every_row_is_scored_on_the_same_steps(monkeypatch):
    # where l0 cannot answer the first window, no row is scored there, not only SE (l0)
    # (recomputed here from the run's arrays; per-row scoring would score the KFs from T − 1).
    # The unanswered window is made, not drawn: which draw l0 fails on moves with the last bits
    # of the secure design (CPU, BLAS), so l0's first answer is replaced by a failed one.
    import dataclasses as dc

    from secest.decoders import DecodeStatus
    from secest.experiments import mitm
    from secest.models import quadrotor

    real = mitm.decode_stream

    def first_l0_window_fails(system, T, method, tol, Ys, options=None):
        out = real(system, T, method, tol, Ys, options)
        if method != "l0":
            return out
        results = list(out.results)
        first = results[T - 1]
        nan = np.full_like(first.x0, np.nan)
        results[T - 1] = dc.replace(first, x0=nan, x_end=nan, attack=np.zeros_like(first.attack),
                                    attacked=np.zeros_like(first.attacked), success=False,
                                    status=DecodeStatus.NO_EXPLANATION)
        return dc.replace(out, results=tuple(results))

    monkeypatch.setattr(mitm, "decode_stream", first_l0_window_fails)
    r = run.run_mitm(load_scenario("mitm").replace(duration=2.0), extra=("v_x", "v_y"),
                     lqr_loop=False)
    a, T = r.arrays, r.info["horizon"]
    answered = np.isfinite(a["x_SE_l0"]).all(axis=1)
    assert r.metrics["SE (l0)"]["unanswered_windows"] == 1 and not answered[T - 1]
    steps = np.flatnonzero(answered)
    assert steps[0] == T and r.info["scored_steps"] == steps.size == len(answered) - T
    pos = [quadrotor().state_names.index(k) for k in ("p_x", "p_y", "p_z")]
    for name, key in (("KF", "x_KF"), ("KF (gated)", "x_KF_gated"), ("KF+SE", "x_KFSE"),
                      ("SE (l0)", "x_SE_l0"), ("KF+SE (paper)", "x_KFSE_paper")):
        err = a[key][steps][:, pos] - a["states"][steps][:, pos]
        expected = float(np.sqrt(np.mean(np.sum(err**2, axis=1))))
        assert r.metrics[name]["position_rmse"] == pytest.approx(expected, rel=1e-12), name


def test_filters_assume_the_scenarios_noise_and_q_may_be_zero():
    # [estimator].kf_*_std = 0 means "the truth's" ([noise]): MITM's flight has no process
    # noise, so its filters' Q is 0; R must be positive definite, so a noiseless flight's
    # filters assume R_FALLBACK_STD
    from secest.experiments.config import R_FALLBACK_STD, filter_noise

    s = load_scenario("mitm")
    Q, R = filter_noise(s, 10, 5)
    np.testing.assert_array_equal(Q, np.zeros(10))
    np.testing.assert_array_equal(R, np.full(5, s.noise.measurement_std**2))
    tuned = s.replace(estimator=dataclasses.replace(s.estimator, kf_process_std=2e-3))
    np.testing.assert_array_equal(filter_noise(tuned, 10, 5)[0], np.full(10, 4e-6))
    quiet = s.replace(noise=dataclasses.replace(s.noise, measurement_std=0.0))
    np.testing.assert_array_equal(filter_noise(quiet, 10, 5)[1], np.full(5, R_FALLBACK_STD**2))
    gps = load_scenario("gps_spoofing")
    Q_gps = filter_noise(gps, 10, 8)[0]
    np.testing.assert_array_equal(Q_gps, np.full(10, gps.noise.process_std**2))
