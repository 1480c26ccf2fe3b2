"""The CLI as a user meets it: exit codes and the text printed."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

from secest.cli import main

ROOT = Path(__file__).resolve().parents[1]
TOY = ROOT / "examples" / "toy_model.toml"


def test_analyze_prints_a_table(capsys):
    assert main(["analyze", str(TOY)]) == 0
    out = capsys.readouterr().out
    assert "support" in out and "margin" in out
    assert "max correctable q:        2" in out
    assert "horizon T for q=2:        16" in out
    assert "theorem 1 applies:        yes" in out


def test_analyze_json_has_the_documented_keys(capsys):
    assert main(["analyze", str(TOY), "--q", "1", "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert {
        "supports", "margins", "max_correctable", "horizon", "theorem_applies", "reasons"
    } <= set(data)
    assert data["supports"] == [5, 5, 5, 5] and data["max_correctable"] == 2 and data["q"] == 1
    assert data["horizon"] == 6


@pytest.mark.parametrize(
    ("content", "message"),
    [
        ("A = [[1.0]]\n", "missing key 'C'"),
        ("A = [[1.0]]\nC = [[1.0]]\nD = 3\n", r"unknown key\(s\) \['D'\]"),
        ("A = [[1.0, 2.0]]\nC = [[1.0]]\n",
         r"A must be a non-empty square matrix; got shape \(1, 2\)"),
        ("A = [[1.0], [2.0, 3.0]]\nC = [[1.0]]\n", "A has rows of different lengths"),
        ("A = 3\nC = [[1.0]]\n", "A must be an array of rows"),
        ("A = [[1.0]]\nC = [[1.0, 2.0]]\n", "C has 2 columns; expected n_states=1"),
        ("A = [[1.0\n", "not valid TOML"),
        ('A = [["x"]]\nC = [[1.0]]\n', "A must hold numbers only"),
    ],
)
def test_bad_model_files_give_one_line_and_exit_2(tmp_path, capsys, content, message):
    path = tmp_path / "bad.toml"
    path.write_text(content)
    assert main(["analyze", str(path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("secest: error:")
    assert str(path) in err
    import re

    assert re.search(message, err), err


def test_missing_file_and_bad_q(capsys):
    assert main(["analyze", "does-not-exist.toml"]) == 2
    assert "does-not-exist.toml: no such file" in capsys.readouterr().err
    assert main(["analyze", str(TOY), "--q", "5"]) == 2
    assert "q must be in [0, 2]; got 5" in capsys.readouterr().err
    assert main(["analyze", str(TOY), "--q", "x"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "invalid int value: 'x'" in err


def test_console_script_runs_without_traceback(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("A = [[1.0]]\n")
    proc = subprocess.run(
        [sys.executable, "-m", "secest.cli", "analyze", str(bad)], capture_output=True, text=True
    )
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert proc.stderr.strip() == (
        f"secest: error: {bad}: missing key 'C' (a matrix as an array of rows)"
    )


def test_run_without_scenario_or_out_is_a_usage_error(tmp_path, capsys):
    import argparse

    from secest.cli import UsageError
    from secest.cli.experiments import cmd_run

    args = argparse.Namespace(list=False, scenario=None, out=str(tmp_path / "o"), seed=None)
    with pytest.raises(UsageError, match=r"^secest run: give a SCENARIO file or name, or --list$"):
        cmd_run(args)
    args = argparse.Namespace(list=False, scenario="mitm", out=None, seed=None)
    with pytest.raises(
        UsageError,
        match=r"^secest run: the following arguments "
        r"are required: --out$",
    ):
        cmd_run(args)
    # what a user sees: one line, exit 2
    assert main(["run", "--out", str(tmp_path / "o")]) == 2
    assert capsys.readouterr().err == (
        "secest run: give a SCENARIO file or name, or --list (see 'secest --help')\n"
    )
    assert main(["run", "mitm"]) == 2
    assert capsys.readouterr().err == (
        "secest run: the following arguments are required: --out (see 'secest --help')\n"
    )
    assert not (tmp_path / "o").exists()


# --- error handling: user errors exit 2, bugs exit 3 with one line, --debug re-raises ----------

INTERNAL = "secest: internal error: {}: {} (run with --debug for the traceback)\n"


def _raise(exc):
    def fail(*args, **kwargs):
        raise exc

    return fail


@pytest.mark.parametrize(
    ("exc", "shown"),
    [
        (RuntimeError("boom"), "RuntimeError: boom"),
        # a ValueError from the library is a bug, not a user error (only InputError is)
        (ValueError("zero-size array\nto reduction"), "ValueError: zero-size array to reduction"),
        (ZeroDivisionError("division by zero"), "ZeroDivisionError: division by zero"),
    ],
)
def test_a_library_bug_is_an_internal_error_on_one_line(monkeypatch, capsys, exc, shown):
    monkeypatch.setattr("secest.cli.model.analyze", _raise(exc))
    assert main(["analyze", str(TOY)]) == 3
    captured = capsys.readouterr()
    assert captured.err == "secest: internal error: " + shown + (
        " (run with --debug for the traceback)\n"
    )
    assert captured.out == ""


@pytest.mark.parametrize(
    "argv",
    [["--debug", "analyze", str(TOY)], ["analyze", str(TOY), "--debug"],
     ["analyze", "--debug", str(TOY), "--q", "1"]],
)
def test_debug_re_raises_with_the_traceback(monkeypatch, capsys, argv):
    monkeypatch.setattr("secest.cli.model.analyze", _raise(RuntimeError("boom")))
    with pytest.raises(RuntimeError, match="^boom$"):
        main(argv)
    assert capsys.readouterr().err == ""


def test_debug_re_raises_user_errors_too_and_is_off_by_default(monkeypatch, capsys):
    from secest import InputError

    monkeypatch.setattr("secest.cli.model.analyze", _raise(InputError("q must be >= 0; got -1")))
    assert main(["analyze", str(TOY)]) == 2
    assert capsys.readouterr().err == "secest: error: q must be >= 0; got -1\n"
    with pytest.raises(InputError, match=r"^q must be >= 0; got -1$"):
        main(["analyze", str(TOY), "--debug"])


@pytest.mark.parametrize(
    ("exc", "line"),
    [
        (PermissionError(13, "Permission denied", "out/model.toml"),
         "secest: error: out/model.toml: Permission denied\n"),
        (FileNotFoundError(2, "No such file or directory", "gone.toml"),
         "secest: error: gone.toml: No such file or directory\n"),
        (OSError(28, "No space left on device"), "secest: error: No space left on device\n"),
    ],
)
def test_file_errors_are_user_errors(monkeypatch, capsys, exc, line):
    monkeypatch.setattr("secest.cli.model.load_model", _raise(exc))
    assert main(["analyze", "model.toml"]) == 2
    assert capsys.readouterr().err == line


def test_a_toml_decode_error_is_a_user_error(monkeypatch, capsys):
    import tomllib

    try:
        tomllib.loads("A = [[1.0\n")
    except tomllib.TOMLDecodeError as err:
        decode_error = err
    monkeypatch.setattr("secest.cli.model.load_model", _raise(decode_error))
    assert main(["analyze", "model.toml"]) == 2
    assert capsys.readouterr().err == f"secest: error: {decode_error}\n"


def test_interrupt_exits_130_on_one_line(monkeypatch, capsys):
    monkeypatch.setattr("secest.cli.model.analyze", _raise(KeyboardInterrupt()))
    assert main(["analyze", str(TOY)]) == 130
    assert capsys.readouterr().err == "secest: interrupted\n"


def test_internal_error_in_a_real_process_has_no_traceback():
    code = (
        "import sys, secest.cli as cli, secest.cli.model as model\n"
        "def boom(*a, **k):\n"
        "    raise RuntimeError('boom')\n"
        "model.analyze = boom\n"
        f"sys.exit(cli.main(['analyze', {str(TOY)!r}] + sys.argv[1:]))\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert proc.returncode == 3, proc.stderr
    assert proc.stderr == INTERNAL.format("RuntimeError", "boom")
    assert "Traceback" not in proc.stderr


def test_help_lists_debug(capsys):
    with pytest.raises(SystemExit):
        main(["--help"])
    assert "--debug" in capsys.readouterr().out
