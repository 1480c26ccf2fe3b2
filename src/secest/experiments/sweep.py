"""Monte-Carlo sweeps of decoders over a grid, run through any ``concurrent.futures.Executor``.

A sweep config (TOML) names a grid over ``q``, ``T``, noise ``σ``, attack type and magnitude,
decoder, number of measured outputs and system family. Every combination is a *cell*; the cells
that differ only in the decoder form a *scenario* and see the very same windows, so decoders
are compared on paired data.

Reproducibility: ``SeedSequence(seed).spawn(n_scenarios)`` gives each scenario its seed (grid
order); a scenario's seed spawns one child per system, which spawns one per task (a batch of
windows). Results depend only on the config, never on the engine, the worker count or the order
in which tasks finish, so ``results.csv`` is byte-identical however the sweep was run. Wall-clock
figures, which cannot be, go to ``timing.csv`` only.

Output folder (every file written atomically):

- ``cells/<cell>.json``: one per finished cell (its values, counts, errors and timing); a rerun
  with the same config skips these cells, so an interrupted sweep resumes where it stopped;
- ``results.csv``: one row per finished cell, in grid order (rewritten after every cell);
- ``timing.csv``: median and mean decode time per window per cell;
- ``config.json``: the normalised config; a rerun into a folder holding a different config is
  refused;
- ``phase.png``: exact-recovery rate against ``q`` for each ``T`` and decoder, and time per
  window (see :func:`secest.plots.plot_phase`); with several values on the other axes (noise,
  attack, magnitude, ...), one diagram per combination: ``phase.png``, ``phase_2.png``, ...

Recovery
--------
A decoder *recovers* a window when ``‖x̂0 − x0‖₂ ≤ recovery_rtol · ‖x0‖₂ + recovery_factor · ε``,
with ``ε`` the error of the *oracle*: least squares on the rows the attacker did not touch (zero
without noise, so the test is then ``1e-6`` relative). A filter (``gated-kf``) is judged the same
way on its estimate of the window's last state ``x(T−1)``, against the oracle's ``A^(T−1) x̂0``.
A result whose status is not a success (``not_unique``, ``solver_failed``, …) never recovers.
"""

from __future__ import annotations

import concurrent.futures as cf
import csv
import hashlib
import io
import itertools
import json
import math
import multiprocessing
import os
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .._validation import InputError
from ..decoders import METHODS, SecureDecoder
from ..io import load_model, load_toml, write_json_atomic, write_text_atomic
from ..systems import LTISystem

__all__ = [
    "SweepConfigError",
    "SweepConfig",
    "SweepResult",
    "GRID_KEYS",
    "FILTERS",
    "load_sweep_config",
    "parse_sweep_config",
    "run_sweep",
    "make_executor",
    "random_system",
    "attack_windows",
    "format_phase_table",
]

#: Grid axes and their defaults (each a list in the config).
GRID_KEYS: dict[str, list] = {
    "q": [2],
    "T": [46],
    "noise": [0.0],
    "attack": ["random"],
    "magnitude": [100.0],
    "decoder": ["lad"],
    "measured": [5],
    "system": ["random"],
}
ATTACKS = ("none", "random", "fixed", "stealthy")
#: Baselines that are filters, not window decoders.
FILTERS = ("gated-kf",)
SWEEP_KEYS = {
    "name": str, "seed": int, "windows": int, "systems": int, "batch": int,
    "recovery_rtol": float, "recovery_factor": float,
}
SYSTEM_KEYS = {"n_states": int, "lam_range": list}
DEFAULTS = {
    "name": "sweep", "seed": 0, "windows": 200, "systems": 4, "batch": 200,
    "recovery_rtol": 1e-6, "recovery_factor": 10.0,
}
#: Measurement-noise floor of the gated-KF baseline on noise-free windows (its R must be > 0;
#: 1e-6 made the innovation covariance lose definiteness on some systems).
KF_SIGMA_FLOOR = 1e-4
RESULT_COLUMNS = [
    "cell", "system", "measured", "T", "q", "noise", "attack", "magnitude", "decoder",
    "windows", "recovered", "rate", "success", "not_unique", "failed", "median_error",
    "max_error",
]


class SweepConfigError(InputError):
    """A sweep config that is malformed: the message names the key."""


