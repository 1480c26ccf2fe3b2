"""``secest design``: exit codes and the text a user sees."""

import json
import tomllib
from pathlib import Path

import numpy as np
import pytest
from scipy.linalg import solve_discrete_are, solve_discrete_lyapunov

from secest.cli import main

ROOT = Path(__file__).resolve().parents[1]
TOY = ROOT / "examples" / "toy_model.toml"


@pytest.fixture(scope="module")
def quad_json(tmp_path_factory):
    """One quadrotor run with --json and --output (the slow part, done once)."""
    out = tmp_path_factory.mktemp("design") / "design.json"
    import contextlib
    import io

    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        code = main(["design", "--quadrotor", "--json", "--output", str(out)])
    return code, json.loads(buf.getvalue()), json.loads(out.read_text())


def test_quadrotor_json_compares_lqr_and_secure(quad_json):
    code, printed, written = quad_json
    assert code == 0
    assert printed == written
    assert printed["sensors"] == ["p_x", "p_y", "p_z", "theta_x", "theta_y"]
    assert printed["success"] is True
    assert printed["lqr"]["max_correctable"] == 0 and printed["lqr"]["horizon"] is None
    sec = printed["secure"]
    assert sec["max_correctable"] == 2 and sec["horizon"] == 46
    assert printed["objective"] == "conditioning" and printed["sigma_horizon"] == 46
    assert sec["margin"] >= 0.01 and sec["cost_ratio"] <= 2.0
    assert sec["sigma_min"] > 100 * printed["lqr"]["sigma_min"]
    assert sec["report"]["supports"] == [5] * 10
    assert len(sec["G"]) == 3 and len(sec["G"][0]) == 10
    rob = sec["robustness"]
    assert rob["q"] == 2 and rob["horizon"] == 46 and rob["noise_std"] == 0.01
    assert rob["x0_noise"] == pytest.approx(0.01 / rob["loss_sigma_min"])


def test_quadrotor_table(capsys):
    code = main(["design", "--quadrotor", "--measure", "p_x,p_y,p_z", "--starts", "1",
                 "--gain-budget", "0"])
    out = capsys.readouterr().out
    assert code == 0
    assert out.startswith("sensors (p=3): p_x, p_y, p_z")
    for label in ("supports", "smallest margin", "max correctable q", "horizon T",
                  "cost ratio", "gain norm |G|_2", "sigma_min, 1 lost", "LQR poles:",
                  "secure poles:", "design time: ", "objective conditioning"):
        assert label in out
    assert "theorem 1 applies   no" in out
    assert "ok: full support on all 3 sensors: q=1" in out
    assert "robustness at q=1, T=28, noise std 0.01:" in out
    assert "  worst persistent loss of 1 (" in out
    # one sensor left of 3 (2q = 2 lost) over 28 steps cannot pin 10 states at working precision
    assert "  l0 not unique at any noise: losing " in out


def test_model_file_with_identity_weights(capsys):
    code = main(["design", str(TOY), "--starts", "1"])
    out = capsys.readouterr().out
    assert code == 0
    assert "sensors (p=5): s1, s2, s3, s4, s5" in out and "q=2" in out


def test_model_file_with_weights_and_sensor_choice(tmp_path, capsys):
    text = TOY.read_text() + "\nQ = [[1,0,0,0],[0,2,0,0],[0,0,3,0],[0,0,0,4]]\nR = [[5]]\n"
    model = tmp_path / "weighted.toml"
    model.write_text(text)
    code = main(["design", str(model), "--measure", "s1,s2,s3", "--starts", "1", "--json"])
    data = json.loads(capsys.readouterr().out)
    assert code == 0
    assert data["sensors"] == ["s1", "s2", "s3"]
    # the weighted costs from scipy alone: trace of the DARE solution for the LQR gain, trace of
    # the closed-loop Lyapunov solution X = A_clᵀ X A_cl + Q + Gᵀ R G for any gain
    with open(model, "rb") as fh:
        m = tomllib.load(fh)
    A, B, Q, R = (np.array(m[k], dtype=float) for k in "ABQR")
    P = solve_discrete_are(A, B, Q, R)
    assert data["lqr"]["cost"] == pytest.approx(np.trace(P), rel=1e-9)  # 36.3 (identity: 14.8)
    G_lqr = -np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A)  # u = G x
    np.testing.assert_allclose(data["lqr"]["G"], G_lqr, rtol=1e-7, atol=1e-10)
    G = np.array(data["secure"]["G"])
    X = solve_discrete_lyapunov((A + B @ G).T, Q + G.T @ R @ G)
    assert data["secure"]["cost"] == pytest.approx(np.trace(X), rel=1e-9)
    assert data["secure"]["cost_ratio"] == pytest.approx(np.trace(X) / np.trace(P), rel=1e-9)


