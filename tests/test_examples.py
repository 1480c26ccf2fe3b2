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


def test_the_readme_quick_start_runs_and_shows_what_its_comments_say():
    """The README's library block, as a user pastes it: l1 (fast) is optimal yet far off under
    a whole-window attack on theta_y; l0 is exact and flags theta_y alone."""
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    block = text.split("## Quick start (library)\n\n```python\n", 1)[1].split("```\n", 1)[0]
    env = dict(os.environ, MPLBACKEND="Agg", OPENBLAS_NUM_THREADS="1")
    done = subprocess.run([sys.executable, "-c", block], capture_output=True, text=True, env=env,
                          cwd=ROOT, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    lines = done.stdout.splitlines()
    assert lines[0] == "2 46"
    fast = next(line for line in lines if line.startswith("fast "))
    l0 = next(line for line in lines if line.startswith("l0 "))
    assert fast.split()[1] == "optimal" and float(fast.split()[2]) > 1.0
    assert fast.endswith("[ True  True  True  True  True]")
    assert l0.split()[1] == "optimal" and float(l0.split()[2]) < 1e-9
    assert l0.endswith("[False False False  True False]")
