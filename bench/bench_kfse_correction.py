"""KF vs KF+SE: the three ways of using ê(k) (``correction=``), the gate and the window start.

A 3-state, 5-sensor system with distinct positive real eigenvalues (full supports, q = 1
correctable), a growing ramp on sensor 0 plus Gaussian noise on one random other sensor each
step, measurement noise σ. Prints the state RMSE (after the window fills) of each filter, as
medians over seeds, and each correction's ratio to ``subtract-flagged``.

    .venv/bin/python bench/bench_kfse_correction.py [n_seeds]

``--mitm [extra,states]`` compares the same options on the MITM scenario instead (the shipped
``mitm.toml``, the seed's draw of the two extra states or the named pair), each fed the one
decode per window of l1 (``fast``) and of ``l0``, beside an oracle Kalman filter that drops
exactly the attacked entries from step 0 (``fusion`` acts on l0's windows only; the oracle's
process noise makes it forget, so the fusion, whose window part is deterministic, can beat it);
every row is scored from the first window l0 answers:

    .venv/bin/python bench/bench_kfse_correction.py --mitm [v_x,omega_y]

``--mitm all`` runs every draw (two processes) and prints, per draw, the scenario's own KF+SE
row, the same scored from ``k ≥ 3T`` (after the start), SE (l0) from ``k ≥ 3T`` and the oracle:

    .venv/bin/python bench/bench_kfse_correction.py --mitm all
"""

from __future__ import annotations

import sys

import numpy as np

import secest
from secest.attacks import gaussian_noise, ramp
from secest.filters import CORRECTIONS, GatedKalmanFilter, KalmanFilter, SecureKalmanFilter
from secest.simulate import simulate_receiver


def random_system(rng: np.random.Generator, n: int = 3, p: int = 5) -> secest.LTISystem:
    lam = np.sort(rng.uniform(0.6, 0.99, n))
    V = rng.normal(size=(n, n))
    A = V @ np.diag(lam) @ np.linalg.solve(V, np.eye(n))
    return secest.LTISystem(A, rng.normal(size=(p, n)))


def main(n_seeds: int = 10) -> None:
    N, sigma, q_noise = 200, 0.05, 0.01
    rows: dict[str, list[float]] = {}
    for seed in range(n_seeds):
        rng = np.random.default_rng(seed)
        system = random_system(rng)
        T = secest.analyze(system).horizon
        p = system.n_sensors
        attack = ramp(N, p, 0, 0.05, start=20) + gaussian_noise(
            N, p, range(1, p), 1.0, rng=rng
        )
        filters = {
            "kf": KalmanFilter(system, q_noise**2, sigma**2, P0=10.0),
            "gated": GatedKalmanFilter(system, q_noise**2, sigma**2, P0=10.0),
        }
        paper = {"gate": None, "start": "prior"}  # Algorithm 1's plain KF from the prior
        for corr in CORRECTIONS:
            filters[corr] = SecureKalmanFilter(
                system, q_noise**2, sigma**2, T, P0=10.0, correction=corr, **paper
            )
        for corr in ("drop-flagged", "subtract-flagged"):
            filters[f"{corr} + gate 5σ"] = SecureKalmanFilter(
                system, q_noise**2, sigma**2, T, P0=10.0, correction=corr, start="prior"
            )
            for sig in (3.0, 5.0):
                filters[f"{corr} {sig:g}σ"] = SecureKalmanFilter(
                    system, q_noise**2, sigma**2, T, P0=10.0, attack_tol=sig * sigma,
                    correction=corr, **paper,
                )
        # the default: drop-flagged, 5σ gate, restarted from the first window's clean-row fit
        filters["default"] = SecureKalmanFilter(system, q_noise**2, sigma**2, T, P0=10.0)
        filters["default, l0"] = SecureKalmanFilter(
            system, q_noise**2, sigma**2, T, P0=10.0, method="l0",
            decoder_options={"tol": 4 * sigma},
        )
        filters["default, l0, fusion none"] = SecureKalmanFilter(
            system, q_noise**2, sigma**2, T, P0=10.0, method="l0", fusion="none",
            decoder_options={"tol": 4 * sigma},
        )
        run = simulate_receiver(
            system, rng.normal(size=3) * 5, N, estimators=filters,
            process_cov=q_noise**2, meas_cov=sigma**2, attack=attack, rng=rng,
        )
        for name, tr in run.estimates.items():
            err = tr.x[T:] - run.states[T:]
            rows.setdefault(name, []).append(float(np.sqrt(np.mean(err**2))))
        se = run.estimates["subtract-flagged"].x_secure[T:] - run.states[T:]
        rows.setdefault("SE alone", []).append(float(np.sqrt(np.nanmean(se**2))))
    ref = np.array(rows["subtract-flagged"])
    print(f"N={N}, sigma={sigma}, seeds={n_seeds}; state RMSE after the window fills")
    print(f"{'filter':28s} {'median RMSE':>12s} {'median ratio to subtract-flagged':>34s}")
    for name, vals in rows.items():
        v = np.array(vals)
        print(f"{name:28s} {np.median(v):12.4g} {np.median(v / ref):34.3f}")