# -- configuration ---------------------------------------------------------------------------
@dataclass(frozen=True, slots=True)
class SweepConfig:
    """A validated sweep config (see the module docstring for the keys)."""

    name: str
    seed: int
    windows: int
    systems: int
    batch: int
    recovery_rtol: float
    recovery_factor: float
    grid: dict = field(hash=False)
    system_params: dict = field(hash=False)
    decoder_options: dict = field(hash=False)
    base_dir: str = "."

    def to_dict(self) -> dict:
        return {
            "name": self.name, "seed": self.seed, "windows": self.windows,
            "systems": self.systems, "batch": self.batch,
            "recovery_rtol": self.recovery_rtol, "recovery_factor": self.recovery_factor,
            "grid": self.grid, "system": self.system_params, "decoders": self.decoder_options,
        }

    @property
    def digest(self) -> str:
        text = json.dumps(self.to_dict(), sort_keys=True)
        return hashlib.sha256(text.encode()).hexdigest()[:16]

    def scenarios(self) -> list[dict]:
        """Grid combinations without the decoder axis, in grid order."""
        axes = [k for k in GRID_KEYS if k != "decoder"]
        return [dict(zip(axes, vals, strict=True))
                for vals in itertools.product(*(self.grid[k] for k in axes))]

    def cells(self) -> list[dict]:
        """Every grid combination (scenario × decoder), in grid order, with ``scenario`` index."""
        out = []
        for i, sc in enumerate(self.scenarios()):
            for dec in self.grid["decoder"]:
                out.append({**sc, "decoder": dec, "scenario": i})
        return out


def _type_name(t) -> str:
    return {int: "an integer", float: "a number", str: "a string", list: "a list"}[t]


def _check_type(where: str, key: str, value, t):
    if t is float and isinstance(value, int) and not isinstance(value, bool):
        return float(value)
    if isinstance(value, bool) or not isinstance(value, t):
        raise SweepConfigError(f"{where} {key} must be {_type_name(t)}; got {value!r}")
    return value


def parse_sweep_config(data: Mapping, source: str = "config", base_dir: str = ".") -> SweepConfig:
    """Validate a sweep config mapping; errors name the table and key.

    Raises
    ------
    SweepConfigError
        For an unknown table or key, a value of the wrong type or out of range, an unknown
        decoder, attack or system, or decoder options the decoder does not take.
    """
    tables = {"sweep", "grid", "system", "decoders"}
    unknown = sorted(set(data) - tables)
    if unknown:
        raise SweepConfigError(
            f"{source}: unknown table(s) {unknown}; expected some of {sorted(tables)}"
        )
    for t in tables & set(data):
        if not isinstance(data[t], Mapping):
            raise SweepConfigError(f"{source}: [{t}] must be a table; got {data[t]!r}")
    sw = dict(data.get("sweep", {}))
    bad = sorted(set(sw) - set(SWEEP_KEYS))
    if bad:
        raise SweepConfigError(
            f"{source}: [sweep] unknown key(s) {bad}; expected some of {sorted(SWEEP_KEYS)}"
        )
    params = dict(DEFAULTS)
    for key, t in SWEEP_KEYS.items():
        if key in sw:
            params[key] = _check_type(f"{source}: [sweep]", key, sw[key], t)
    for key in ("windows", "systems", "batch"):
        if params[key] < 1:
            raise SweepConfigError(f"{source}: [sweep] {key} must be >= 1; got {params[key]}")
    if params["seed"] < 0:
        raise SweepConfigError(f"{source}: [sweep] seed must be >= 0; got {params['seed']}")
    for key in ("recovery_rtol", "recovery_factor"):
        if not (math.isfinite(params[key]) and params[key] >= 0):
            raise SweepConfigError(f"{source}: [sweep] {key} must be a finite number >= 0; "
                                   f"got {params[key]}")
    if params["windows"] % params["systems"]:
        raise SweepConfigError(
            f"{source}: [sweep] windows={params['windows']} must be a multiple of "
            f"systems={params['systems']}"
        )

    system_params = {"n_states": 10, "lam_range": [0.5, 0.99]}
    st = dict(data.get("system", {}))
    bad = sorted(set(st) - set(SYSTEM_KEYS))
    if bad:
        raise SweepConfigError(
            f"{source}: [system] unknown key(s) {bad}; expected some of {sorted(SYSTEM_KEYS)}"
        )
    for key, t in SYSTEM_KEYS.items():
        if key in st:
            system_params[key] = _check_type(f"{source}: [system]", key, st[key], t)
    if system_params["n_states"] < 1:
        raise SweepConfigError(f"{source}: [system] n_states must be >= 1; "
                               f"got {system_params['n_states']}")
    lam = system_params["lam_range"]
    if (len(lam) != 2 or not all(isinstance(v, (int, float)) and not isinstance(v, bool)
                                 for v in lam) or not 0 < lam[0] < lam[1]):
        raise SweepConfigError(
            f"{source}: [system] lam_range must be [low, high] with 0 < low < high; got {lam!r}"
        )
    system_params["lam_range"] = [float(v) for v in lam]

    gr = dict(data.get("grid", {}))
    bad = sorted(set(gr) - set(GRID_KEYS))
    if bad:
        raise SweepConfigError(
            f"{source}: [grid] unknown key(s) {bad}; expected some of {list(GRID_KEYS)}"
        )
    grid = {}
    for key, default in GRID_KEYS.items():
        vals = gr.get(key, default)
        if not isinstance(vals, list):
            vals = [vals]
        if not vals:
            raise SweepConfigError(f"{source}: [grid] {key} must be a non-empty list")
        if len(set(map(repr, vals))) != len(vals):
            raise SweepConfigError(f"{source}: [grid] {key} has repeated values: {vals!r}")
        grid[key] = [_grid_value(source, key, v, base_dir) for v in vals]
    n = system_params["n_states"]
    for T in grid["T"]:
        for m in grid["measured"]:
            if T * m < n:
                raise SweepConfigError(
                    f"{source}: [grid] T={T} with measured={m} gives {T * m} rows; "
                    f"expected at least n_states={n}"
                )
    for q in grid["q"]:
        for m in grid["measured"]:
            if q >= m:
                raise SweepConfigError(
                    f"{source}: [grid] q={q} must be below measured={m} (the sensor count)"
                )

    dec = dict(data.get("decoders", {}))
    options = {}
    for name, opts in dec.items():
        if name not in METHODS and name not in FILTERS:
            raise SweepConfigError(
                f"{source}: [decoders.{name}] unknown decoder; expected one of "
                f"{sorted(METHODS) + list(FILTERS)}"
            )
        if not isinstance(opts, Mapping):
            raise SweepConfigError(f"{source}: [decoders.{name}] must be a table; got {opts!r}")
        allowed = ("gate",) if name in FILTERS else METHODS[name].options
        bad = sorted(set(opts) - set(allowed))
        if bad:
            raise SweepConfigError(
                f"{source}: [decoders.{name}] unknown option(s) {bad}; expected some of "
                f"{list(allowed)}"
            )
        options[name] = dict(opts)
    return SweepConfig(
        **params, grid=grid, system_params=system_params, decoder_options=options,
        base_dir=str(base_dir),
    )


