"""KF vs KF+SE: the three ways of using ê(k) (``correction=``), the gate and the window start.

A 3-state, 5-sensor system with distinct positive real eigenvalues (full supports, q = 1
correctable), a growing ramp on sensor 0 plus Gaussian noise on one random other sensor each
step, measurement noise σ. Prints the state RMSE (after the window fills) of each filter, as
medians over seeds, and each correction's ratio to ``subtract-flagged``.

    .venv/bin/python -m bench.bench_kfse_correction [n_seeds]

``--mitm [extra,states]`` compares the same options on the MITM scenario instead (the shipped
``mitm.toml``, the seed's draw of the two extra states or the named pair), each fed the one
decode per window of l1 (``fast``) and of ``l0``, beside an oracle Kalman filter that drops
exactly the attacked entries from step 0 (``fusion`` and ``persistence`` act on l0's windows
only); every row is scored on the steps the scenario scores (from the first window l0 answers):

    .venv/bin/python -m bench.bench_kfse_correction --mitm [v_x,omega_y]

``--mitm all`` runs every draw (two processes) and prints, per draw, the scenario's own rows
(KF (gated), SE (l0), KF+SE), the default KF+SE without the window fusion, without
``persistence``, and with the filters' process noise assumed ``(1e-3)² I`` (the scenarios'
assumption before it followed ``[noise]``; the flight has none), the default from ``k ≥ 3T``
(after the start) and the oracle:

    .venv/bin/python -m bench.bench_kfse_correction --mitm all

``--persistence 0.1,0.2,0.25,0.35,0.5 --mitm all`` is the sensitivity of the default KF+SE to
its ``persistence`` (the value was chosen on the shipped MITM draws): per value (and ``none``,
the rule off) the median / worst position RMSE, the draws within 5 cm and the draws worse than
SE (l0), on the 21 draws it was chosen on, on the same draws with another seed (other attack and
noise streams: held out), on the random systems of the first mode (held out), and under two
attacks that know the rule (see ``ADAPTIVE``):

    .venv/bin/python -m bench.bench_kfse_correction --persistence 0.1,0.2,0.25,0.35,0.5 --mitm all

``--adaptive`` runs two more attacks on the rule (see ``ADAPTIVE_ATTACKS``) on two draws over
three noise seeds: the default KF+SE beside the rule off, SE (l0) and the oracle:

    .venv/bin/python -m bench.bench_kfse_correction --adaptive
"""

from __future__ import annotations

import math
import sys

import numpy as np

import secest
from secest.attacks import gaussian_noise, ramp
from secest.filters import (
    CORRECTIONS,
    GatedKalmanFilter,
    KalmanFilter,
    SecureKalmanFilter,
)
from secest.filters.fusion import PERSISTENCE
from secest.simulate import simulate_receiver


def random_system(rng: np.random.Generator, n: int = 3, p: int = 5) -> secest.LTISystem:
    lam = np.sort(rng.uniform(0.6, 0.99, n))
    V = rng.normal(size=(n, n))
    A = V @ np.diag(lam) @ np.linalg.solve(V, np.eye(n))
    return secest.LTISystem(A, rng.normal(size=(p, n)))


# the random systems (the first mode, and held out for --persistence): steps, sensor noise std,
# process noise std
RANDOM_N, RANDOM_SIGMA, RANDOM_Q = 200, 0.05, 0.01


def _random_case(seed: int) -> tuple:
    """Random system ``seed``: its generator (after the draws), the system, its horizon and the
    attack (a ramp on sensor 0 from step 20 and 1.0 noise on the others)."""
    rng = np.random.default_rng(seed)
    system = random_system(rng)
    T = secest.analyze(system).horizon
    p = system.n_sensors
    attack = ramp(RANDOM_N, p, 0, 0.05, start=20) + gaussian_noise(
        RANDOM_N, p, range(1, p), 1.0, rng=rng
    )
    return rng, system, T, attack


def _run_random(rng, system, attack, filters):
    return simulate_receiver(
        system, rng.normal(size=3) * 5, RANDOM_N, estimators=filters,
        process_cov=RANDOM_Q**2, meas_cov=RANDOM_SIGMA**2, attack=attack, rng=rng,
    )


