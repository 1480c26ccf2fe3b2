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

    from secest.cli import _cmd_run, _UsageError

    args = argparse.Namespace(list=False, scenario=None, out=str(tmp_path / "o"), seed=None)
    with pytest.raises(_UsageError, match=r"^secest run: give a SCENARIO file or name, or --list$"):
        _cmd_run(args)
    args = argparse.Namespace(list=False, scenario="mitm", out=None, seed=None)
    with pytest.raises(
        _UsageError,
        match=r"^secest run: the following arguments "
        r"are required: --out$",
    ):
        _cmd_run(args)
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
