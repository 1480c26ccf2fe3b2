"""``secest estimate`` on a long CSV: rows per second and peak memory (RSS).

Writes a CSV of ``rows`` rows (the shipped toy model, 4 states, 5 sensors, one known input; a
ramp on s1 plus noise on one other sensor per step), then runs ``secest estimate`` on it in a
fresh process for each size and prints that process's peak RSS and its throughput. Bounded
memory shows as a peak RSS that does not grow with the number of rows.

    .venv/bin/python bench/bench_estimate_stream.py [rows ...]     (default: 10000 1000000)
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
TOY = ROOT / "examples" / "toy_model.toml"

_CHILD = """
import json, resource, sys, time
from secest.telemetry.estimate import estimate_file, load_estimation_model
model = load_estimation_model(sys.argv[1])
start = time.perf_counter()
summary = estimate_file(model, sys.argv[2], sys.argv[3], q=1, plot=True)
elapsed = time.perf_counter() - start
peak_kib = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
print(json.dumps({"rows": summary.rows, "seconds": elapsed, "peak_rss_mib": peak_kib / 1024,
                  "us_per_window": summary.us_per_window}))
"""


def write_csv(path: Path, rows: int, seed: int = 0) -> None:
    """Simulate the toy model with an attack, writing blocks of rows as they are made."""
    from secest.io import load_model

    system = load_model(TOY)
    rng = np.random.default_rng(seed)
    x = rng.normal(size=system.n_states)
    block = 10_000
    with path.open("w") as fh:
        fh.write("time,s1,s2,s3,s4,s5,u0\n")
        for start in range(0, rows, block):
            n = min(block, rows - start)
            U = rng.normal(size=(n, 1))
            Y = np.empty((n, system.n_sensors))
            for k in range(n):
                Y[k] = system.C @ x
                x = system.A @ x + system.B @ U[k]
            Y += rng.normal(0.0, 0.01, size=Y.shape)
            Y[:, 0] += 0.01 * ((start + np.arange(n)) % 2000)  # a ramp on s1 that restarts
            other = rng.integers(1, system.n_sensors, size=n)
            Y[np.arange(n), other] += rng.normal(0.0, 3.0, size=n)
            t = 0.1 * (start + np.arange(n))
            np.savetxt(fh, np.column_stack([t, Y, U]), fmt="%.6f", delimiter=",")


def main(sizes: list[int]) -> None:
    with tempfile.TemporaryDirectory(prefix="secest-bench-") as tmp:
        tmp = Path(tmp)
        model = tmp / "model.toml"
        model.write_text(TOY.read_text() + 'noise_std = 0.01\n')
        print(f"{'rows':>9} {'CSV MiB':>8} {'seconds':>9} {'rows/s':>8} {'us/window':>10} "
              f"{'peak RSS MiB':>13}")
        for rows in sizes:
            data = tmp / f"data_{rows}.csv"
            t = time.perf_counter()
            write_csv(data, rows)
            made = time.perf_counter() - t
            env = dict(os.environ, OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1")
            out = subprocess.run([sys.executable, "-c", _CHILD, str(model), str(data),
                                  str(tmp / f"out_{rows}")], capture_output=True, text=True,
                                 env=env, check=True)
            r = json.loads(out.stdout.strip().splitlines()[-1])
            print(f"{r['rows']:>9} {data.stat().st_size / 2**20:>8.1f} {r['seconds']:>9.1f} "
                  f"{r['rows'] / r['seconds']:>8.0f} {r['us_per_window']:>10.1f} "
                  f"{r['peak_rss_mib']:>13.1f}   (CSV written in {made:.0f} s)", flush=True)
            data.unlink()


if __name__ == "__main__":
    main([int(a) for a in sys.argv[1:]] or [10_000, 1_000_000])
