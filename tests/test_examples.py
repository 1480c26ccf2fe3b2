"""The scripts in examples/ run as a user runs them (a fresh process, the repository's data) and
write what their docstring says: an example broken by a refactor fails here, not for a user."""

import os
import subprocess
import sys
from pathlib import Path

import pytest

from secest.telemetry.csvdata import read_measurements

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "examples"


def _run(script: str, *args: str) -> subprocess.CompletedProcess:
    env = dict(os.environ, MPLBACKEND="Agg")
    done = subprocess.run(
        [sys.executable, str(EXAMPLES / script), *args],
        capture_output=True, text=True, env=env, cwd=ROOT, timeout=300,
    )
    assert done.returncode == 0, f"{script} failed:\n{done.stderr[-2000:]}"
    return done


def test_every_example_script_is_covered_here():
    scripts = sorted(p.name for p in EXAMPLES.glob("*.py"))
    assert scripts == ["make_toy_csv.py", "replay_ekf_failure.py", "replay_motor_failure.py"]


def test_make_toy_csv_writes_a_file_secest_estimate_reads(tmp_path):
    out = tmp_path / "toy.csv"
    _run("make_toy_csv.py", str(out))
    chunks = list(read_measurements(out, sensors=("s1", "s2", "s3", "s4", "s5"), inputs=("u0",)))
    rows = sum(len(c.time) for c in chunks)
    assert rows == 500


@pytest.mark.parametrize("script", ["replay_motor_failure.py", "replay_ekf_failure.py"])
def test_replay_examples_write_their_results(tmp_path, script):
    pytest.importorskip("pyulog")
    out = tmp_path / "replay"
    done = _run(script, str(out))
    assert "wrote" in done.stdout
    assert (out / "metrics.json").is_file()
