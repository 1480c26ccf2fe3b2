"""`secest replay` on the two real PX4 logs in tests/data, and the pieces it is built from."""

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

from secest import InputError
from secest.cli import main
from secest.telemetry import replay as rp
from secest.telemetry.flight_model import nearest_on_grid
from secest.telemetry.ulog import project, read_ulog

DATA = Path(__file__).resolve().parent / "data"
MOTOR = DATA / "motor_failure_trim.ulg"
EKF = DATA / "ekf_failure_trim.ulg"


@pytest.fixture(scope="module")
def motor_d(tmp_path_factory):
    out = tmp_path_factory.mktemp("replay") / "motor_d"
    return out, main(["replay", str(MOTOR), "--axis", "d", "--out", str(out)])


def test_motor_failure_vertical_secure_beats_the_plain_kf(motor_d, capsys):
    out, code = motor_d
    assert code == 0
    metrics = json.loads((out / "metrics.json").read_text())
    est = metrics["estimators"]
    assert {"KF", "KF (gated)"} <= set(est) and any("SE" in k for k in est)
    best_secure = min(v["rmse_m"] for k, v in est.items() if "SE" in k)
    assert best_secure * 5 <= est["KF"]["rmse_m"], est  # the target: >= 5x closer
    assert est["SE"]["rmse_m"] < 1.0 < 5.0 < est["KF"]["rmse_m"]
    # KF+SE too (measured 1.04 m): with SecureKalmanFilter's 5-sigma gate it drifted ~1 km
    assert est["KF+SE"]["rmse_m"] < 1.5, est
    for row in est.values():
        assert set(row) == {"rmse_m", "max_m", "us_per_window"} and row["us_per_window"] > 0
    axis = metrics["axes"]["d"]
    assert axis["sensors"] == ["gps0.pos", "gps0.vel", "baro.pos", "range.pos"]
    assert axis["correctable_q"] == 1 and axis["position_sources"] == 3
    assert metrics["simulated"] == [] and metrics["sensors"] == {"d": axis["sensors"]}
    assert "not ground truth" in metrics["reference"]
    assert any("IMU logged at" in w and "< 50 Hz" in w for w in metrics["warnings"])
    assert sorted(p.name for p in out.iterdir()) == ["metrics.json", "replay.npz", "replay_d.png"]
    with np.load(out / "replay.npz") as z:
        Y, Yc, sensors = z["d_Y"], z["d_Y_clean"], list(z["d_sensors"])
        t = z["t"]
        e = Y - Yc
    # the default attack: a 1 m/s ramp on gps0.pos from 10 s after t0 (where GPS reported)
    ramp = e[:, sensors.index("gps0.pos")]
    k = np.flatnonzero(np.isfinite(ramp) & (t - t[0] > 12.0))[:5]
    dt = 0.1
    np.testing.assert_allclose(ramp[k], 1.0 * dt * (np.rint((t[k] - t[0]) / dt) - 100 + 1),
                               atol=1e-9)
    assert np.all(e[: 100][np.isfinite(e[:100])] == 0)  # clean lead-in


def test_replay_prints_sensors_and_q_before_the_table(motor_d, capsys):
    out, _ = motor_d
    code = main(["replay", str(MOTOR), "--axis", "d", "--out", str(out), "--no-plot",
                 "--t1", "30"])
    assert code == 0
    captured = capsys.readouterr()
    lines = captured.out.splitlines()
    assert lines[0] == ("axis d: gps0.pos, gps0.vel, baro.pos, range.pos; 3 position source(s), "
                        "correctable q = 1 at T = 11")
    assert lines[1].split() == ["estimator", "rmse_m", "max_m", "us/window"]
    assert "secest: warning: IMU logged at" in captured.err