def _grid_value(source: str, key: str, v, base_dir: str):
    where = f"{source}: [grid] {key}"
    if key in ("q", "T", "measured"):
        if isinstance(v, bool) or not isinstance(v, int):
            raise SweepConfigError(f"{where} entries must be integers; got {v!r}")
        low = 0 if key == "q" else 1
        if v < low:
            raise SweepConfigError(f"{where} entries must be >= {low}; got {v}")
        return v
    if key in ("noise", "magnitude"):
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0:
            raise SweepConfigError(f"{where} entries must be finite numbers >= 0; got {v!r}")
        return float(v)
    if key == "attack":
        if v not in ATTACKS:
            raise SweepConfigError(f"{where} entries must be one of {list(ATTACKS)}; got {v!r}")
        return v
    if key == "decoder":
        if v not in METHODS and v not in FILTERS:
            raise SweepConfigError(
                f"{where} entries must be one of {sorted(METHODS) + list(FILTERS)}; got {v!r}"
            )
        return v
    if key == "system":
        if not isinstance(v, str):
            raise SweepConfigError(f"{where} entries must be 'random' or a model file; got {v!r}")
        if v != "random":
            path = Path(v) if Path(v).is_absolute() else Path(base_dir) / v
            if not path.is_file():
                raise SweepConfigError(f"{where}: model file {str(path)!r} not found")
        return v
    raise AssertionError(key)  # pragma: no cover


def load_sweep_config(path: str | os.PathLike) -> SweepConfig:
    """Read and validate a sweep config file (TOML)."""
    path = Path(path)
    return parse_sweep_config(load_toml(path), source=str(path), base_dir=str(path.parent))


# -- windows ---------------------------------------------------------------------------------
def random_system(rng: np.random.Generator, n_states: int, n_sensors: int,
                  lam_range: Sequence[float] = (0.5, 0.99)) -> LTISystem:
    """A system with ``n_states`` distinct positive real eigenvalues (uniform in ``lam_range``),
    random eigenvectors and a dense Gaussian ``C`` (so every ``|supp(C v_i)|`` is full)."""
    lam = np.sort(rng.uniform(lam_range[0], lam_range[1], n_states))
    V = rng.normal(size=(n_states, n_states))
    A = V @ np.diag(lam) @ np.linalg.solve(V, np.eye(n_states))  # A = V Λ V⁻¹
    C = rng.normal(size=(n_sensors, n_states))
    return LTISystem(A, C)


