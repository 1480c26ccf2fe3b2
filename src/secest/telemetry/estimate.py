"""Secure estimation over a user's measurement file (``secest estimate``).

The model file is an ordinary secest model (``A``, ``C``, optional ``B``, ``dt``, ``sensors``,
``states``, ``inputs``) plus the noise the filters assume: ``noise_std`` (one number, or one per
sensor) and optional ``process_std`` (one number, or one per state). :func:`estimate_file`
streams the data file through the library's default secure estimator
(:class:`secest.SecureKalmanFilter` with its defaults) and, for comparison, the plain and the
5σ-gated Kalman filter, writing rows as they come: memory stays bounded whatever the file size.
"""

from __future__ import annotations

import csv
import os
import time
from dataclasses import dataclass, field

import numpy as np

from .._validation import InputError, as_int
from ..analysis import analyze
from ..decoders import DEFAULT_METHOD, METHODS
from ..filters import GatedKalmanFilter, KalmanFilter, SecureKalmanFilter
from ..io import ModelFileError, load_toml, staged_folder, system_from_mapping, write_json_atomic
from ..systems import LTISystem
from .csvdata import DEFAULT_CHUNK_ROWS, read_measurements

__all__ = [
    "DEFAULT_PROCESS_STD",
    "EstimationModel",
    "EstimateSummary",
    "load_estimation_model",
    "estimate_file",
]

#: Process-noise standard deviation per state and step when the model file gives none.
DEFAULT_PROCESS_STD = 1e-3
#: Points kept for the figure: the trace is thinned (every other point, flags OR-ed) beyond this.
PLOT_POINTS = 4000
_SUCCESS = {"optimal", "converged"}
#: Windows left out of ``us_per_window``: the first ones pay for compilation and caches.
WARMUP_WINDOWS = 10


@dataclass(frozen=True, slots=True)
class EstimationModel:
    """A model file's system and the noise its filters assume (standard deviations)."""

    system: LTISystem
    noise_std: np.ndarray
    process_std: np.ndarray


def _std(value: object, size: int, key: str, source: str, what: str) -> np.ndarray:
    arr = np.atleast_1d(np.asarray(value, dtype=object))
    try:
        out = arr.astype(float)
    except (TypeError, ValueError) as err:
        raise ModelFileError(f"{source}: {key} must be a number or a list of numbers") from err
    if out.ndim != 1 or out.size not in (1, size):
        raise ModelFileError(
            f"{source}: {key} has {out.size} entries; expected 1 or {size} ({what})"
        )
    if not np.all(np.isfinite(out)) or np.any(out < 0):
        raise ModelFileError(f"{source}: {key} must be finite and >= 0; got {value!r}")
    return np.broadcast_to(out, (size,)).copy()


def load_estimation_model(
    path: str | os.PathLike,
    *,
    noise_std: float | None = None,
    process_std: float | None = None,
) -> EstimationModel:
    """Read a model file with the noise keys; ``noise_std`` / ``process_std`` override them.

    Raises
    ------
    ModelFileError
        For a bad model, a noise entry of the wrong length or sign, or no measurement noise at
        all (neither ``noise_std`` in the file nor the argument).
    """
    source = str(path)
    data = dict(load_toml(path))
    file_noise = data.pop("noise_std", None)
    file_process = data.pop("process_std", None)
    system = system_from_mapping(data, source=source)
    p, n = system.n_sensors, system.n_states
    if noise_std is None and file_noise is None:
        raise ModelFileError(
            f"{source}: no measurement noise; expected noise_std in the model (one number or "
            f"one per sensor, {p}) or --noise-std"
        )
    noise = _std(file_noise if noise_std is None else noise_std, p, "noise_std", source,
                 f"one per sensor: {list(system.sensor_names)}")
    if np.any(noise <= 0):
        raise ModelFileError(f"{source}: noise_std must be > 0 for every sensor; got {noise}")
    proc = DEFAULT_PROCESS_STD if process_std is None and file_process is None else (
        file_process if process_std is None else process_std)
    process = _std(proc, n, "process_std", source, f"one per state: {list(system.state_names)}")
    return EstimationModel(system, noise, process)


@dataclass(frozen=True, slots=True)
class EstimateSummary:
    """What ``secest estimate`` measured; :meth:`to_dict` is ``summary.json``."""

    rows: int
    q: int | None
    horizon: int
    method: str
    flagged: dict[str, int]
    windows: int
    windows_not_answered: int
    us_per_window: float | None
    files: tuple[str, ...] = field(default=())

    def to_dict(self) -> dict:
        return {
            "rows": self.rows,
            "q": self.q,
            "horizon": self.horizon,
            "method": self.method,
            "estimator": "SecureKalmanFilter (library defaults)",
            "flagged": self.flagged,
            "windows": self.windows,
            "windows_not_answered": self.windows_not_answered,
            "us_per_window": self.us_per_window,
            "files": list(self.files),
        }


def choose_horizon(system: LTISystem, q: int | None, horizon: int | None) -> tuple[int | None, int]:
    """``(q, T)``: ``T`` as given, else Theorem 1's for ``q`` (default: the most correctable).

    Raises
    ------
    InputError
        If no horizon is given and Theorem 1 gives none.
    """
    if horizon is not None:
        T = as_int("--horizon", horizon, low=1)
        if q is not None:
            analyze(system, q=q)  # checks the range of q
        return q, T
    report = analyze(system, q=q)
    if report.horizon is None:
        raise InputError(
            "Theorem 1 gives no horizon for this model (" + "; ".join(report.reasons)
            + "); pass --horizon T"
        )
    return report.q, int(report.horizon)


