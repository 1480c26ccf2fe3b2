"""The sweep's "recovered": ``‖x̂0 − x0‖ ≤ recovery_rtol·‖x0‖ + recovery_factor·ε`` (ε the
oracle's error), checked where the answer is known in advance.

The stealthy attack on q = 4 of 5 sensors makes them agree with ``x0 + z``,
``‖z‖ = magnitude·‖x0‖``, at every step: ``x0 + z`` then explains the window with one
inconsistent sensor per step and ``x0`` needs four, so ``l0`` told to explain with at most one
(option ``q = 1``) answers ``x0 + z`` — relative error exactly ``magnitude`` = 1e-2, a success.
That is a wrong state, far above 1e-6 + 10·ε (ε = 0 without noise), yet far below a loose
0.5‖x0‖. Without an attack (q = 0) the same decoder is exact. The CLI and its ``results.csv``
are what is read.
"""

import csv

import pytest

from secest.cli import main

CONFIG = """
[sweep]
name = "recovery"
seed = 5
windows = 12
systems = 2
batch = 6
[system]
n_states = 4
[grid]
q = [0, 4]
T = [12]
attack = ["stealthy"]
magnitude = [0.01]
decoder = ["l0"]
[decoders.l0]
q = 1
"""


@pytest.fixture(scope="module")
def rows(tmp_path_factory):
    out = tmp_path_factory.mktemp("recovery")
    cfg = out / "recovery.toml"
    cfg.write_text(CONFIG)
    assert main(["sweep", str(cfg), "--out", str(out / "run"), "--workers", "0",
                 "--no-plot"]) == 0
    with open(out / "run" / "results.csv", newline="") as fh:
        return {int(r["q"]): r for r in csv.DictReader(fh)}


def test_a_wrong_state_one_percent_off_is_not_recovered(rows):
    r = rows[4]
    assert int(r["windows"]) == 12 and int(r["success"]) == 12
    # every answer is x0 + z: relative error 1e-2 on every window
    assert float(r["median_error"]) == pytest.approx(0.01, rel=1e-6)
    assert float(r["max_error"]) == pytest.approx(0.01, rel=1e-6)
    assert int(r["recovered"]) == 0 and float(r["rate"]) == 0.0


def test_without_an_attack_every_window_is_recovered(rows):
    r = rows[0]
    assert float(r["max_error"]) < 1e-9
    assert int(r["recovered"]) == 12 and float(r["rate"]) == 1.0