def main(n_seeds: int = 10) -> None:
    sigma, q_noise = RANDOM_SIGMA, RANDOM_Q
    rows: dict[str, list[float]] = {}
    for seed in range(n_seeds):
        rng, system, T, attack = _random_case(seed)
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
        run = _run_random(rng, system, attack, filters)
        for name, tr in run.estimates.items():
            err = tr.x[T:] - run.states[T:]
            rows.setdefault(name, []).append(float(np.sqrt(np.mean(err**2))))
        se = run.estimates["subtract-flagged"].x_secure[T:] - run.states[T:]
        rows.setdefault("SE alone", []).append(float(np.sqrt(np.nanmean(se**2))))
    ref = np.array(rows["subtract-flagged"])
    print(f"N={RANDOM_N}, sigma={sigma}, seeds={n_seeds}; state RMSE after the window fills")
    print(f"{'filter':28s} {'median RMSE':>12s} {'median ratio to subtract-flagged':>34s}")
    for name, vals in rows.items():
        v = np.array(vals)
        print(f"{name:28s} {np.median(v):12.4g} {np.median(v / ref):34.3f}")


def _mitm_setup(extra: tuple[str, ...] | None, seed: int | None = None) -> dict:
    """One MITM draw: the scenario's run, its model and the one decode per window per method
    (``seed`` replaces the scenario's: other attack and noise streams, the same design)."""
    import dataclasses

    from secest.experiments import scenario as sc
    from secest.scenarios import load_scenario

    s = load_scenario("mitm")
    if seed is not None:
        s = dataclasses.replace(s, seed=seed)
    run = sc.run_mitm(s, extra=extra, lqr_loop=False)  # the truth and the measurements
    a, info = run.arrays, run.info
    quad = sc.quadrotor()
    sensors = tuple(info["sensors"])
    design = sc.secure_design(quad, sensors, s)
    system = secest.LTISystem(quad.A0 + quad.B @ design.G, quad.measure(*sensors))
    T, tol = info["horizon"], info["attack_tol"]
    Ys = a["measurements"]
    n, p = system.n_states, system.n_sensors
    decoded = {m: sc.decode_stream(system, T, m, tol, Ys, sc.method_options(s, m))
               for m in ("fast", "l0")}
    # the scenario's KF+SE decoder: l0, with l1's answer where l0 has none
    decoded["KF+SE"] = sc.with_fallback(decoded["l0"], decoded["fast"])
    # the steps the scenario scores: from T − 1 on, where every row that answered has an estimate
    xs = [v for k, v in a.items() if k.startswith("x_")]
    scored = np.arange(len(Ys)) >= T - 1
    for x in xs:
        has = scored & np.isfinite(x).all(axis=1)
        if has.any():  # a row that never answered moves no step
            scored = has
    Qf, Rf = sc.filter_noise(s, n, p)
    return {"run": run, "system": system, "T": T, "tol": tol, "Ys": Ys, "X": a["states"],
            "E": a["attack"], "Q": Qf, "R": Rf, "scored": scored, "decoded": decoded,
            "prior": {"x0": np.zeros(n), "P0": np.full(n, sc.PRIOR_STD**2)},
            "pos": [quad.state_names.index(k) for k in sc.POSITIONS], "sensors": sensors}


def _score(d: dict, x: np.ndarray, steps: np.ndarray | None = None) -> float:
    m = d["scored"] if steps is None else steps
    pos = d["pos"]
    return float(np.sqrt(np.mean(np.sum((x[m][:, pos] - d["X"][m][:, pos]) ** 2, 1))))


def _kfse(d: dict, decoded: str, Q: object = None, **options) -> np.ndarray:
    """A SecureKalmanFilter on the draw, fed the named one-pass decode."""
    filt = SecureKalmanFilter(d["system"], d["Q"] if Q is None else Q, d["R"], d["T"],
                              method=None, attack_tol=d["tol"], **options, **d["prior"])
    return filt.filter(d["Ys"], decoded=d["decoded"][decoded].results).x