def attack_windows(rng: np.random.Generator, Phi: np.ndarray, N: int, T: int, p: int, q: int,
                   kind: str, magnitude: float, noise: float):
    """``N`` windows ``Y = Φ x0 + E + V``: returns ``(X0, Y, attacked)`` of shapes (N, n),
    (N, T, p), (N, T, p).

    ``x0 ~ N(0, I)``; ``V ~ N(0, noise²)``. Attacks, with ``s = max|Φ x0|`` of the window:
    ``random``: ``q`` sensors drawn anew each step, values ``N(0, (magnitude·s)²)``; ``fixed``:
    the same ``q`` sensors over the window (Fawzi et al.'s setting), same values; ``stealthy``:
    with ``z`` random of norm ``magnitude·‖x0‖``, the ``q`` sensors where ``|Φ z|`` is largest at
    each step are set to agree with ``x0 + z``; ``none``: no attack.
    """
    n = Phi.shape[1]
    X0 = rng.normal(size=(N, n))
    clean = (X0 @ Phi.T).reshape(N, T, p)
    mask = np.zeros((N, T, p), dtype=bool)
    E = np.zeros((N, T, p))
    if q > 0 and kind != "none":
        s = np.abs(clean).max(axis=(1, 2))[:, None, None]
        if kind == "random":
            order = np.argsort(rng.random((N, T, p)), axis=2)[:, :, :q]
            np.put_along_axis(mask, order, True, axis=2)
            E = np.where(mask, rng.normal(size=(N, T, p)) * magnitude * s, 0.0)
        elif kind == "fixed":
            order = np.argsort(rng.random((N, p)), axis=1)[:, :q]
            sens = np.zeros((N, p), dtype=bool)
            np.put_along_axis(sens, order, True, axis=1)
            mask[:] = sens[:, None, :]
            E = np.where(mask, rng.normal(size=(N, T, p)) * magnitude * s, 0.0)
        elif kind == "stealthy":
            Z = rng.normal(size=(N, n))
            Z *= (magnitude * np.linalg.norm(X0, axis=1) / np.linalg.norm(Z, axis=1))[:, None]
            PZ = (Z @ Phi.T).reshape(N, T, p)
            order = np.argsort(-np.abs(PZ), axis=2, kind="stable")[:, :, :q]
            np.put_along_axis(mask, order, True, axis=2)
            E = np.where(mask, PZ, 0.0)
    Y = clean + E
    if noise > 0:
        Y = Y + rng.normal(size=(N, T, p)) * noise
    return X0, Y, mask


# -- tasks -----------------------------------------------------------------------------------
@dataclass(frozen=True, slots=True)
class _Task:
    cell: int
    system_index: int
    batch_index: int
    n_windows: int
    values: dict
    system_seed: np.random.SeedSequence
    window_seed: np.random.SeedSequence
    system_params: dict
    options: dict
    base_dir: str


_CACHE: dict = {}
_CACHE_SIZE = 16


def _cached(key, make: Callable):
    if key not in _CACHE:
        if len(_CACHE) >= _CACHE_SIZE:
            _CACHE.pop(next(iter(_CACHE)))
        _CACHE[key] = make()
    return _CACHE[key]


def _system_for(task: _Task) -> tuple[tuple, LTISystem]:
    """The task's system and a key naming it (for the per-process caches)."""
    family, m = task.values["system"], task.values["measured"]
    if family == "random":
        sp = task.system_params
        key = ("sys", task.system_seed.entropy, task.system_seed.spawn_key, m,
               sp["n_states"], tuple(sp["lam_range"]))
        return key, _cached(key, lambda: random_system(
            np.random.default_rng(task.system_seed), sp["n_states"], m, sp["lam_range"]))
    path = Path(family) if Path(family).is_absolute() else Path(task.base_dir) / family
    key = ("model", str(path), m)
    model = _cached(("model", str(path)), lambda: load_model(path))
    return key, model if m >= model.n_sensors else model.with_sensors(range(m))


