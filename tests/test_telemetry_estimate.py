"""`secest estimate`: a simulated system written to CSV, decoded by the command and, separately,
by SecureDecoder on the same arrays; bad files rejected with one line and nothing written."""

import csv
import json
import re
from pathlib import Path

import numpy as np
import pytest

import secest
from secest.cli import main
from secest.io import load_model
from secest.telemetry import DataFileError, estimate_file, load_estimation_model, read_measurements

ROOT = Path(__file__).resolve().parents[1]
TOY = ROOT / "examples" / "toy_model.toml"
SIGMA = 0.01
STATES = ["a", "b", "c", "d"]


def _model_file(tmp_path, noise="noise_std = 0.01\n"):
    text = TOY.read_text() + f'states = {json.dumps(STATES)}\ninputs = ["thrust"]\n' + noise
    path = tmp_path / "model.toml"
    path.write_text(text)
    return path


def _simulate(N=220, q=1, seed=3):
    """Toy system with a known input, noise, and q attacked sensors per step (random, large)."""
    system = load_model(TOY)
    rng = np.random.default_rng(seed)
    n, p = system.n_states, system.n_sensors
    U = rng.normal(0.0, 1.0, size=(N, 1))
    X = np.zeros((N, n))
    x = rng.normal(0.0, 1.0, size=n)
    for k in range(N):
        X[k] = x
        x = system.A @ x + system.B @ U[k] + rng.normal(0.0, 1e-3, size=n)
    Y = X @ system.C.T + rng.normal(0.0, SIGMA, size=(N, p))
    for k in range(N):  # q sensors per step, a new choice each step, errors of 2-8 units
        idx = rng.choice(p, size=q, replace=False)
        Y[k, idx] += rng.choice([-1, 1], size=q) * rng.uniform(2.0, 8.0, size=q)
    Y[40, 2] = np.nan  # a missing sample
    return system, X, Y, U


def _write_csv(path, Y, U, dt=0.1, sensors=("s1", "s2", "s3", "s4", "s5")):
    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["thrust", "time", *reversed(sensors)])  # any column order
        for k in range(len(Y)):
            w.writerow([repr(float(U[k, 0])), f"{k * dt:.3f}",
                        *("" if np.isnan(v) else repr(float(v)) for v in Y[k][::-1])])


def _read_estimates(path):
    with path.open() as fh:
        rows = list(csv.reader(fh))
    return rows[0], np.array(rows[1:], dtype=float)


def _decoder_estimates(system, Y, U, T):
    """SecureDecoder's estimate of x(k): each window's x0 carried to its last step."""
    dec = secest.SecureDecoder(system, horizon=T)
    N = len(Y)
    out = np.full((N, system.n_states), np.nan)
    for k in range(T - 1, N):
        res = dec.decode(Y[k - T + 1 : k + 1], U[k - T + 1 : k + 1])
        x = res.x0
        for j in range(k - T + 1, k):
            x = system.A @ x + system.B @ U[j]
        out[k] = x
    return out


def test_estimate_recovers_the_state_as_well_as_the_decoder(tmp_path, capsys):
    system, X, Y, U = _simulate()
    model = _model_file(tmp_path)
    data = tmp_path / "data.csv"
    _write_csv(data, Y, U)
    out = tmp_path / "out"
    assert main(["estimate", str(model), str(data), "--out", str(out), "--q", "1"]) == 0
    header, est = _read_estimates(out / "estimates.csv")
    assert header[:5] == ["time", *STATES]
    assert header[5:10] == [f"attacked:s{i}" for i in range(1, 6)]
    T = json.loads((out / "summary.json").read_text())["horizon"]
    assert T == secest.analyze(system, q=1).horizon
    x_dec = _decoder_estimates(system, Y, U, T)
    after = slice(T + 20, None)  # both have had a full window and the filter time to settle
    err_cli = np.sqrt(np.mean((est[after, 1:5] - X[after]) ** 2))
    err_dec = np.sqrt(np.mean((x_dec[after] - X[after]) ** 2))
    err_kf = np.sqrt(np.mean((est[after, 10:14] - X[after]) ** 2))
    assert err_cli <= 1.2 * err_dec, (err_cli, err_dec)
    assert err_dec < 0.05 and err_kf > 5 * err_cli  # the attack matters: the plain KF is off
    # flags: the attacked entries (errors >= 2 >> 4 sigma) are the flagged ones
    flags = est[after, 5:10].astype(bool)
    truth = np.abs(Y - X @ system.C.T)[after] > 1.0
    assert np.mean(flags == truth) > 0.97