def mitm(extra: tuple[str, ...] | None = None) -> None:
    from secest.experiments import scenario as sc
    from secest.scenarios import load_scenario

    s = load_scenario("mitm")
    run = sc.run_mitm(s, extra=extra, lqr_loop=False)  # the truth and the measurements
    a, info = run.arrays, run.info
    quad = sc.quadrotor()
    sensors = tuple(info["sensors"])
    design = sc.secure_design(quad, sensors, s)
    system = secest.LTISystem(quad.A0 + quad.B @ design.G, quad.measure(*sensors))
    T, tol = info["horizon"], info["attack_tol"]
    Ys, X, E = a["measurements"], a["states"], a["attack"]
    n, p = system.n_states, system.n_sensors
    Qf, Rf = sc.filter_noise(s, n, p)
    prior = {"x0": np.zeros(n), "P0": np.full(n, sc.PRIOR_STD**2)}
    pos = [quad.state_names.index(k) for k in sc.POSITIONS]
    valid = np.isfinite(a["x_SE_l0"]).all(axis=1)  # the steps the scenario scores

    def score(x: np.ndarray) -> float:
        return float(np.sqrt(np.mean(np.sum((x[valid][:, pos] - X[valid][:, pos]) ** 2, 1))))

    options = {
        "subtract-all (paper)": {"correction": "subtract-all", "gate": None, "start": "prior",
                                 "fusion": "none"},
        "drop-flagged": {"gate": None, "start": "prior", "fusion": "none"},
        "drop-flagged + gate": {"start": "prior", "fusion": "none"},
        "drop-flagged + window start": {"gate": None, "fusion": "none"},
        "drop-flagged + gate + window start": {"fusion": "none"},
        "+ fusion of exact windows (default)": {},
    }
    print(f"MITM, sensors {', '.join(sensors)}, T={T}: position RMSE (m) over the steps "
          "the scenario scores (from l0's first answer)")
    print(f"{'estimator':46s} {'l1 (fast)':>10s} {'l0':>10s}")
    decoded = {m: sc.decode_stream(system, T, m, tol, Ys, sc.method_options(s, m))
               for m in ("fast", "l0")}
    for name, opt in options.items():
        row = [score(SecureKalmanFilter(system, Qf, Rf, T, method=None, attack_tol=tol,
                                        **opt, **prior).filter(Ys, decoded=decoded[m].results).x)
               for m in ("fast", "l0")]
        print(f"{name:46s} {row[0]:10.4f} {row[1]:10.4f}")
    oracle = _oracle(system, Qf, Rf, prior, Ys, E)
    print(f"{'oracle: KF dropping the true attacked entries':46s} {score(oracle):10.4f}")


def _oracle(system, Qf, Rf, prior, Ys, E) -> np.ndarray:
    """A Kalman filter that drops exactly the attacked entries from step 0."""
    oracle = KalmanFilter(system, Qf, Rf, **prior)
    xs = []
    for k, y in enumerate(Ys):
        if k:
            oracle.predict()
        xs.append(oracle.update(y, drop=E[k] != 0).x)
    return np.array(xs)


def _draw(extra: tuple[str, ...]) -> tuple[str, float, float, float, float]:
    from secest.experiments import scenario as sc
    from secest.scenarios import load_scenario

    s = load_scenario("mitm")
    run = sc.run_mitm(s, extra=extra, lqr_loop=False)
    a, T = run.arrays, run.info["horizon"]
    quad = sc.quadrotor()
    design = sc.secure_design(quad, tuple(run.info["sensors"]), s)
    system = secest.LTISystem(quad.A0 + quad.B @ design.G, quad.measure(*run.info["sensors"]))
    n, p = system.n_states, system.n_sensors
    Qf, Rf = sc.filter_noise(s, n, p)
    prior = {"x0": np.zeros(n), "P0": np.full(n, sc.PRIOR_STD**2)}
    pos = [quad.state_names.index(k) for k in sc.POSITIONS]
    X = a["states"]
    scored = np.isfinite(a["x_SE_l0"]).all(axis=1)  # the steps the scenario scores
    late = scored & (np.arange(len(X)) >= 3 * T)

    def score(x: np.ndarray, m: np.ndarray) -> float:
        return float(np.sqrt(np.mean(np.sum((x[m][:, pos] - X[m][:, pos]) ** 2, 1))))

    oracle = _oracle(system, Qf, Rf, prior, a["measurements"], a["attack"])
    return (",".join(extra), score(a["x_KFSE"], scored), score(a["x_KFSE"], late),
            score(a["x_SE_l0"], late), score(oracle, scored))


def mitm_all(workers: int = 2) -> None:
    """Every draw: the scenario's own KF+SE row (scored as the scenario scores it), the same
    from k >= 3T (after the start), SE (l0) from k >= 3T, and the oracle over the scored steps."""
    from concurrent.futures import ProcessPoolExecutor

    from secest.experiments.reproduce import mitm_draws
    from secest.scenarios import load_scenario

    with ProcessPoolExecutor(workers) as pool:
        rows = list(pool.map(_draw, mitm_draws(load_scenario("mitm"))))
    print("MITM, every draw: position RMSE (m)")
    print(f"{'extra states':18s} {'KF+SE':>9s} {'KF+SE k>=3T':>12s} {'SE(l0) k>=3T':>13s} "
          f"{'oracle':>9s}")
    for r in rows:
        print(f"{r[0]:18s} {r[1]:9.4f} {r[2]:12.4f} {r[3]:13.4f} {r[4]:9.4f}")
    cols = np.array([r[1:] for r in rows])
    print(f"{'median':18s} " + " ".join(f"{v:{w}.4f}" for v, w in
                                         zip(np.median(cols, 0), (9, 12, 13, 9), strict=True)))
    print(f"{'worst':18s} " + " ".join(f"{v:{w}.4f}" for v, w in
                                        zip(cols.max(0), (9, 12, 13, 9), strict=True)))


if __name__ == "__main__":
    if len(sys.argv) > 2 and sys.argv[1] == "--mitm" and sys.argv[2] == "all":
        mitm_all()
    elif len(sys.argv) > 1 and sys.argv[1] == "--mitm":
        mitm(tuple(sys.argv[2].split(",")) if len(sys.argv) > 2 else None)
    else:
        main(int(sys.argv[1]) if len(sys.argv) > 1 else 10)
