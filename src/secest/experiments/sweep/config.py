"""Sweep configs: the grid, its validation (errors name the key) and the cells it spans."""

from __future__ import annotations

import dataclasses
import hashlib
import itertools
import json
import math
import os
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

from ..._validation import InputError
from ...decoders import METHODS
from ...io import load_toml
from ...schema import check_keys, parse_table

__all__ = [
    "SweepConfigError", "SweepConfig", "GRID_KEYS", "ATTACKS", "PATTERNS", "FILTERS", "VARIANTS",
    "DECODERS", "load_sweep_config", "parse_sweep_config",
]

GRID_KEYS: dict[str, list] = {
    "q": [2],
    "T": [46],
    "noise": [0.0],
    "attack": ["random"],
    "pattern": ["per-step"],
    "magnitude": [100.0],
    "decoder": ["lad"],
    "measured": [5],
    "system": ["random"],
}
ATTACKS = ("none", "random", "fixed", "stealthy")
#: How the attacked entries are spread: ``q`` per step, or a window budget of ``q·T`` entries in
#: bursts of ``min(2q, p − 1)`` sensors (see :func:`secest.experiments.sweep.run.attack_window`).
PATTERNS = ("per-step", "burst")
#: Baselines that are filters, not window decoders.
FILTERS = ("gated-kf",)
#: Decoders that are a method with preset options: ``l0-budget`` is ``l0`` with
#: ``budget = max_correctable(p) · T`` (Theorem 1's budget form; an option overrides it).
VARIANTS = {"l0-budget": ("l0", {"budget": "max_correctable * T"})}


@dataclass(frozen=True, slots=True)
class SweepTable:
    """Schema of the ``[sweep]`` table, with its defaults."""

    name: str = "sweep"
    seed: int = 0
    windows: int = 200
    systems: int = 4
    batch: int = 200
    recovery_rtol: float = 1e-6
    recovery_factor: float = 10.0


@dataclass(frozen=True, slots=True)
class SystemTable:
    """Schema of the ``[system]`` table (the random systems), with its defaults."""

    n_states: int = 10
    lam_range: list[float] = field(default_factory=lambda: [0.5, 0.99])

#: Every name the decoder axis takes.
DECODERS = sorted(METHODS) + list(VARIANTS) + list(FILTERS)
RESULT_COLUMNS = [
    "cell", "system", "measured", "T", "q", "noise", "attack", "pattern", "magnitude", "decoder",
    "windows", "recovered", "rate", "success", "not_unique", "failed", "median_error",
    "max_error",
]


class SweepConfigError(InputError):
    """A sweep config that is malformed: the message names the key."""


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


def parse_sweep_config(data: Mapping, source: str = "config", base_dir: str = ".") -> SweepConfig:
    """Validate a sweep config mapping; errors name the table and key.

    Raises
    ------
    SweepConfigError
        For an unknown table or key, a value of the wrong type or out of range, an unknown
        decoder, attack or system, or decoder options the decoder does not take.
    """
    tables = {"sweep", "grid", "system", "decoders"}
    check_keys(data, tables, source, SweepConfigError, what="table")
    for t in tables & set(data):
        if not isinstance(data[t], Mapping):
            raise SweepConfigError(f"{source}: [{t}] must be a table; got {data[t]!r}")
    params = dataclasses.asdict(SweepTable())
    params.update(parse_table(SweepTable, data.get("sweep", {}), f"{source}: [sweep]",
                              SweepConfigError))
    for key in ("windows", "systems", "batch"):
        if params[key] < 1:
            raise SweepConfigError(f"{source}: [sweep].{key} must be >= 1; got {params[key]}")
    if params["seed"] < 0:
        raise SweepConfigError(f"{source}: [sweep].seed must be >= 0; got {params['seed']}")
    for key in ("recovery_rtol", "recovery_factor"):
        if not (math.isfinite(params[key]) and params[key] >= 0):
            raise SweepConfigError(f"{source}: [sweep].{key} must be a finite number >= 0; "
                                   f"got {params[key]}")
    if params["windows"] % params["systems"]:
        raise SweepConfigError(
            f"{source}: [sweep] windows={params['windows']} must be a multiple of "
            f"systems={params['systems']}"
        )

    system_params = dataclasses.asdict(SystemTable())
    system_params.update(parse_table(SystemTable, data.get("system", {}), f"{source}: [system]",
                                     SweepConfigError))
    if system_params["n_states"] < 1:
        raise SweepConfigError(f"{source}: [system].n_states must be >= 1; "
                               f"got {system_params['n_states']}")
    lam = system_params["lam_range"]
    if len(lam) != 2 or not 0 < lam[0] < lam[1]:
        raise SweepConfigError(
            f"{source}: [system].lam_range must be [low, high] with 0 < low < high; got {lam!r}"
        )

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
    if "fixed" in grid["attack"] and "burst" in grid["pattern"]:
        raise SweepConfigError(
            f"{source}: [grid] attack 'fixed' (the same q sensors all window) has no 'burst' "
            "pattern; expected them in separate sweeps"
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
        if name not in DECODERS:
            raise SweepConfigError(
                f"{source}: [decoders.{name}] unknown decoder; expected one of {DECODERS}"
            )
        if not isinstance(opts, Mapping):
            raise SweepConfigError(f"{source}: [decoders.{name}] must be a table; got {opts!r}")
        method = VARIANTS.get(name, (name,))[0]
        allowed = ("gate",) if name in FILTERS else METHODS[method].options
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


#: Longest window a sweep accepts (Theorem 1's horizons are tens of steps; T = 10^8 ran on
#: without an answer).
MAX_T = 10_000
#: Largest ``noise`` (a std) and ``magnitude`` (relative to the window's signal, itself O(1) to
#: O(100) for the random systems) a sweep accepts: the decoders are tested on data up to 1e300.
MAX_GRID_SIZE = 1e280


def _grid_value(source: str, key: str, v, base_dir: str):
    where = f"{source}: [grid] {key}"
    if key in ("q", "T", "measured"):
        if isinstance(v, bool) or not isinstance(v, int):
            raise SweepConfigError(f"{where} entries must be integers; got {v!r}")
        low = 0 if key == "q" else 1
        if v < low:
            raise SweepConfigError(f"{where} entries must be >= {low}; got {v}")
        if key == "T" and v > MAX_T:
            raise SweepConfigError(f"{where} entries must be at most {MAX_T} steps (the windows "
                                   f"are decoded whole); got {v}")
        return v
    if key in ("noise", "magnitude"):
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0:
            raise SweepConfigError(f"{where} entries must be finite numbers >= 0; got {v!r}")
        if v > MAX_GRID_SIZE:
            raise SweepConfigError(f"{where} entries must be at most {MAX_GRID_SIZE:g} (beyond "
                                   f"it the windows' data leave the float range); got {v!r}")
        return float(v)
    if key in ("attack", "pattern"):
        allowed = ATTACKS if key == "attack" else PATTERNS
        if v not in allowed:
            raise SweepConfigError(f"{where} entries must be one of {list(allowed)}; got {v!r}")
        return v
    if key == "decoder":
        if v not in DECODERS:
            raise SweepConfigError(f"{where} entries must be one of {DECODERS}; got {v!r}")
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