def _run_task(task: _Task) -> dict:
    """Decode one batch of windows; returns per-window arrays (deterministic) and timings."""
    v = task.values
    sys_key, system = _system_for(task)
    T, q, p = v["T"], v["q"], system.n_sensors
    Phi = system.observability(T)
    rng = np.random.default_rng(task.window_seed)
    X0, Y, mask = attack_windows(rng, Phi, task.n_windows, T, p, q, v["attack"],
                                 v["magnitude"], v["noise"])
    # the oracle: least squares on the rows the attacker left alone
    oracle = np.empty_like(X0)
    for i in range(task.n_windows):
        keep = ~mask[i].ravel()
        oracle[i] = np.linalg.lstsq(Phi[keep], Y[i].ravel()[keep], rcond=None)[0]
    name = v["decoder"]
    times = np.empty(task.n_windows)
    est = np.full_like(X0, np.nan)
    status: list[str] = []
    if name in FILTERS:
        est, status, times, truth, oracle = _run_filter(system, Y, X0, oracle, v, task.options)
    else:
        opts = dict(task.options)
        if name == "l0" and v["noise"] > 0 and "tol" not in opts:
            opts["tol"] = 4.0 * v["noise"]
        key = ("dec", sys_key, T, name, json.dumps(opts, sort_keys=True))
        dec = _cached(key, lambda: SecureDecoder(system, T, method=name, **opts))
        for i in range(task.n_windows):
            t0 = time.perf_counter()
            res = dec.decode(Y[i])
            times[i] = time.perf_counter() - t0
            est[i] = res.x0
            status.append("success" if res.success else str(res.status))
        truth = X0
    return {"cell": task.cell, "system_index": task.system_index,
            "batch_index": task.batch_index, "truth": truth, "estimate": est,
            "oracle": oracle, "status": status, "times": times}


def _run_filter(system, Y, X0, oracle, values, options):
    """The innovation-gated Kalman filter over each window, judged on ``x(T−1)``.

    Model: ``Q = 0`` (the windows have no process noise), ``R = max(σ, KF_SIGMA_FLOOR)² I``, prior
    ``N(0, I)`` (the law ``x0`` is drawn from), gate from options (default the filter's). A
    window on which the filter breaks down numerically (the innovation covariance loses
    definiteness with so small an ``R``) counts as ``failed``.
    """
    from ..filters import GatedKalmanFilter  # baseline owned by filters.py

    N, T, _ = Y.shape
    sigma = max(values["noise"], KF_SIGMA_FLOOR)
    kw = {"gate": options["gate"]} if "gate" in options else {}
    kf = GatedKalmanFilter(system, Q=0.0, R=sigma**2, x0=np.zeros(system.n_states), P0=1.0, **kw)
    AT = np.linalg.matrix_power(system.A, T - 1)
    est = np.empty_like(X0)
    times = np.empty(N)
    status = []
    for i in range(N):
        t0 = time.perf_counter()
        try:
            with np.errstate(all="ignore"):
                est[i] = kf.filter(Y[i]).x[-1]
        except (np.linalg.LinAlgError, ValueError):  # S lost definiteness (R is tiny): failed
            est[i] = np.nan
        times[i] = time.perf_counter() - t0
        ok = bool(np.all(np.isfinite(est[i])))
        status.append("success" if ok else "failed")
    return est, status, times, X0 @ AT.T, oracle @ AT.T


# -- aggregation -----------------------------------------------------------------------------
def _summarise(cfg: SweepConfig, cell: dict, parts: list[dict]) -> dict:
    parts = sorted(parts, key=lambda d: (d["system_index"], d["batch_index"]))
    truth = np.concatenate([d["truth"] for d in parts])
    est = np.concatenate([d["estimate"] for d in parts])
    oracle = np.concatenate([d["oracle"] for d in parts])
    status = [s for d in parts for s in d["status"]]
    times = np.concatenate([d["times"] for d in parts])
    scale = np.linalg.norm(truth, axis=1)
    err = np.linalg.norm(est - truth, axis=1)
    err = np.where(np.isfinite(err), err, np.inf)
    oracle_err = np.linalg.norm(oracle - truth, axis=1)
    success = np.array([s == "success" for s in status])
    ok = success & (err <= cfg.recovery_rtol * scale + cfg.recovery_factor * oracle_err)
    rel = err / np.maximum(scale, np.finfo(float).tiny)
    counts = {s: status.count(s) for s in sorted(set(status))}
    return {
        "cell": _cell_id(cell),
        "values": {k: cell[k] for k in GRID_KEYS},
        "windows": int(len(status)),
        "recovered": int(ok.sum()),
        "rate": float(ok.mean()),
        "success": int(success.sum()),
        "not_unique": int(counts.get("not_unique", 0)),
        "failed": int(len(status) - success.sum()),
        "median_error": float(np.median(rel)),
        "max_error": float(np.max(rel)),
        "statuses": counts,
        "time_median_ms": float(np.median(times) * 1e3),
        "time_mean_ms": float(np.mean(times) * 1e3),
    }


