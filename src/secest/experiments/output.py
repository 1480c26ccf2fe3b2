"""A scenario run on disk: the resolved config as TOML, ``metrics.json``, ``trajectories.npz``
and the figures (MITM: supports, heatmaps, trajectories; GPS: the grid), staged together and
moved into place once all are written.
"""

from __future__ import annotations

from pathlib import Path

from ..io import save_npz_atomic, staged_folder, write_json_atomic, write_text_atomic
from ..models import quadrotor
from ..scenarios import Scenario, to_mapping
from .config import POSITIONS
from .estimators import array_tag
from .result import ScenarioRun

__all__ = ["figures", "scenario_toml", "write_run"]


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    return repr(v)


def scenario_toml(s: Scenario) -> str:
    """The resolved scenario as TOML (every parameter explicit); loads back to the same."""
    data = to_mapping(s)
    lines = [f"{k} = {_toml_value(v)}" for k, v in data.items() if not isinstance(v, dict)]
    for section, body in data.items():
        if not isinstance(body, dict):
            continue
        lines.append(f"\n[{section}]")
        tables = {}
        for k, v in body.items():
            if isinstance(v, dict):
                tables[k] = v
            else:
                lines.append(f"{k} = {_toml_value(v)}")
        for k, table in tables.items():
            lines.append(f"\n[{section}.{k}]")
            lines.extend(f'"{kk}" = {_toml_value(vv)}' for kk, vv in table.items())
    return "\n".join(lines) + "\n"


def write_run(run: ScenarioRun, out: str | Path) -> list[Path]:
    """Write a run: ``config.toml``, ``metrics.json``, ``trajectories.npz`` and its figures.

    Staged in a temporary folder (:func:`secest.io.staged_folder`): a run that fails part way
    (a figure that cannot be drawn) leaves ``out`` as it was, not half written.

    Raises
    ------
    InputError
        If ``out`` exists and is not a folder.
    """
    out = Path(out)
    with staged_folder(out) as tmp:
        written = [
            write_text_atomic(tmp / "config.toml", scenario_toml(run.scenario)),
            write_json_atomic(tmp / "metrics.json", {"metrics": run.metrics, "info": run.info}),
            save_npz_atomic(tmp / "trajectories.npz", **run.arrays),
        ]
        written.extend(figures(run, tmp))
    return [out / path.relative_to(tmp) for path in written]


def figures(run: ScenarioRun, out: Path) -> list[Path]:
    """The figures of one run (MITM: supports, heatmaps, trajectories; GPS: the grid)."""
    from .. import plots

    a, info = run.arrays, run.info
    quad = quadrotor()
    pos = [quad.state_names.index(k) for k in POSITIONS]
    if run.scenario.kind == "mitm":
        fly = info["flown_design"]
        other = "lqr" if fly == "secure" else "secure"
        label = {"secure": "secure design", "lqr": "LQR"}
        rows = [
            (f"SE, {label['lqr']}", a["attack_estimate_lqr"],
             a["attack"] if fly == "lqr" else a[f"attack_{other}"]),
            (f"SE, {label['secure']}", a["attack_estimate_secure"],
             a["attack"] if fly == "secure" else a[f"attack_{other}"]),
        ]
        T = info["horizon"]
        rows = [(lab, est[T - 1 :], true[T - 1 :]) for lab, est, true in rows]
        return [
            plots.plot_supports(
                out / "supports.png",
                {
                    "LQR (q = 0)": a["supports_lqr"],
                    f"secure design (q = {info['designs']['secure']['max_correctable']}, "
                    f"min margin {info['designs']['secure']['margin']:.2f})": a["supports_secure"],
                },
                len(info["sensors"]),
                title=f"|supp(C v_i)| with sensors {', '.join(info['sensors'])}",
            ),
            plots.plot_attack_heatmaps(
                out / "attack_heatmaps.png", rows, info["sensors"], quad.dt, t0=(T - 1) * quad.dt
            ),
            plots.plot_mitm_trajectories(  # from k = T − 1, where every estimator is scored
                out / "mitm_trajectories.png",
                a["states"][T - 1 :, pos],
                {name: a[f"x_{array_tag(name)}"][T - 1 :, pos] for name in run.metrics},
            ),
        ]
    labels = list(run.metrics)
    methods = list(run.metrics[labels[0]])
    actual = {(m, label): a[f"states_{array_tag(m)}_{label}"][:, pos]
              for m in methods for label in labels}
    name = ("gps_spoofing.png" if info["model"] == run.scenario.estimator.model
            else "gps_spoofing_open_loop.png")
    return [
        plots.plot_gps_grid(
            out / name, a["reference"][:, pos], actual, methods, labels,
            title=f"GPS spoofing, {info['model']} estimator model: desired vs actual path",
        )
    ]
