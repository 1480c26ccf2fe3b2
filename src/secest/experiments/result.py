"""A finished scenario run (:class:`ScenarioRun`) and the silent progress callback."""

from __future__ import annotations

from dataclasses import dataclass

from ..scenarios import Scenario


def silent(message: str) -> None:
    """The progress callback that prints nothing."""


@dataclass(frozen=True, slots=True)
class ScenarioRun:
    """A finished scenario run.

    Attributes
    ----------
    scenario : Scenario
        The resolved configuration (after ``--seed`` and ``--quick`` changes).
    metrics : dict
        JSON-ready scores (see :func:`secest.experiments.scenario.run_scenario`).
    arrays : dict of str to ndarray
        What the figures and metrics are computed from (written to ``trajectories.npz``).
    info : dict
        JSON-ready facts of the run: sensors, horizon, q, designs' supports and margins.
    """

    scenario: Scenario
    metrics: dict
    arrays: dict
    info: dict
