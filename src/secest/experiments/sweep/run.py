"""Running a sweep: the windows (attacks from :mod:`secest.attacks`), the tasks, the executors,
and :func:`run_sweep` (resumable, results independent of the engine and worker count)."""

from __future__ import annotations

import concurrent.futures as cf
import json
import math
import multiprocessing
import os
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ... import attacks
from ..._validation import InputError
from ...analysis import max_correctable
from ...decoders import SecureDecoder
from ...io import as_folder, load_model, write_json_atomic
from ...progress import Progress
from ...systems import LTISystem
from .config import FILTERS, GRID_KEYS, VARIANTS, SweepConfig
from .report import cell_id, plot_phases, summarise, write_tables

__all__ = [
    "SweepResult", "run_sweep", "make_executor", "SerialExecutor", "random_system",
    "attack_window", "attack_windows", "KF_SIGMA_FLOOR",
]

#: Measurement-noise floor of the gated-KF baseline on noise-free windows (its R must be > 0;
#: 1e-6 made the innovation covariance lose definiteness on some systems).
KF_SIGMA_FLOOR = 1e-4


def random_system(rng: np.random.Generator, n_states: int, n_sensors: int,
                  lam_range: Sequence[float] = (0.5, 0.99)) -> LTISystem:
    """A system with ``n_states`` distinct positive real eigenvalues (uniform in ``lam_range``),
    random eigenvectors and a dense Gaussian ``C`` (so every ``|supp(C v_i)|`` is full)."""
    lam = np.sort(rng.uniform(lam_range[0], lam_range[1], n_states))
    V = rng.normal(size=(n_states, n_states))
    A = V @ np.diag(lam) @ np.linalg.solve(V, np.eye(n_states))  # A = V Λ V⁻¹
    C = rng.normal(size=(n_sensors, n_states))
    return LTISystem(A, C)


#: Largest attack (a std, or max |Φz|) a window may get: the attack generators' own limit (the
#: decoders are tested on data up to 1e300, and a Gaussian value beyond the float range then
#: needs a draw of 1e8 stds).
MAX_ATTACK = attacks.MAX_ATTACK


def attack_window(rng: np.random.Generator, system: LTISystem, Phi: np.ndarray, q: int,
                  kind: str, magnitude: float, pattern: str = "per-step") -> tuple:
    """One window's ``x0 ~ N(0, I)``, clean measurements and attack (from :mod:`secest.attacks`).

    With ``s = max|Φ x0|`` of the window, attacks are: ``random``: values ``N(0, (magnitude·s)²)``
    on ``q`` sensors drawn anew each step (:func:`~secest.attacks.gaussian_noise`); ``fixed``:
    the same on ``q`` sensors drawn once (Fawzi et al.'s setting); ``stealthy``: with ``z``
    random of norm ``magnitude·‖x0‖``, the attacked entries agree with ``x0 + z`` where ``|Φz|``
    is largest (:func:`~secest.attacks.stealthy`); ``none`` (or ``q = 0``, ``magnitude = 0``):
    no attack. Pattern ``burst`` spends the same budget ``K = q·T`` in bursts of
    ``S = min(2q, p − 1)`` sensors: ``random`` at ``⌈K/S⌉`` random steps
    (:func:`~secest.attacks.burst`), ``stealthy`` on the ``K`` largest entries of ``|Φz|`` with
    at most ``S`` per step (:func:`~secest.attacks.budget_adversary`).
    """
    n, p = system.n_states, system.n_sensors
    T = Phi.shape[0] // p
    x0 = rng.normal(size=n)
    clean = (Phi @ x0).reshape(T, p)
    if q == 0 or kind == "none" or magnitude == 0:
        return x0, clean, attacks.no_attack(T, p)
    with np.errstate(over="ignore", invalid="ignore"):
        std = magnitude * float(np.abs(clean).max())
        z = rng.normal(size=n) if kind == "stealthy" else None
        if z is not None:
            z *= magnitude * float(np.linalg.norm(x0)) / np.linalg.norm(z)
        peak = std if z is None else float(np.abs(Phi @ z).max())
    if not peak <= MAX_ATTACK:  # also NaN
        raise InputError(
            f"[grid] magnitude = {magnitude:g} times the window's signal scale "
            f"({float(np.abs(clean).max()):.3g}) exceeds the float range; expected attacks of "
            f"at most {MAX_ATTACK:g}"
        )
    size = min(2 * q, p - 1)
    if kind == "stealthy":
        if pattern == "burst":
            return x0, clean, attacks.budget_adversary(system, T, q * T, max_per_step=size, z=z,
                                                       Phi=Phi)
        return x0, clean, attacks.stealthy(system, T, q, z=z, Phi=Phi)
    if pattern == "burst":
        return x0, clean, attacks.burst(T, p, size, std, budget=q * T, rng=rng)
    sensors = range(p) if kind == "random" else sorted(rng.choice(p, size=q, replace=False))
    return x0, clean, attacks.gaussian_noise(T, p, list(sensors), std, count=q, rng=rng)