def _cell_id(cell: dict) -> str:
    sysname = "random" if cell["system"] == "random" else Path(cell["system"]).stem
    return (f"{sysname}-m{cell['measured']}-T{cell['T']}-q{cell['q']}-s{cell['noise']:g}-"
            f"{cell['attack']}-a{cell['magnitude']:g}-{cell['decoder']}")


def _fmt(x: float) -> str:
    if math.isinf(x):
        return "inf"
    return f"{x:.6e}"


def _results_csv(rows: list[dict]) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(RESULT_COLUMNS)
    for r in rows:
        v = r["values"]
        w.writerow([
            r["cell"], v["system"], v["measured"], v["T"], v["q"], f"{v['noise']:g}", v["attack"],
            f"{v['magnitude']:g}", v["decoder"], r["windows"], r["recovered"], f"{r['rate']:.6f}",
            r["success"], r["not_unique"], r["failed"], _fmt(r["median_error"]),
            _fmt(r["max_error"]),
        ])
    return buf.getvalue()


def _timing_csv(rows: list[dict]) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["cell", "decoder", "T", "q", "time_median_ms", "time_mean_ms"])
    for r in rows:
        v = r["values"]
        w.writerow([r["cell"], v["decoder"], v["T"], v["q"], f"{r['time_median_ms']:.4f}",
                    f"{r['time_mean_ms']:.4f}"])
    return buf.getvalue()


# -- execution -------------------------------------------------------------------------------
class SerialExecutor(cf.Executor):
    """Runs each task at submission, in this process (``workers=0``; handy for debugging)."""

    def submit(self, fn, /, *args, **kwargs):
        fut: cf.Future = cf.Future()
        try:
            fut.set_result(fn(*args, **kwargs))
        except BaseException as err:  # noqa: BLE001 - handed to the caller through the future
            fut.set_exception(err)
        return fut


def make_executor(workers: int = 1, engine: str = "process", scheduler: str | None = None):
    """An executor and a closer: processes (default), Dask (``scheduler`` or a LocalCluster),
    or ``SerialExecutor`` for ``workers=0``.

    Raises
    ------
    InputError
        For an unknown engine, or ``dask`` when Dask is not installed.
    """
    if scheduler is not None:
        engine = "dask"
    if engine not in ("process", "dask"):
        raise InputError(f"engine must be 'process' or 'dask'; got {engine!r}")
    if engine == "dask":
        try:
            from distributed import Client, LocalCluster
        except ImportError as err:
            raise InputError("the dask engine needs dask: pip install 'secest[dask]'") from err
        if scheduler is not None:
            client = Client(scheduler)
            cluster = None
        else:
            cluster = LocalCluster(n_workers=max(workers, 1), threads_per_worker=1,
                                   processes=True, dashboard_address=None)
            client = Client(cluster)

        def close():
            client.close()
            if cluster is not None:
                cluster.close()

        return client.get_executor(pure=False), close
    if workers == 0:
        ex = SerialExecutor()
        return ex, ex.shutdown
    ex = cf.ProcessPoolExecutor(max_workers=workers,
                                mp_context=multiprocessing.get_context("spawn"))
    return ex, lambda: ex.shutdown(wait=True, cancel_futures=True)


class _Progress:
    """One stderr line, rewritten in place, only when stderr is a terminal."""

    def __init__(self, total: int, stream=None) -> None:
        self.stream = stream if stream is not None else sys.stderr
        self.total = total
        self.done = 0
        self.enabled = bool(getattr(self.stream, "isatty", lambda: False)())
        self.t0 = time.perf_counter()

    def update(self, done: int, cells: int, cells_total: int) -> None:
        self.done = done
        if not self.enabled:
            return
        frac = done / max(self.total, 1)
        width = 30
        bar = "#" * int(width * frac) + "-" * (width - int(width * frac))
        el = time.perf_counter() - self.t0
        eta = el / frac - el if frac > 0 else float("nan")
        self.stream.write(f"\rsweep [{bar}] {done}/{self.total} tasks, {cells}/{cells_total} "
                          f"cells, {el:.0f}s elapsed, ETA {eta:.0f}s ")
        self.stream.flush()

    def close(self) -> None:
        if self.enabled:
            self.stream.write("\n")
            self.stream.flush()


