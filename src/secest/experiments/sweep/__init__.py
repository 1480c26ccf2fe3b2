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

Modules: :mod:`.config` (the grid and its validation), :mod:`.run` (windows, tasks, executors,
:func:`run_sweep`), :mod:`.report` (summaries, CSV, tables, figures).
"""

from .config import (
    ATTACKS,
    DECODERS,
    FILTERS,
    GRID_KEYS,
    PATTERNS,
    VARIANTS,
    SweepConfig,
    SweepConfigError,
    load_sweep_config,
    parse_sweep_config,
)
from .report import format_phase_table
from .run import (
    SweepResult,
    attack_window,
    attack_windows,
    make_executor,
    random_system,
    run_sweep,
)

__all__ = [
    "SweepConfigError", "SweepConfig", "SweepResult", "GRID_KEYS", "ATTACKS", "PATTERNS",
    "FILTERS", "VARIANTS", "DECODERS", "load_sweep_config", "parse_sweep_config", "run_sweep",
    "make_executor", "random_system", "attack_window", "attack_windows", "format_phase_table",
]
