"""Bad input a new user gives the CLI: one line on stderr, exit 2, no traceback, and no output
left half-written."""

from pathlib import Path

import pytest

from secest.cli import main

ROOT = Path(__file__).resolve().parents[1]
TOY = ROOT / "examples" / "toy_model.toml"


def _one_error_line(capsys, expected):
    err = capsys.readouterr().err
    assert err == f"secest: error: {expected}\n"


def test_a_zero_horizon_is_an_error_not_the_theorems_default(capsys):
    # `--horizon 0` used to fall back silently to Theorem 1's horizon (0 is falsy)
    assert main(["analyze", str(TOY), "--horizon", "0"]) == 2
    _one_error_line(capsys, "--horizon must be in [1, inf]; got 0")


def test_an_unknown_scenario_name_lists_the_shipped_ones(capsys, tmp_path):
    assert main(["run", "nosuch", "--out", str(tmp_path / "o")]) == 2
    _one_error_line(capsys, "nosuch: no such file, and no shipped scenario of that name; "
                            "expected a scenario file or one of ['gps_spoofing', 'mitm']")
    assert not (tmp_path / "o").exists()


def test_an_out_path_under_a_file_is_named(capsys, tmp_path):
    # a folder cannot be made under a regular file (whoever runs the tests)
    blocker = tmp_path / "file"
    blocker.write_text("x")
    data = tmp_path / "y.csv"
    data.write_text("time,s1,s2,s3,s4,s5,u0\n" + "".join(
        f"{k / 10},1,2,3,4,5,0\n" for k in range(20)))
    code = main(["estimate", str(TOY), str(data), "--out", str(blocker / "sub" / "out"),
                 "--noise-std", "0.1", "--no-plot"])
    assert code == 2
    err = capsys.readouterr().err
    assert err.startswith(f"secest: error: {blocker / 'sub' / 'out'}: ") and err.count("\n") == 1


def test_design_with_a_vanishing_input_matrix_answers_without_warnings(capsys, tmp_path):
    # B = 1e-300: the input is useless, so LQR is the open loop (used to leak scipy's
    # RuntimeWarning from the DARE solver, and overflow in the cost of large gains)
    model = tmp_path / "tiny.toml"
    model.write_text("A = [[0.5]]\nB = [[1e-300]]\nC = [[1.0], [1.0], [1.0]]\n")
    assert main(["design", str(model), "--json"]) == 0
    captured = capsys.readouterr()
    assert captured.err == ""
    assert '"cost": 1.3333333333' in captured.out


def test_a_problem_too_large_for_the_memory_is_a_user_error(capsys, monkeypatch):
    # e.g. `estimate --horizon 100000` asks the decoder for a 373 GiB matrix: that is the
    # request, not a bug of secest (it printed "internal error: MemoryError"); simulated here,
    # since whether a huge allocation fails at once depends on the machine's overcommit
    def too_big(*args, **kwargs):
        raise MemoryError("Unable to allocate 373. GiB for an array with shape (500000, 100000)")

    monkeypatch.setattr("secest.cli.model.analyze", too_big)
    assert main(["analyze", str(TOY)]) == 2
    _one_error_line(capsys, "out of memory (Unable to allocate 373. GiB for an array with shape "
                            "(500000, 100000)); expected a smaller problem (a shorter --horizon "
                            "or fewer sensors or steps)")


@pytest.mark.parametrize(
    ("old", "new", "message"),
    [
        # an infinite duration was an internal OverflowError
        ("duration = 12.0", "duration = inf", "duration must be at most 10000 seconds; got inf"),
        # NaN reached the filters as "R contains 5 non-finite entries" (no key named)
        ("measurement_std = 0.01", "measurement_std = nan",
         "[noise].measurement_std must be in [0, 1e6]; got nan"),
        ("attack_tol_sigmas = 6.0", "attack_tol_sigmas = nan",
         "[estimator].attack_tol_sigmas must be in [1e-09, 1e6]; got nan"),
        # a 1e308 noise std became "values contains 33 non-finite entries"
        ("noise_std = 5.0", "noise_std = 1e308",
         "[attack].noise_std must be in [0, 1e6]; got 1e+308"),
        # a ramp of 1e300 m/s leaked overflow RuntimeWarnings from the scores, exit 0
        ("slope = 1.0", "slope = 1e300",
         "[attack].slope must be in [-1e6, 1e6]; got 1e+300"),
        ("slope = 1.0", "slope = 1e5",
         "[attack].slope * duration must be within 1e6 (the ramp's end); got 100000.0 * 12.0"),
    ],
)
def test_bad_scenario_values_name_the_key(capsys, tmp_path, old, new, message):
    from secest.scenarios import scenario_path

    text = scenario_path("mitm").read_text()
    assert old in text
    scenario = tmp_path / "s.toml"
    scenario.write_text(text.replace(old, new, 1))
    assert main(["run", str(scenario), "--out", str(tmp_path / "o")]) == 2
    _one_error_line(capsys, f"{scenario}: {message}")
    assert not (tmp_path / "o").exists()


def test_a_horizon_too_long_for_the_robustness_figures_is_refused_up_front(capsys):
    # `--horizon 1000` used to take 130 s and 1.3 GB, and longer ones never answered
    assert main(["analyze", str(TOY), "--horizon", "100000"]) == 2
    _one_error_line(capsys, "--horizon must be at most 2000 for the robustness figures (a window "
                            "of at most MAX_WINDOW_ROWS=10000 rows on 5 sensors); got 100000")


def test_a_theorem_horizon_too_long_for_the_robustness_figures_is_said_so(capsys, tmp_path):
    """Theorem 1's own horizon past the robustness limit (24 states, 21 sensors, q = 10:
    T = 484, 10 164 rows): the analysis, and one line instead of the figures (not an error:
    the user did not ask for that window)."""
    import numpy as np

    A = np.diag(np.linspace(0.5, 0.95, 24))
    C = np.random.default_rng(0).normal(size=(21, 24))
    model = tmp_path / "m.toml"
    model.write_text(f"A = {A.tolist()}\nC = {C.tolist()}\n")
    assert main(["analyze", str(model)]) == 0
    out = capsys.readouterr().out.splitlines()
    assert "horizon T for q=10:       484" in out
    assert out[-1] == ("robustness: not computed, the window T=484 is longer than 476 steps "
                       "(MAX_WINDOW_ROWS=10000 rows); pass a shorter --horizon")


@pytest.mark.parametrize("command", [
    ["run", "nosuch"], ["reproduce", "--quick"], ["sweep", "nosuch.toml"],
    ["replay", "nosuch.ulg"], ["estimate", "nosuch.toml", "nosuch.csv"],
])
def test_an_out_that_is_a_file_is_refused_before_any_work(command, capsys, tmp_path, monkeypatch):
    # the inputs do not exist and reproduce would run for minutes: only a check of --out made
    # before anything else gives this one line
    import secest.experiments.reproduce as rep

    def not_run(*args, **kwargs):
        raise AssertionError("reproduce ran")

    monkeypatch.setattr(rep, "reproduce", not_run)
    target = tmp_path / "file"
    target.write_text("x")
    assert main([*command, "--out", str(target)]) == 2
    _one_error_line(capsys, f"--out {target}: exists and is not a folder; expected a folder "
                            "or a new path")
    assert target.read_text() == "x"