def mitm(extra: tuple[str, ...] | None = None) -> None:
    d = _mitm_setup(extra)
    options = {
        "subtract-all (paper)": {"correction": "subtract-all", "gate": None, "start": "prior",
                                 "fusion": "none"},
        "drop-flagged": {"gate": None, "start": "prior", "fusion": "none"},
        "drop-flagged + gate": {"start": "prior", "fusion": "none"},
        "drop-flagged + window start": {"gate": None, "fusion": "none"},
        "drop-flagged + gate + window start": {"fusion": "none"},
        "+ fusion of exact windows": {"persistence": None},
        "+ persistent sensors out (default)": {},
    }
    print(f"MITM, sensors {', '.join(d['sensors'])}, T={d['T']}: position RMSE (m) over the "
          "steps the scenario scores (from l0's first answer)")
    print(f"{'estimator':46s} {'l1 (fast)':>10s} {'l0':>10s}")
    for name, opt in options.items():
        row = [_score(d, _kfse(d, m, **opt)) for m in ("fast", "l0")]
        print(f"{name:46s} {row[0]:10.4f} {row[1]:10.4f}")
    oracle = _oracle(d)
    print(f"{'oracle: KF dropping the true attacked entries':46s} {_score(d, oracle):10.4f}")


def _oracle(d: dict) -> np.ndarray:
    """A Kalman filter that drops exactly the attacked entries from step 0."""
    oracle = KalmanFilter(d["system"], d["Q"], d["R"], **d["prior"])
    xs = []
    for k, y in enumerate(d["Ys"]):
        if k:
            oracle.predict()
        xs.append(oracle.update(y, drop=d["E"][k] != 0).x)
    return np.array(xs)


#: ``--mitm all``'s columns after the draw's name
ALL_COLUMNS = ("KF (gated)", "SE (l0)", "KF+SE", "no fusion", "no persist.", "Q=(1e-3)²",
               "KF+SE k>=3T", "oracle")


def _draw(extra: tuple[str, ...]) -> tuple:
    d = _mitm_setup(extra)
    a, m = d["run"].arrays, d["run"].metrics
    late = d["scored"] & (np.arange(len(d["Ys"])) >= 3 * d["T"])
    n = d["system"].n_states
    return (",".join(extra), m["KF (gated)"]["position_rmse"], m["SE (l0)"]["position_rmse"],
            m["KF+SE"]["position_rmse"], _score(d, _kfse(d, "KF+SE", fusion="none")),
            _score(d, _kfse(d, "KF+SE", persistence=None)),
            _score(d, _kfse(d, "KF+SE", Q=np.full(n, 1e-3**2))), _score(d, a["x_KFSE"], late),
            _score(d, _oracle(d)))


def mitm_all(workers: int = 2) -> None:
    """Every draw: the scenario's rows, two variants of the default and the oracle."""
    from concurrent.futures import ProcessPoolExecutor

    from secest.experiments.reproduce import mitm_draws
    from secest.scenarios import load_scenario

    with ProcessPoolExecutor(workers) as pool:
        rows = list(pool.map(_draw, mitm_draws(load_scenario("mitm"))))
    print("MITM, every draw: position RMSE (m) over the steps the scenario scores")
    widths = [max(9, len(c)) for c in ALL_COLUMNS]
    print(f"{'extra states':18s} " + " ".join(f"{c:>{w}s}" for c, w in zip(ALL_COLUMNS, widths,
                                                                            strict=True)))
    for r in rows:
        print(f"{r[0]:18s} " + " ".join(f"{v:{w}.4f}" for v, w in zip(r[1:], widths,
                                                                       strict=True)))
    cols = np.array([r[1:] for r in rows])
    for label, vals in (("median", np.median(cols, 0)), ("worst", cols.max(0)),
                        ("within 5 cm", (cols <= 0.05).sum(0))):
        print(f"{label:18s} " + " ".join(f"{v:{w}.4g}" for v, w in zip(vals, widths,
                                                                        strict=True)))
    se = cols[:, 1]
    worse = (cols > se[:, None]).sum(0)
    print(f"{'worse than SE(l0)':18s} " + " ".join(f"{v:{w}d}" for v, w in zip(worse, widths,
                                                                                strict=True)))


#: ``--persistence``'s held-out MITM variant: the scenario's seed replaced (attack and noise)
HELD_OUT_SEED = 2017
#: Attacks that know the persistence rule (run length L = ceil(persistence · T), at least 2),
#: within the shipped budget of two sensors per step, built from the shipped attack's matrix:
#: "short runs": the ramp on p_x switched off one step in every L, so no flagged run of p_x is
#: L long (the rule never fires on it); "p_y dropped": 5 m noise on p_y in bursts of L steps
#: every T − L + 1 steps (instead of on a random sensor), so every window holds a whole burst
#: and p_y, clean two thirds of the time, is left out of every fusion.
ADAPTIVE = ("short runs", "p_y dropped")