def test_estimate_summary_and_figure(tmp_path, capsys):
    system, X, Y, U = _simulate(N=60)
    model = _model_file(tmp_path)
    data = tmp_path / "data.csv"
    _write_csv(data, Y, U)
    out = tmp_path / "out"
    assert main(["estimate", str(model), str(data), "--out", str(out), "--q", "1",
                 "--horizon", "8"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["rows"] == 60 and summary["horizon"] == 8 and summary["windows"] == 60 - 7
    assert set(summary["flagged"]) == {f"s{i}" for i in range(1, 6)}
    assert sum(summary["flagged"].values()) >= 40  # about one flagged entry per decoded step
    assert summary["windows_not_answered"] == 0 and summary["us_per_window"] > 0
    assert sorted(p.name for p in out.iterdir()) == ["estimates.csv", "estimates.png",
                                                     "summary.json"]
    assert (out / "estimates.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_chunks_do_not_change_the_rows(tmp_path):
    _, _, Y, U = _simulate(N=50)
    data = tmp_path / "data.csv"
    _write_csv(data, Y, U)
    names = [f"s{i}" for i in range(1, 6)]
    one = list(read_measurements(data, names, ["thrust"], chunk_rows=1000))
    many = list(read_measurements(data, names, ["thrust"], chunk_rows=7))
    assert len(one) == 1 and len(many) == 8 and many[1].first_row == 8
    np.testing.assert_array_equal(np.vstack([c.Y for c in many]), one[0].Y)
    np.testing.assert_array_equal(one[0].Y, Y)  # sensor columns put back in model order
    np.testing.assert_array_equal(one[0].U, U)


HEADER = "time,s1,s2,s3,s4,s5,thrust\n"
GOOD = "0.0,1,2,3,4,5,0\n0.1,1,2,,4,nan,0\n"


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("time,s1,s2,s3,s4,s9,thrust\n" + GOOD,
         r"header \(line 1\), column 6: unknown column 's9'; expected 'time', the sensors"),
        ("time,s1,s2,s3,s4,thrust\n0,1,2,3,4,0\n",
         r"header \(line 1\): missing column\(s\) \['s5'\]"),
        (HEADER + GOOD + "0.2,1,2,x3,4,5,0\n",
         r"row 3 \(line 4\), column 's3': 'x3' is not a number"),
        (HEADER + GOOD + "0.1,1,2,3,4,5,0\n",
         r"row 3 \(line 4\), column 'time': 0.1 does not increase \(previous row: 0.1\)"),
        (HEADER + GOOD + "0.2,1,2,3,4,5\n", r"row 3 \(line 4\): 6 cells; expected 7"),
        (HEADER + GOOD + "0.2,1,2,3,4,5,\n",
         r"row 3 \(line 4\), column 'thrust': empty; expected"),
        (HEADER + GOOD + "0.2,1,inf,3,4,5,0\n",
         r"row 3 \(line 4\), column 's2': 'inf' is not finite"),
        (HEADER, r"no data rows after the header"),
        ("", r"empty file; expected a header row"),
    ],
)
def test_bad_data_is_one_line_exit_2_and_no_output(tmp_path, capsys, text, message):
    model = _model_file(tmp_path)
    data = tmp_path / "data.csv"
    data.write_text(text)
    out = tmp_path / "out"
    assert main(["estimate", str(model), str(data), "--out", str(out), "--horizon", "6"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith(f"secest: error: {data}: ")
    assert re.search(message, err), err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["data.csv", "model.toml"]


def test_a_bad_row_after_written_chunks_leaves_nothing(tmp_path):
    """Rows already streamed to the (temporary) output do not survive a later bad row."""
    model = load_estimation_model(_model_file(tmp_path))
    data = tmp_path / "data.csv"
    good = "".join(f"{k / 10:.1f},1,2,3,4,5,0\n" for k in range(60))
    data.write_text(HEADER + good + "6.0,1,2,3,4,5,0,7\n")
    out = tmp_path / "out"
    with pytest.raises(DataFileError, match=r"row 61 \(line 62\): 8 cells; expected 7"):
        estimate_file(model, data, out, horizon=6, chunk_rows=8, plot=False)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["data.csv", "model.toml"]


def test_bad_data_keeps_an_existing_output_folder_untouched(tmp_path, capsys):
    model = _model_file(tmp_path)
    data = tmp_path / "data.csv"
    data.write_text(HEADER + GOOD + "0.2,1,2,3,4\n")
    out = tmp_path / "out"
    out.mkdir()
    (out / "estimates.csv").write_text("old\n")
    assert main(["estimate", str(model), str(data), "--out", str(out), "--horizon", "6"]) == 2
    assert [p.name for p in out.iterdir()] == ["estimates.csv"]
    assert (out / "estimates.csv").read_text() == "old\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["data.csv", "model.toml", "out"]


def test_model_noise_keys(tmp_path, capsys):
    data = tmp_path / "data.csv"
    data.write_text(HEADER + GOOD)
    model = _model_file(tmp_path, noise="")
    assert main(["estimate", str(model), str(data), "--out", str(tmp_path / "o")]) == 2
    assert "no measurement noise; expected noise_std in the model" in capsys.readouterr().err
    model = _model_file(tmp_path, noise="noise_std = [0.1, 0.2]\n")
    assert main(["estimate", str(model), str(data), "--out", str(tmp_path / "o")]) == 2
    assert "noise_std has 2 entries; expected 1 or 5" in capsys.readouterr().err
    model = _model_file(tmp_path, noise="noise_std = [0.1, 0.2, 0.1, 0.1, 0.1]\n")
    assert main(["estimate", str(model), str(data), "--out", str(tmp_path / "o"),
                 "--horizon", "6", "--no-plot"]) == 0
    assert not (tmp_path / "o" / "estimates.png").exists()


def test_read_measurements_names_a_missing_file(tmp_path):
    with pytest.raises(DataFileError, match=r"nope.csv: no such file"):
        list(read_measurements(tmp_path / "nope.csv", ["a"]))


def test_without_matplotlib_one_line_says_so_and_no_png(tmp_path, capsys, monkeypatch):
    import sys

    monkeypatch.setitem(sys.modules, "matplotlib", None)
    data = tmp_path / "data.csv"
    data.write_text(HEADER + GOOD)
    out = tmp_path / "o"
    assert main(["estimate", str(_model_file(tmp_path)), str(data), "--out", str(out),
                 "--horizon", "6"]) == 0
    err = capsys.readouterr().err
    assert err == ("secest: note: matplotlib is not installed (pip install 'secest[plots]'); "
                   "no PNG written\n")
    assert sorted(p.name for p in out.iterdir()) == ["estimates.csv", "summary.json"]


def test_an_existing_file_as_out_is_refused(tmp_path, capsys):
    data = tmp_path / "data.csv"
    data.write_text(HEADER + GOOD)
    out = tmp_path / "taken"
    out.write_text("x")
    assert main(["estimate", str(_model_file(tmp_path)), str(data), "--out", str(out),
                 "--horizon", "6"]) == 2
    assert capsys.readouterr().err == (f"secest: error: --out {out}: exists and is not a folder; "
                                       "expected a folder or a new path\n")


def test_the_figure_trace_is_bounded_and_keeps_every_flag():
    from secest.telemetry.estimate import _Thinned

    trace = _Thinned(1, 2, limit=100)
    for k in range(10_000):
        trace.add(float(k), np.array([k]), np.array([k == 5_555, k % 1000 == 0]))
    assert len(trace.t) < 100 and trace.stride == 128
    flags = np.array(trace.flags)
    assert flags[:, 0].sum() == 1  # the one flagged step survives the thinning
    hit = trace.t[int(np.flatnonzero(flags[:, 0])[0])]
    assert 5_555 - trace.stride < hit <= 5_555 + trace.stride
    assert flags[:, 1].sum() == 10
    assert np.all(np.diff(trace.t) > 0)