def attack_windows(rng: np.random.Generator, system: LTISystem, N: int, T: int, q: int,
                   kind: str, magnitude: float, noise: float, pattern: str = "per-step"):
    """``N`` windows ``Y = Φ x0 + E + V`` (see :func:`attack_window`; ``V ~ N(0, noise²)``):
    returns ``(X0, Y, attacked)`` of shapes (N, n), (N, T, p), (N, T, p)."""
    return _windows(rng, system, system.observability(T), N, q, kind, magnitude, noise, pattern)


def _windows(rng: np.random.Generator, system: LTISystem, Phi: np.ndarray, N: int, q: int,
             kind: str, magnitude: float, noise: float, pattern: str):
    """:func:`attack_windows` on the window's ``Φ``, which the caller has already."""
    p = system.n_sensors
    T = Phi.shape[0] // p
    X0 = np.empty((N, system.n_states))
    Y = np.empty((N, T, p))
    mask = np.zeros((N, T, p), dtype=bool)
    for i in range(N):
        X0[i], clean, attack = attack_window(rng, system, Phi, q, kind, magnitude, pattern)
        Y[i] = attack.apply(clean)
        mask[i] = attack.mask
        if noise > 0:
            Y[i] += rng.normal(size=(T, p)) * noise
    return X0, Y, mask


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
    T, q = v["T"], v["q"]
    Phi = system.observability(T)
    rng = np.random.default_rng(task.window_seed)
    X0, Y, mask = _windows(rng, system, Phi, task.n_windows, q, v["attack"], v["magnitude"],
                           v["noise"], v["pattern"])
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
        method, preset = VARIANTS.get(name, (name, {}))
        opts = dict(task.options)
        if "budget" in preset and "budget" not in opts:
            opts["budget"] = max_correctable(system.n_sensors) * T
        if method == "l0" and v["noise"] > 0 and "tol" not in opts:
            opts["tol"] = 4.0 * v["noise"]
        key = ("dec", sys_key, T, name, json.dumps(opts, sort_keys=True))
        dec = _cached(key, lambda: SecureDecoder(system, T, method=method, **opts))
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
    from ...filters import GatedKalmanFilter  # the gated baseline (filters/gated.py)

    N, T, _ = Y.shape
    sigma = max(values["noise"], KF_SIGMA_FLOOR)
    kw = {"gate": options["gate"]} if "gate" in options else {}
    kf = GatedKalmanFilter(system, Q=0.0, R=sigma**2, x0=np.zeros(system.n_states), P0=1.0, **kw)
    to_end = system.propagator(T - 1).power  # x0 carried to the window's last step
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
    return est, status, times, X0 @ to_end.T, oracle @ to_end.T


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
            # ":0": any free port for the scheduler's HTTP server (None still binds 8787,
            # which another sweep or program on the machine may hold)
            cluster = LocalCluster(n_workers=max(workers, 1), threads_per_worker=1,
                                   processes=True, dashboard_address=":0")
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
        If ``out_dir`` holds a sweep of a different config, or is a file.
    """
    t_start = time.perf_counter()
    out = as_folder(out_dir, "out_dir")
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
        f = cells_dir / f"{cell_id(cell)}.json"
        if f.exists():
            done[ci] = json.loads(f.read_text())
    reused = len(done)
    todo = [(ci, c) for ci, c in enumerate(cells) if ci not in done]
    tasks = _plan(cfg, todo)
    remaining = {ci: 0 for ci, _ in todo}
    for t in tasks:
        remaining[t.cell] += 1
    parts: dict[int, list] = {ci: [] for ci, _ in todo}
    prog = Progress(progress_stream)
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
                    summary = summarise(cfg, cells[ci], parts.pop(ci))
                    write_json_atomic(cells_dir / f"{summary['cell']}.json", summary)
                    done[ci] = summary
                    computed += 1
                    write_tables(out, [done[i] for i in sorted(done)])
                    if max_cells is not None and computed >= max_cells:
                        for f in futures:
                            f.cancel()
                        break
                prog.bar(n_done, len(tasks), f"tasks, {len(done)}/{len(cells)} cells", "sweep")
    finally:
        prog.close()
        if close is not None:
            close()
    write_tables(out, [done[i] for i in sorted(done)])
    phase = None
    if plot and len(done) == len(cells):
        phase = plot_phases(out, cfg, [done[i] for i in sorted(done)])
    return SweepResult(
        rows=tuple(done[i] for i in sorted(done)), computed=computed, reused=reused,
        out_dir=out, results_csv=out / "results.csv", phase_png=phase,
        elapsed=time.perf_counter() - t_start,
    )

