"""Write a measurement CSV for ``secest estimate`` from the toy model (examples/toy_model.toml):
500 steps at 10 Hz, a known input ``u0``, noise of std 0.01, and one sensor attacked per step
(a ramp on s1 from 10 s; from 30 s, noise of std 3 on one random other sensor instead).

    .venv/bin/python examples/make_toy_csv.py toy.csv
    secest estimate examples/toy_model.toml toy.csv --noise-std 0.01 --q 1 --out results/toy
"""

import sys
from pathlib import Path

import numpy as np

from secest.io import load_model

ROOT = Path(__file__).resolve().parents[1]
system = load_model(ROOT / "examples" / "toy_model.toml")
rng = np.random.default_rng(0)
N, dt = 500, 0.1
x = rng.normal(size=system.n_states)
lines = ["time," + ",".join(system.sensor_names) + ",u0"]
for k in range(N):
    u = np.array([np.sin(0.05 * k)])
    y = system.C @ x + rng.normal(0.0, 0.01, size=system.n_sensors)
    if 100 <= k < 300:
        y[0] += 0.05 * (k - 99)  # a ramp on s1
    elif k >= 300:
        y[rng.integers(1, system.n_sensors)] += rng.normal(0.0, 3.0)
    if k % 50 == 7:
        y[2] = np.nan  # a dropout: written as an empty cell
    cells = ["" if np.isnan(v) else f"{v:.6f}" for v in y]
    lines.append(f"{k * dt:.1f}," + ",".join(cells) + f",{u[0]:.6f}")
    x = system.A @ x + system.B @ u
Path(sys.argv[1] if len(sys.argv) > 1 else "toy.csv").write_text("\n".join(lines) + "\n")
