"""Run one of the paper's scenarios from its config: MITM on the link, or GPS spoofing.

``run_scenario`` builds the quadrotor, the controllers, the attack and the estimators named by a
:class:`~secest.scenarios.Scenario`, simulates, scores, and returns a frozen :class:`ScenarioRun`
(metrics plus the arrays behind them). ``write_run`` puts a run on disk: the resolved config,
``metrics.json``, ``trajectories.npz`` and the figures, each written atomically.

The parts live by concern: ``config`` (what a run is built from), ``estimators`` (the compared
rows and the shared decode of each window), ``mitm`` and ``gps`` (the two runs), ``output`` (the
files); this module is their one front door.
"""

from __future__ import annotations

from collections.abc import Callable

from ..models import quadrotor  # noqa: F401 - re-exported (bench/bench_kfse_correction.py)
from ..progress import Progress
from ..scenarios import Scenario
from .config import (  # noqa: F401 - re-exported
    L0_MAX_LEAVES,
    POSITIONS,
    PRIOR_STD,
    attack_tol,
    decoder_method,
    filter_noise,
    make_attack,
    method_options,
    q_and_horizon,
    secure_design,
)
from .estimators import (  # noqa: F401 - re-exported
    PAPER_KFSE,
    array_tag,
    decode_stream,
    make_estimators,
    secure_estimates,
    with_fallback,
)
from .gps import circle_reference, run_gps
from .mitm import extra_states, run_mitm
from .output import figures, scenario_toml, write_run
from .result import ScenarioRun, silent

__all__ = ["ScenarioRun", "run_scenario", "run_mitm", "run_gps", "extra_states", "write_run",
           "scenario_toml", "figures", "Progress", "circle_reference"]


def run_scenario(s: Scenario, progress: Callable[[str], None] = silent) -> ScenarioRun:
    """Run a scenario by its ``kind``."""
    return run_mitm(s, progress) if s.kind == "mitm" else run_gps(s, progress)