def test_ekf_failure_horizontal_with_simulated_receivers(tmp_path, capsys):
    out = tmp_path / "ekf_n"
    assert main(["replay", str(EKF), "--axis", "n", "--sim-receivers", "2", "--t0", "5",
                 "--t1", "40", "--out", str(out), "--no-plot"]) == 0
    captured = capsys.readouterr()
    assert "sim1.pos (simulated), sim2.pos (simulated)" in captured.out
    assert "accelerometer clipping at 25.0-26.5 s, 27.4-28.6 s, 36.0-36.6 s" in captured.err
    assert "no attack on position is correctable" not in captured.err
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["simulated"] == ["sim1.pos", "sim2.pos"]
    assert metrics["axes"]["n"]["correctable_q"] == 1
    est = metrics["estimators"]
    assert est["SE"]["rmse_m"] * 3 < est["KF"]["rmse_m"]
    # without the simulated receivers the axis has one position source: warned, q = 0
    assert main(["replay", str(EKF), "--axis", "n", "--t0", "5", "--t1", "20",
                 "--out", str(tmp_path / "plain"), "--no-plot"]) == 0
    err = capsys.readouterr().err
    assert ("axis n: 1 independent position source(s) <= 2q = 2: no attack on position is "
            "correctable") in err


def test_both_gps_schemas_land_on_the_reference():
    """Old (lat ×1e7, motor_failure) and new (degrees, ekf_failure) schemas give local NED
    positions that track the EKF's own within metres."""
    for path in (MOTOR, EKF):
        log = read_ulog(path)
        g, ref = log.gps[0], log.reference
        ok = np.isfinite(g.pos[:, 0]) & (g.t > ref.t[0]) & (g.t < ref.t[-1])
        for i in range(2):
            err = g.pos[ok, i] - np.interp(g.t[ok], ref.t, ref.pos[:, i])
            assert np.median(np.abs(err)) < 3.0, (path.name, i)
        assert log.delays_ms["gps"] == 110.0  # EKF2_GPS_DELAY of both logs


def test_project_against_the_great_circle():
    north, east = project(np.array([47.001]), np.array([8.0]), 47.0, 8.0)
    np.testing.assert_allclose(north, 6_371_000.0 * np.radians(0.001), rtol=1e-9)
    np.testing.assert_allclose(east, 0.0, atol=1e-9)
    north, east = project(np.array([0.0]), np.array([0.001]), 0.0, 0.0)
    np.testing.assert_allclose(east, 6_371_000.0 * np.radians(0.001), rtol=1e-9)


def test_known_input_rotates_specific_force_to_ned():
    """Hover (f = [0, 0, -g] body, level) gives zero; a yaw of 90° turns body x into east."""
    log = read_ulog(MOTOR)
    t = np.linspace(0.0, 2.0, 201)
    yaw90 = np.tile([np.cos(np.pi / 4), 0.0, 0.0, np.sin(np.pi / 4)], (t.size, 1))
    accel = np.tile([1.5, 0.0, -rp.GRAVITY], (t.size, 1))
    fake = dataclasses.replace(log, imu_t=t, accel_body=accel, accel_clipping=None,
                               att_t=t, att_q=yaw90)
    u = rp.known_input(fake, np.arange(0.0, 1.9, 0.1), 0.1)
    np.testing.assert_allclose(u, np.tile([0.0, 1.5, 0.0], (u.shape[0], 1)), atol=1e-12)


def test_bin_takes_the_nearest_sample_per_step():
    grid = np.arange(0.0, 1.0, 0.1)
    out = nearest_on_grid(np.array([0.01, 0.04, 0.26, 0.33, 2.0]),
                          np.array([1.0, 2.0, 3.0, 4.0, 5.0]), grid, 0.1)
    expected = np.full(grid.size, np.nan)
    expected[0] = 1.0  # 0.01 is nearer to 0.0 than 0.04
    expected[3] = 4.0  # 0.33 is nearer to 0.3 than 0.26; 2.0 is past the grid
    np.testing.assert_array_equal(out, expected)


def test_correctable_q_is_exact_for_the_axis_model():
    noise = np.full(4, 0.1)
    m = rp.axis_model("d", ["g.pos", "g.vel", "b.pos", "r.pos"], noise, dt=0.1, bias=True,
                      horizon=11)
    assert (m.position_sources, m.correctable_q) == (3, 1)
    m = rp.axis_model("n", ["g.pos", "g.vel"], noise[:2], dt=0.1, bias=True, horizon=11)
    assert (m.position_sources, m.correctable_q) == (1, 0)