def test_failed_design_exits_1(capsys):
    code = main(["design", "--quadrotor", "--cost-budget", "1.0001", "--starts", "1",
                 "--maxiter", "30"])
    out = capsys.readouterr().out
    assert code == 1
    assert "FAILED: " in out


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["design"], "design needs a MODEL file or --quadrotor (exactly one of them)"),
        (["design", str(TOY), "--quadrotor"], "exactly one of them"),
        (["design", "--quadrotor", "--measure", "p_x,bad"], "unknown state 'bad'"),
        (["design", "--quadrotor", "--cost-budget", "0.5"], "cost_budget must exceed 1"),
        (["design", "missing.toml"], "missing.toml: no such file"),
        (["design", str(TOY), "--measure", "s1,zz"], "unknown sensor 'zz'"),
    ],
)
def test_user_errors_are_one_line_exit_2(argv, message, capsys):
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith("secest: error: ") and message in err
    assert err.count("\n") == 1


def test_model_without_b_is_an_error(tmp_path, capsys):
    model = tmp_path / "nob.toml"
    model.write_text("A = [[0.5]]\nC = [[1.0]]\n")
    assert main(["design", str(model)]) == 2
    assert "missing key 'B' (design needs the input matrix)" in capsys.readouterr().err


def test_unknown_key_still_rejected(tmp_path, capsys):
    model = tmp_path / "typo.toml"
    model.write_text("A = [[0.5]]\nC = [[1.0]]\nB = [[1.0]]\nQQ = [[1.0]]\n")
    assert main(["design", str(model)]) == 2
    assert "unknown key(s) ['QQ']" in capsys.readouterr().err


def test_bad_flag_is_a_usage_error(capsys):
    assert main(["design", "--quadrotor", "--starts", "x"]) == 2
    assert "invalid int value" in capsys.readouterr().err


def test_design_bad_weight_in_model_file_names_the_key(tmp_path, capsys):
    path = tmp_path / "m.toml"
    path.write_text('A = [[1.0, 0.1], [0.0, 1.0]]\nB = [[0.0], [0.1]]\n'
                    'C = [[1.0, 0.0], [0.0, 1.0]]\nQ = "x"\n')
    assert main(["design", str(path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1
    assert f"{path}: Q must be an array of rows" in err


@pytest.mark.parametrize(("weight", "message"), [
    ("Q = [[1.0]]", "Q has 1 rows; expected n_states=2 (shape (2, 2), got (1, 1))"),
    ("R = [[-1.0]]", "R must be positive definite; got smallest eigenvalue -1"),
    ("Q = [[1.0, 2.0], [0.0, 1.0]]", "Q must be symmetric"),
])
def test_design_weight_of_the_wrong_size_or_sign_names_the_file(tmp_path, capsys, weight,
                                                                message):
    # the checks the design makes itself used to print without the file
    path = tmp_path / "m.toml"
    path.write_text('A = [[1.0, 0.1], [0.0, 1.0]]\nB = [[0.0], [0.1]]\n'
                    f'C = [[1.0, 0.0], [0.0, 1.0]]\n{weight}\n')
    assert main(["design", str(path)]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"secest: error: {path}: {message}") and err.count("\n") == 1, err


def test_margin_objective_on_request(capsys):
    code = main(["design", "--quadrotor", "--measure", "p_x,p_y,p_z", "--objective", "margin",
                 "--starts", "1", "--json"])
    data = json.loads(capsys.readouterr().out)
    assert code == 0 and data["objective"] == "margin"
    assert data["secure"]["margin"] > 0.3  # the margin design keeps large margins