def _adaptive_attack(d: dict, kind: str, run_length: int) -> np.ndarray:
    E, T = d["E"].copy(), d["T"]
    names = list(d["sensors"])
    px, py = names.index("p_x"), names.index("p_y")
    steps = np.arange(len(E))
    if kind == "short runs":
        E[steps % run_length == run_length - 1, px] = 0.0
    else:
        burst = steps % (T - run_length + 1) < run_length
        others = [i for i in range(len(names)) if i != px]
        E[np.ix_(burst, others)] = 0.0
        E[burst, py] = np.random.default_rng(0).normal(0.0, 5.0, int(burst.sum()))
    return E


def _redecode(d: dict, E: np.ndarray) -> dict:
    """The draw with its attack replaced by ``E`` (the truth and the noise kept): decoded
    again, and scored from l0's first answer as the scenario does."""
    from secest.experiments import scenario as sc
    from secest.scenarios import load_scenario

    s = load_scenario("mitm")
    Ys = d["Ys"] - d["E"] + E
    decoded = {m: sc.decode_stream(d["system"], d["T"], m, d["tol"], Ys, sc.method_options(s, m))
               for m in ("fast", "l0")}
    decoded["KF+SE"] = sc.with_fallback(decoded["l0"], decoded["fast"])
    x_se = sc.secure_estimates(d["system"], d["T"], decoded["l0"], d["tol"], E)[0]
    scored = (np.arange(len(Ys)) >= d["T"] - 1) & np.isfinite(x_se).all(axis=1)
    return {**d, "Ys": Ys, "E": E, "decoded": decoded, "scored": scored, "x_se": x_se}


def _mitm_light(extra: tuple[str, ...], seed: int | None = None) -> dict:
    """One MITM draw as :func:`secest.experiments.mitm.run_mitm` simulates it (the same model,
    attack and noise streams; ``seed`` replaces the scenario's), without its estimators: the
    fields of :func:`_mitm_setup` that :func:`_redecode` needs (it decodes and scores)."""
    import dataclasses

    from secest.experiments import config as cf
    from secest.experiments import scenario as sc
    from secest.scenarios import load_scenario

    s = load_scenario("mitm")
    if seed is not None:
        s = dataclasses.replace(s, seed=seed)
    quad = sc.quadrotor()
    _, attack_rng, noise_rng = np.random.default_rng(s.seed).spawn(3)
    sensors = tuple(s.model.measure) + tuple(sorted(extra, key=quad.state_names.index))
    n, p = quad.n_states, len(sensors)
    N = cf.n_steps(s, quad.dt)
    design = sc.secure_design(quad, sensors, s)
    system = secest.LTISystem(quad.A0 + quad.B @ design.G, quad.measure(*sensors))
    _, T, _ = cf.q_and_horizon(s, system, "the secure design")
    x0 = np.zeros(n)
    x0[[quad.state_names.index(k) for k in sc.POSITIONS]] = s.reference.start
    attack = cf.make_attack(s, sensors, N, quad.dt, attack_rng)
    traj = simulate_receiver(system, x0, N, process_cov=cf.noise_cov(s.noise.process_std, n),
                             meas_cov=cf.noise_cov(s.noise.measurement_std, p), attack=attack,
                             rng=noise_rng)
    Qf, Rf = sc.filter_noise(s, n, p)
    return {"system": system, "T": T, "tol": cf.attack_tol(s), "Ys": traj.measurements,
            "X": traj.states, "E": np.asarray(traj.attack), "Q": Qf, "R": Rf,
            "prior": {"x0": np.zeros(n), "P0": np.full(n, sc.PRIOR_STD**2)},
            "pos": [quad.state_names.index(k) for k in sc.POSITIONS], "sensors": sensors}


