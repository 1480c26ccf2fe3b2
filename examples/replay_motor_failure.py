"""Replay the vertical axis of a real PX4 hexacopter flight (tests/data/motor_failure_trim.ulg)
with real sensors only: GPS altitude and vertical velocity, baro, downward rangefinder.

The default attack: a 1 m/s ramp on the GPS altitude from 10 s after the start, plus noise on
one other sensor per step. Same as ``secest replay tests/data/motor_failure_trim.ulg --axis d
--out OUT``.

    .venv/bin/python examples/replay_motor_failure.py [OUT]      (default results/replay_motor)
"""

import sys
from pathlib import Path

from secest.telemetry.replay import ReplayConfig, replay_log
from secest.telemetry.replay_output import format_metrics, write_replay
from secest.telemetry.ulog import read_ulog

ROOT = Path(__file__).resolve().parents[1]
out = Path(sys.argv[1]) if len(sys.argv) > 1 else ROOT / "results" / "replay_motor"

log = read_ulog(ROOT / "tests" / "data" / "motor_failure_trim.ulg")
result = replay_log(log, ReplayConfig(axes=("d",)), report=print)
print(format_metrics(result))
print("wrote", ", ".join(write_replay(result, out)), "to", out)