def test_a_log_without_a_gps_fix_is_refused():
    log = read_ulog(MOTOR)
    g = log.gps[0]
    nofix = dataclasses.replace(g, pos=np.full_like(g.pos, np.nan))
    with pytest.raises(InputError, match=r"no GPS fix \(fix_type >= 3\) between"):
        rp.check_log(dataclasses.replace(log, gps=(nofix,)), 0.0, 40.0)


@pytest.mark.parametrize(
    ("content", "message"),
    [
        ('[attack]\nsignal = "ramp"\ntarget = "p_x"\nslope = 1.0\nstart = 10.0\n',
         r"\[attack\]\.target 'p_x' is not a sensor of this axis; expected one of \['gps0.pos'"),
        ('[attack]\nsignal = "step"\n', r"\[attack\]\.signal must be 'ramp' or 'sinusoid'"),
        ('[attack]\nsignl = "ramp"\n', r"unknown key\(s\) \['signl'\]"),
        ('name = "x"\n', r"no \[attack\] table"),
        ('[attack]\nsignal = "ramp"\ntarget = "gps0.pos"\nslope = 1.0\nstart = 999.0\n',
         r"\[attack\]\.start 999 s is outside the replay; expected > 0"),
        ('[attack]\nsignal = "ramp"\ntarget = "gps0.pos"\nslope = 1.0\n',
         r"\[attack\]\.start 0 s is outside the replay; expected > 0 \(the clean lead-in"),
    ],
)
def test_bad_attack_files_exit_2_with_one_line(tmp_path, capsys, content, message):
    import re

    attack = tmp_path / "attack.toml"
    attack.write_text(content)
    out = tmp_path / "out"
    assert main(["replay", str(MOTOR), "--axis", "d", "--attack", str(attack),
                 "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and re.search(message, err), err
    assert not out.exists()


def test_an_attack_file_drives_the_replay(tmp_path):
    attack = tmp_path / "attack.toml"
    attack.write_text('[attack]\nsignal = "sinusoid"\ntarget = "baro.pos"\namplitude = 3.0\n'
                      'period = 4.0\nstart = 5.0\n')
    out = tmp_path / "out"
    assert main(["replay", str(MOTOR), "--axis", "d", "--attack", str(attack), "--t1", "25",
                 "--out", str(out), "--no-plot"]) == 0
    with np.load(out / "replay.npz") as z:
        e = z["d_Y"] - z["d_Y_clean"]
        sensors = list(z["d_sensors"])
    hit = np.flatnonzero(np.nan_to_num(np.abs(e)).sum(axis=0) > 0)
    assert [sensors[i] for i in hit] == ["baro.pos"]  # no noise_std: the sinusoid only
    assert np.nanmax(np.abs(e)) <= 3.0 + 1e-9 and np.nanmax(np.abs(e)) > 2.5


def test_not_a_ulog(tmp_path, capsys):
    bad = tmp_path / "x.ulg"
    bad.write_bytes(b"not a log")
    assert main(["replay", str(bad), "--out", str(tmp_path / "o")]) == 2
    assert "not a readable ULog file" in capsys.readouterr().err


@pytest.mark.parametrize(
    ("option", "message"),
    [
        # a model rate of 1 GHz asked for a 289 GiB grid (was an internal MemoryError)
        (["--rate", "1e9"], r"^secest: error: --rate must be at most 1000 Hz \(a PX4 log's "
                            r"fastest topics\); got 1e\+09$"),
        (["--t0", "nan"], r"^secest: error: --t0 nan --t1 [0-9.]+: expected lo <= t0 < t1"),
        (["--horizon", "1"], r"^secest: error: --horizon must be in \[2, inf\]; got 1$"),
    ],
)
def test_bad_replay_options_exit_2_with_one_line(tmp_path, capsys, option, message):
    import re

    out = tmp_path / "out"
    assert main(["replay", str(MOTOR), "--axis", "d", "--out", str(out), *option]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and re.search(message, err.strip()), err
    assert not out.exists()