def _persistence_draw(args: tuple) -> dict:
    """One draw's rows of ``--persistence``: KF+SE per value (None: the rule off) and SE (l0),
    on the shipped draw, the held-out seed, and (the default and None only) the adaptive
    attacks."""
    extra, values = args
    out = {}
    for label, seed in (("tuned", None), ("held-out seed", HELD_OUT_SEED)):
        base = _mitm_light(extra, seed)
        d = _redecode(base, base["E"])
        out[label] = ([_score(d, _kfse(d, "KF+SE", persistence=v)) for v in values],
                      _score(d, d["x_se"]))
        if seed is None:
            shipped = base
    run_length = max(2, math.ceil(PERSISTENCE * shipped["T"] - 1e-9))  # the default's
    for kind in ADAPTIVE:
        d = _redecode(shipped, _adaptive_attack(shipped, kind, run_length))
        out[kind] = ([_score(d, _kfse(d, "KF+SE", persistence=v)) for v in (PERSISTENCE, None)],
                     _score(d, d["x_se"]))
    return out


def _random_persistence(values: list, n_seeds: int = 10) -> tuple[list, list]:
    """The first mode's random systems (held out): the default KF+SE on l0 per value, and SE
    (l0), state RMSE after the window fills."""
    sigma, q_noise = RANDOM_SIGMA, RANDOM_Q
    rows, se = [], []
    for seed in range(n_seeds):
        rng, system, T, attack = _random_case(seed)
        filters = {str(v): SecureKalmanFilter(
            system, q_noise**2, sigma**2, T, P0=10.0, method="l0", persistence=v,
            decoder_options={"tol": 4 * sigma}) for v in values}
        run = _run_random(rng, system, attack, filters)
        rows.append([float(np.sqrt(np.mean((run.estimates[str(v)].x[T:] - run.states[T:]) ** 2)))
                     for v in values])
        x_se = run.estimates[str(values[0])].x_secure[T:] - run.states[T:]
        se.append(float(np.sqrt(np.nanmean(x_se**2))))
    return rows, se


def persistence_table(values: list, workers: int = 2) -> None:
    """``--persistence``: the sensitivity table (see the module docstring)."""
    from concurrent.futures import ProcessPoolExecutor

    from secest.experiments.reproduce import mitm_draws
    from secest.scenarios import load_scenario

    values = [*values, None]
    draws = mitm_draws(load_scenario("mitm"))
    with ProcessPoolExecutor(workers) as pool:
        per_draw = list(pool.map(_persistence_draw, [(e, values) for e in draws]))
    labels = ["none" if v is None else f"{v:g}" for v in values]
    groups = [("MITM, 21 draws, seed 2016 (chosen on these)", "tuned"),
              (f"MITM, 21 draws, seed {HELD_OUT_SEED} (held out)", "held-out seed"),
              *((f"MITM, 21 draws, adaptive: {k}", k) for k in ADAPTIVE)]
    print("KF+SE (default but persistence) position RMSE (m) per persistence value")
    print(f"{'persistence':>12s} {'median':>9s} {'worst':>9s} {'<= 5 cm':>8s} {'> SE(l0)':>9s}")
    for title, key in groups:
        cols = np.array([r[key][0] for r in per_draw])
        se = np.array([r[key][1] for r in per_draw])
        print(f"{title}; SE (l0): median {np.median(se):.4f}, worst {se.max():.4f}")
        shown = labels if key in ("tuned", "held-out seed") else [f"{PERSISTENCE:g}", "none"]
        for j, lab in enumerate(shown):
            c = cols[:, j]
            print(f"{lab:>12s} {np.median(c):9.4f} {c.max():9.4f} {int((c <= 0.05).sum()):8d} "
                  f"{int((c > se).sum()):9d}")
    rows, se = _random_persistence(values)
    cols, se = np.array(rows), np.array(se)
    print(f"random systems, 10 seeds (held out; state RMSE, σ = 0.05); SE (l0): median "
          f"{np.median(se):.4f}, worst {se.max():.4f}")
    for j, lab in enumerate(labels):
        c = cols[:, j]
        print(f"{lab:>12s} {np.median(c):9.4f} {c.max():9.4f} {'':>8s} {int((c > se).sum()):9d}")