@dataclass(frozen=True, slots=True)
class SweepResult:
    """What :func:`run_sweep` did: the per-cell summaries (grid order) and the output files."""

    rows: tuple
    computed: int
    reused: int
    out_dir: Path
    results_csv: Path
    phase_png: Path | None
    elapsed: float


def _scenario_seeds(cfg: SweepConfig) -> list[list[tuple]]:
    """Per scenario, per system: ``(system_seed, [batch seeds])``, spawned once each.

    ``SeedSequence.spawn`` is stateful (a second call gives new children), so the seeds are
    spawned here once and shared by every decoder of the scenario: they see the same windows.
    """
    per_system = cfg.windows // cfg.systems
    n_batches = math.ceil(per_system / cfg.batch)
    out = []
    for ss in np.random.SeedSequence(cfg.seed).spawn(len(cfg.scenarios())):
        systems = []
        for sys_ss in ss.spawn(cfg.systems):
            system_seed, windows_ss = sys_ss.spawn(2)
            systems.append((system_seed, windows_ss.spawn(n_batches)))
        out.append(systems)
    return out


def _plan(cfg: SweepConfig, todo: list[tuple[int, dict]]) -> list[_Task]:
    seeds = _scenario_seeds(cfg)
    per_system = cfg.windows // cfg.systems
    tasks = []
    for ci, cell in todo:
        for si, (system_seed, batch_seeds) in enumerate(seeds[cell["scenario"]]):
            for bi, b_ss in enumerate(batch_seeds):
                size = min(cfg.batch, per_system - bi * cfg.batch)
                tasks.append(_Task(
                    cell=ci, system_index=si, batch_index=bi, n_windows=size,
                    values={k: cell[k] for k in GRID_KEYS}, system_seed=system_seed,
                    window_seed=b_ss, system_params=cfg.system_params,
                    options=cfg.decoder_options.get(cell["decoder"], {}), base_dir=cfg.base_dir,
                ))
    return tasks


def run_sweep(cfg: SweepConfig, out_dir: str | os.PathLike, *, executor: cf.Executor | None = None,
              workers: int = 1, progress_stream=None, plot: bool = True,
              max_cells: int | None = None) -> SweepResult:
    """Run (or resume) a sweep, writing into ``out_dir`` (see the module docstring).

    Parameters
    ----------
    cfg : SweepConfig
    out_dir : path
    executor : concurrent.futures.Executor, optional
        Where tasks run; default a ``ProcessPoolExecutor`` of ``workers`` processes
        (``workers=0``: in this process).
    workers : int
    progress_stream : file, optional
        Where the progress line goes (default stderr; shown only on a terminal).
    plot : bool
        Draw ``phase.png`` at the end (needs matplotlib).
    max_cells : int, optional
        Stop after this many newly finished cells (for tests of resuming).

    Raises
    ------
    InputError
        If ``out_dir`` holds a sweep of a different config.
    """
    t_start = time.perf_counter()
    out = Path(out_dir)
    cells_dir = out / "cells"
    cells_dir.mkdir(parents=True, exist_ok=True)
    cfg_file = out / "config.json"
    meta = {"digest": cfg.digest, "config": cfg.to_dict()}
    if cfg_file.exists():
        old = json.loads(cfg_file.read_text())
        if old.get("digest") != cfg.digest:
            raise InputError(
                f"out_dir {str(out)!r} holds a sweep of a different config (digest "
                f"{old.get('digest')}, expected {cfg.digest}); use a new --out folder"
            )
    else:
        write_json_atomic(cfg_file, meta)
    for stale in [*out.glob(".*.tmp"), *cells_dir.glob(".*.tmp")]:
        stale.unlink(missing_ok=True)  # temp files of a run killed mid-write
    cells = cfg.cells()
    done: dict[int, dict] = {}
    for ci, cell in enumerate(cells):
        f = cells_dir / f"{_cell_id(cell)}.json"
        if f.exists():
            done[ci] = json.loads(f.read_text())
    reused = len(done)
    todo = [(ci, c) for ci, c in enumerate(cells) if ci not in done]
    tasks = _plan(cfg, todo)
    remaining = {ci: 0 for ci, _ in todo}
    for t in tasks:
        remaining[t.cell] += 1
    parts: dict[int, list] = {ci: [] for ci, _ in todo}
    prog = _Progress(len(tasks), progress_stream)
    own = executor is None
    close = None
    if own and tasks:
        executor, close = make_executor(workers)
    computed = 0
    try:
        if tasks:
            futures = [executor.submit(_run_task, t) for t in tasks]
            n_done = 0
            for fut in cf.as_completed(futures):
                res = fut.result()
                n_done += 1
                ci = res["cell"]
                parts[ci].append(res)
                remaining[ci] -= 1
                if remaining[ci] == 0:
                    summary = _summarise(cfg, cells[ci], parts.pop(ci))
                    write_json_atomic(cells_dir / f"{summary['cell']}.json", summary)
                    done[ci] = summary
                    computed += 1
                    _write_tables(out, cells, done)
                    if max_cells is not None and computed >= max_cells:
                        for f in futures:
                            f.cancel()
                        break
                prog.update(n_done, len(done), len(cells))
    finally:
        prog.close()
        if close is not None:
            close()
    _write_tables(out, cells, done)
    phase = None
    if plot and len(done) == len(cells):
        phase = _plot(out, cfg, [done[i] for i in sorted(done)])
    return SweepResult(
        rows=tuple(done[i] for i in sorted(done)), computed=computed, reused=reused,
        out_dir=out, results_csv=out / "results.csv", phase_png=phase,
        elapsed=time.perf_counter() - t_start,
    )