class _Thinned:
    """A bounded trace for the figure: when full, every other row is dropped (flags OR-ed)."""

    def __init__(self, width: int, n_flags: int, limit: int = PLOT_POINTS) -> None:
        self.limit, self.stride, self._skip = limit, 1, 0
        self.t: list[float] = []
        self.x: list[np.ndarray] = []
        self.flags: list[np.ndarray] = []
        self._pending = np.zeros(n_flags, dtype=bool)

    def add(self, t: float, x: np.ndarray, flags: np.ndarray) -> None:
        self._pending |= flags
        self._skip += 1
        if self._skip < self.stride:
            return
        self._skip = 0
        self.t.append(t)
        self.x.append(x)
        self.flags.append(self._pending.copy())
        self._pending[:] = False
        if len(self.t) >= self.limit:
            self.t, self.x = self.t[::2], self.x[::2]
            f = self.flags
            self.flags = [a | b for a, b in zip(f[::2], f[1::2] + [f[-1]] * (len(f) % 2),
                                                strict=True)]
            self.stride *= 2


def estimate_file(
    model: EstimationModel,
    data: str | os.PathLike,
    out: str | os.PathLike,
    *,
    q: int | None = None,
    horizon: int | None = None,
    method: str | None = None,
    chunk_rows: int = DEFAULT_CHUNK_ROWS,
    plot: bool = True,
) -> EstimateSummary:
    """Stream ``data`` through the estimators and write ``out/``.

    Writes ``estimates.csv`` (``time``; the secure estimate, one column per state;
    ``attacked:<sensor>`` 0/1; then the plain and gated Kalman filters' states as
    ``KF:<state>`` and ``KF (gated):<state>``), ``summary.json`` and, with matplotlib and
    ``plot``, ``estimates.png``. Everything is written into a temporary folder that becomes
    ``out`` at the end: a bad row anywhere leaves no ``out`` behind.

    Raises
    ------
    DataFileError
        For a bad data file (naming row and column).
    InputError
        For a bad ``q``, ``horizon`` or ``method``.
    """
    system = model.system
    if method is not None and method not in METHODS:
        raise InputError(f"--method must be one of {sorted(METHODS)}; got {method!r}")
    q, T = choose_horizon(system, q, horizon)
    R = model.noise_std**2
    Q = model.process_std**2
    secure_kwargs = {} if method is None else {"method": method}
    secure = SecureKalmanFilter(system, Q, R, T, **secure_kwargs)
    filters = {"KF": KalmanFilter(system, Q, R), "KF (gated)": GatedKalmanFilter(system, Q, R)}
    states, sensors = list(system.state_names), list(system.sensor_names)
    header = (["time", *states] + [f"attacked:{s}" for s in sensors]
              + [f"{name}:{s}" for name in filters for s in states])
    flagged = np.zeros(len(sensors), dtype=int)
    windows = not_answered = rows = 0
    secure_s = 0.0
    trace = _Thinned(len(states), len(sensors))
    written: list[str] = []
    with staged_folder(out) as tmp:
        with (tmp / "estimates.csv").open("w", newline="", encoding="utf-8") as fh:
            writer = csv.writer(fh)
            writer.writerow(header)
            u_prev = None
            for chunk in read_measurements(data, sensors, system.input_names,
                                           chunk_rows=chunk_rows):
                lines = []
                for t, y, u in zip(chunk.time, chunk.Y, chunk.U, strict=True):
                    start = time.perf_counter()
                    est = secure.step(y, u_prev)
                    elapsed = time.perf_counter() - start
                    kf_x = [f.step(y, u_prev).x for f in filters.values()]
                    u_prev = u if system.n_inputs else None
                    if est.decoded:
                        windows += 1
                        if windows > WARMUP_WINDOWS:
                            secure_s += elapsed
                        if est.decode_status not in _SUCCESS:
                            not_answered += 1
                    flagged += est.flagged
                    rows += 1
                    trace.add(float(t), est.x, est.flagged)
                    lines.append([f"{t:.9g}", *(f"{v:.9g}" for v in est.x),
                                  *(str(int(b)) for b in est.flagged),
                                  *(f"{v:.9g}" for x in kf_x for v in x)])
                writer.writerows(lines)
        written.append("estimates.csv")
        summary = EstimateSummary(
            rows=rows, q=q, horizon=T, method=method or DEFAULT_METHOD,
            flagged={s: int(c) for s, c in zip(sensors, flagged, strict=True)},
            windows=windows, windows_not_answered=not_answered,
            us_per_window=(round(1e6 * secure_s / (windows - WARMUP_WINDOWS), 1)
                           if windows > WARMUP_WINDOWS else None),
            files=(),
        )
        if plot:
            try:
                from .figures import plot_estimates

                plot_estimates(tmp / "estimates.png", np.array(trace.t), np.array(trace.x),
                               np.array(trace.flags), states, sensors)
                written.append("estimates.png")
            except ImportError:
                pass  # the caller says so (matplotlib is an optional extra)
        written.append("summary.json")
        summary = _with_files(summary, written)
        write_json_atomic(tmp / "summary.json", summary.to_dict())
    return summary


def _with_files(summary: EstimateSummary, files: list[str]) -> EstimateSummary:
    d = {f: getattr(summary, f) for f in EstimateSummary.__dataclass_fields__}
    d["files"] = tuple(files)
    return EstimateSummary(**d)