#: ``--adaptive``: attacks within two sensors per step that turn the persistence rule against
#: the filter (run length L = ceil(PERSISTENCE · T), at least 2), on the MITM model:
#: "hop": the scenario's ramp moves to the next sensor every L − 1 steps (never a flagged run
#: of L on its own), with 5 m noise on one random other sensor each step (which, landing on the
#: ramp's next sensor, makes runs of L); "rot-noise": the ramp on p_x throughout, the 5 m noise
#: on the other sensors in turn, L steps each (every noise sensor has a run of L).
ADAPTIVE_ATTACKS = ("hop", "rot-noise")
#: ``--adaptive``'s draws (the worst and the seed's) and its seeds (noise and attack streams)
ADAPTIVE_DRAWS = (("theta_x", "v_z"), ("theta_y", "v_z"))
ADAPTIVE_SEEDS = (1, 2, 3)


def _rule_attack(d: dict, kind: str, run_length: int, rng: np.random.Generator) -> np.ndarray:
    """The ``ADAPTIVE_ATTACKS`` matrix (N, p) on the draw ``d``, with the scenario's ramp rate."""
    N, p = d["E"].shape
    px = list(d["sensors"]).index("p_x")
    slope = d["E"][1, px] - d["E"][0, px]  # the scenario's ramp on p_x, per step
    ramp_k = slope * np.arange(N)
    E = np.zeros((N, p))
    for t in range(N):
        if kind == "hop":
            i = (t // (run_length - 1)) % p
            E[t, i] = ramp_k[t]
            E[t, rng.choice([o for o in range(p) if o != i])] = rng.normal() * 5.0
        else:
            others = [o for o in range(p) if o != px]
            E[t, px] = ramp_k[t]
            E[t, others[(t // run_length) % len(others)]] = rng.normal() * 5.0
    return E


def _adaptive_row(args: tuple) -> tuple:
    """One row of ``--adaptive``: the default KF+SE, the rule off, SE (l0) and the oracle."""
    extra, kind, seed = args
    base = _mitm_light(extra, seed)  # the scenario's model with noise streams of ``seed``
    run_length = max(2, math.ceil(PERSISTENCE * base["T"] - 1e-9))
    d = _redecode(base, _rule_attack(base, kind, run_length, np.random.default_rng(seed)))
    return (",".join(extra), kind, seed, _score(d, _kfse(d, "KF+SE")),
            _score(d, _kfse(d, "KF+SE", persistence=None)), _score(d, d["x_se"]),
            _score(d, _oracle(d)))


def adaptive_table(workers: int = 2) -> None:
    """``--adaptive``: the ``ADAPTIVE_ATTACKS`` on ``ADAPTIVE_DRAWS`` over ``ADAPTIVE_SEEDS``."""
    from concurrent.futures import ProcessPoolExecutor

    jobs = [(e, k, s) for e in ADAPTIVE_DRAWS for k in ADAPTIVE_ATTACKS for s in ADAPTIVE_SEEDS]
    with ProcessPoolExecutor(workers) as pool:
        rows = list(pool.map(_adaptive_row, jobs))
    print("MITM model, attacks on the persistence rule: position RMSE (m), scored from l0's "
          "first answer")
    cols = ("KF+SE", "no persist.", "SE (l0)", "oracle")
    print(f"{'extra states':14s} {'attack':10s} {'seed':>4s} " + " ".join(f"{c:>11s}"
                                                                         for c in cols))
    for r in rows:
        print(f"{r[0]:14s} {r[1]:10s} {r[2]:4d} " + " ".join(f"{v:11.4f}" for v in r[3:]))
    ratio = np.array([r[3] / r[4] for r in rows])
    print(f"KF+SE / no persist.: median {np.median(ratio):.2f}, worst {ratio.max():.2f}")


if __name__ == "__main__":
    if not __package__:  # run as a file: the bench package's single-threaded BLAS is not set
        sys.exit("run it as: .venv/bin/python -m bench.bench_kfse_correction [options]")
    if len(sys.argv) > 4 and sys.argv[1] == "--persistence" and sys.argv[3:5] == ["--mitm",
                                                                                   "all"]:
        persistence_table([float(v) for v in sys.argv[2].split(",")])
    elif len(sys.argv) > 1 and sys.argv[1] == "--adaptive":
        adaptive_table()
    elif len(sys.argv) > 2 and sys.argv[1] == "--mitm" and sys.argv[2] == "all":
        mitm_all()
    elif len(sys.argv) > 1 and sys.argv[1] == "--mitm":
        mitm(tuple(sys.argv[2].split(",")) if len(sys.argv) > 2 else None)
    else:
        main(int(sys.argv[1]) if len(sys.argv) > 1 else 10)