def _write_tables(out: Path, cells: list, done: dict) -> None:
    rows = [done[i] for i in sorted(done)]
    write_text_atomic(out / "results.csv", _results_csv(rows))
    write_text_atomic(out / "timing.csv", _timing_csv(rows))


def _phase_groups(rows: Sequence[dict]) -> list[tuple[dict, dict]]:
    """The rows split by every axis other than T, q and decoder, in the grid's order (one phase
    diagram per combination of noise, attack, magnitude, ...): ``[(fixed values, cells)]`` with
    ``cells[(T, decoder, q)]`` the row of that cell."""
    groups: dict[tuple, tuple[dict, dict]] = {}
    for r in rows:
        v = r["values"]
        fixed = {k: x for k, x in v.items() if k not in ("T", "q", "decoder")}
        key = tuple(sorted((k, repr(x)) for k, x in fixed.items()))
        groups.setdefault(key, (fixed, {}))[1][(v["T"], v["decoder"], v["q"])] = r
    return list(groups.values())


def _phase_png_name(index: int) -> str:
    return "phase.png" if index == 0 else f"phase_{index + 1}.png"


def _plot(out: Path, cfg: SweepConfig, rows: Sequence[dict]) -> Path | None:
    """``phase.png`` for the first combination of the other axes, ``phase_2.png``, ... for the
    next ones (each titled with its values). Returns the path of ``phase.png``."""
    try:
        from ..plots import plot_phase
    except ImportError:  # pragma: no cover - plots module without plot_phase
        return None
    first = None
    for i, (fixed, cells) in enumerate(_phase_groups(rows)):
        rate = {key: r["rate"] for key, r in cells.items()}
        times = {key: r["time_median_ms"] for key, r in cells.items()}
        subtitle = ", ".join(f"{k}={v}" for k, v in fixed.items())
        try:
            path = plot_phase(out / _phase_png_name(i), rate, times,
                              title=f"{cfg.name}: {subtitle}")
        except ImportError:  # pragma: no cover - matplotlib missing
            return None
        first = first or path
    return first


def format_phase_table(rows: Sequence[dict]) -> str:
    """Text table: exact-recovery rate per decoder and q (one block per T), median ms/window;
    one such table per combination of the other axes (noise, attack, magnitude, ...)."""
    lines: list[str] = []
    for i, (fixed, cells) in enumerate(_phase_groups(rows)):
        Ts = sorted({T for T, _, _ in cells})
        qs = sorted({q for _, _, q in cells})
        decs = list(dict.fromkeys(d for _, d, _ in cells))
        if i:
            lines.append("")
        lines.append("fixed: " + ", ".join(f"{k}={v}" for k, v in fixed.items())
                     + f"  ({_phase_png_name(i)})")
        for T in Ts:
            head = f"T={T:<4} {'decoder':<10}" + "".join(f"{'q=' + str(q):>9}" for q in qs)
            lines += ["", head + f"{'ms/window':>11}"]
            for d in decs:
                row = [cells.get((T, d, q)) for q in qs]
                rates = "".join(f"{c['rate'] * 100:8.1f}%" if c else f"{'-':>9}" for c in row)
                ms = [c["time_median_ms"] for c in row if c]
                lines.append(f"{'':<7}{d:<10}{rates}{np.median(ms) if ms else float('nan'):>11.3f}")
    return "\n".join(lines)
