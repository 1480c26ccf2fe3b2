"""Replay the north axis of a real, aggressive PX4 quadrotor flight
(tests/data/ekf_failure_trim.ulg) with two *simulated* GPS receivers.

The log has one GPS, so on a horizontal axis a spoofed position is not correctable (q = 0: one
position source). Two more receivers are made from the real GPS error series (GPS − the EKF's
estimate) shifted in time by 7 s and 14 s: simulated, and labelled so in every output. The
replay stops at 66 s, before the flips at 68 s. Same as ``secest replay
tests/data/ekf_failure_trim.ulg --axis n --sim-receivers 2 --t1 66 --out OUT``.

    .venv/bin/python examples/replay_ekf_failure.py [OUT]        (default results/replay_ekf)
"""

import sys
from pathlib import Path

from secest.telemetry.replay import ReplayConfig, replay_log
from secest.telemetry.replay_output import format_metrics, write_replay
from secest.telemetry.ulog import read_ulog

ROOT = Path(__file__).resolve().parents[1]
out = Path(sys.argv[1]) if len(sys.argv) > 1 else ROOT / "results" / "replay_ekf"

log = read_ulog(ROOT / "tests" / "data" / "ekf_failure_trim.ulg")
result = replay_log(log, ReplayConfig(axes=("n",), sim_receivers=2, t1=66.0), report=print)
print(format_metrics(result))
print("wrote", ", ".join(write_replay(result, out)), "to", out)
