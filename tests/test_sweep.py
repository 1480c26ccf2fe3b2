"""Sweeps: reproducible whatever the engine, resumable after a kill, configs checked by key."""

import io
import json
import signal
import subprocess
import sys
import time
import tomllib
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from secest import InputError, LTISystem
from secest.cli import main
from secest.experiments.sweep import (
    SweepConfigError,
    attack_windows,
    format_phase_table,
    load_sweep_config,
    make_executor,
    parse_sweep_config,
    random_system,
    run_sweep,
)
from secest.experiments.sweep.report import plot_phases
from secest.progress import Progress

SMALL = """
[sweep]
name = "small"
seed = 7
windows = 8
systems = 2
batch = 3
[system]
n_states = 4
[grid]
q = [0, 1, 2]
T = [8, 12]
decoder = ["lad", "l0", "group", "gated-kf"]
"""

SLOW = """
[sweep]
name = "slow"
seed = 3
windows = 40
systems = 1
batch = 20
[system]
n_states = 4
[grid]
q = [0, 1, 2, 3]
T = [10]
magnitude = [1.0, 100.0]
noise = [0.0, 0.01]
decoder = ["irl1"]
"""


def _write(tmp_path, text, name="cfg.toml"):
    path = tmp_path / name
    path.write_text(text)
    return path


@pytest.fixture(scope="module")
def serial_run(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("serial")
    cfg = load_sweep_config(_write(tmp, SMALL))
    return cfg, run_sweep(cfg, tmp / "out", workers=0)


def test_serial_run_writes_every_cell_and_the_plot(serial_run):
    cfg, res = serial_run
    assert len(res.rows) == len(cfg.cells()) == 3 * 2 * 4 and res.computed == 24
    lines = res.results_csv.read_text().splitlines()
    assert lines[0].startswith("cell,system,measured,T,q,") and len(lines) == 25
    assert res.phase_png is not None and res.phase_png.read_bytes()[:4] == b"\x89PNG"
    assert len(list((res.out_dir / "cells").glob("*.json"))) == 24
    rate = {(r["values"]["decoder"], r["values"]["T"], r["values"]["q"]): r["rate"]
            for r in res.rows}
    # no attack: every decoder recovers; l0 recovers everything inside the bound
    assert all(rate[(d, T, 0)] == 1.0 for d in ("lad", "l0", "group") for T in (8, 12))
    assert all(rate[("l0", T, q)] == 1.0 for T in (8, 12) for q in (1, 2))
    table = format_phase_table(res.rows)
    assert "q=2" in table and "l0" in table and "ms/window" in table


def test_two_workers_give_identical_results(serial_run, tmp_path):
    cfg, res = serial_run
    two = run_sweep(cfg, tmp_path / "two", workers=2, plot=False)
    assert two.results_csv.read_bytes() == res.results_csv.read_bytes()


def test_dask_local_cluster_gives_identical_results(serial_run, tmp_path):
    pytest.importorskip("distributed")
    cfg, res = serial_run
    executor, close = make_executor(2, engine="dask")
    try:
        out = run_sweep(cfg, tmp_path / "dask", executor=executor, plot=False)
    finally:
        close()
    assert out.results_csv.read_bytes() == res.results_csv.read_bytes()


def test_resume_after_a_killed_run(tmp_path):
    cfg_path = _write(tmp_path, SLOW)
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "secest.cli", "sweep", str(cfg_path), "--out", str(out),
           "--workers", "0", "--no-plot"]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    cells = out / "cells"
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and proc.poll() is None:
        if cells.is_dir() and len(list(cells.glob("*.json"))) >= 2:
            break
        time.sleep(0.01)
    assert proc.poll() is None, "the sweep finished before it could be killed"
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    before = {f.name: f.stat().st_mtime_ns for f in cells.glob("*.json")}
    assert 2 <= len(before) < 16
    for f in cells.glob("*.json"):  # what was written is whole (a kill leaves only temp files)
        assert json.loads(f.read_text())["windows"] == 40

    cfg = load_sweep_config(cfg_path)
    res = run_sweep(cfg, out, workers=0, plot=False)
    assert res.reused == len(before) and res.computed == 16 - len(before)
    for name, mtime in before.items():  # finished cells were not recomputed
        assert (cells / name).stat().st_mtime_ns == mtime
    assert not list(out.glob(".*.tmp")) and not list(cells.glob(".*.tmp"))  # leftovers cleared
    fresh = run_sweep(cfg, tmp_path / "fresh", workers=0, plot=False)
    assert res.results_csv.read_bytes() == fresh.results_csv.read_bytes()


def test_a_partial_run_resumes_without_recomputing(tmp_path):
    cfg = parse_sweep_config({"sweep": {"windows": 2, "systems": 1},
                              "system": {"n_states": 3},
                              "grid": {"q": [0, 1], "T": [6], "decoder": ["lad", "l0"]}})
    first = run_sweep(cfg, tmp_path, workers=0, plot=False, max_cells=1)
    assert first.computed == 1 and len(first.rows) == 1
    second = run_sweep(cfg, tmp_path, workers=0, plot=False)
    assert second.reused == 1 and second.computed == 3


def test_a_different_config_in_the_same_folder_is_refused(tmp_path):
    a = parse_sweep_config({"sweep": {"windows": 1, "systems": 1}, "system": {"n_states": 3},
                            "grid": {"q": [0], "T": [6]}})
    b = parse_sweep_config({"sweep": {"windows": 1, "systems": 1, "seed": 5},
                            "system": {"n_states": 3}, "grid": {"q": [0], "T": [6]}})
    run_sweep(a, tmp_path, workers=0, plot=False)
    with pytest.raises(InputError, match=r"holds a sweep of a different config"):
        run_sweep(b, tmp_path, workers=0, plot=False)
    blocker = tmp_path / "file"
    blocker.write_text("x")
    with pytest.raises(InputError, match=f"^out_dir {blocker}: exists and is not a folder; "
                       "expected a folder or a new path$"):
        run_sweep(a, blocker, workers=0, plot=False)


@pytest.mark.parametrize(
    ("data", "match"),
    [
        ({"grid": {"qq": [1]}}, r"\[grid\] unknown key\(s\) \['qq'\]"),
        ({"sweeps": {}}, r"unknown table\(s\) \['sweeps'\]"),
        ({"sweep": {"window": 3}}, r"\[sweep\]: unknown key\(s\) \['window'\]"),
        ({"sweep": {"windows": "many"}}, r"\[sweep\].windows must be an integer; got 'many'"),
        ({"sweep": {"windows": 0}}, r"\[sweep\].windows must be >= 1; got 0"),
        ({"sweep": {"seed": -1}}, r"\[sweep\].seed must be >= 0"),
        ({"sweep": {"windows": 5, "systems": 2}}, r"windows=5 must be a multiple of systems=2"),
        ({"sweep": {"recovery_rtol": -1.0}}, r"\[sweep\].recovery_rtol must be a finite number"),
        ({"sweep": []}, r"^cfg.toml: \[sweep\] must be a table; got \[\]$"),
        ({"grid": {"q": [1.5]}}, r"\[grid\] q entries must be integers; got 1.5"),
        ({"grid": {"q": []}}, r"\[grid\] q must be a non-empty list"),
        ({"grid": {"q": [1, 1]}}, r"\[grid\] q has repeated values"),
        ({"grid": {"q": [-1]}}, r"\[grid\] q entries must be >= 0; got -1"),
        ({"grid": {"q": [5]}}, r"\[grid\] q=5 must be below measured=5"),
        ({"grid": {"T": [1]}}, r"\[grid\] T=1 with measured=5 gives 5 rows; expected at least "
                               r"n_states=10"),
        ({"grid": {"noise": [-0.1]}}, r"\[grid\] noise entries must be finite numbers >= 0"),
        ({"grid": {"magnitude": [1e308]}}, r"^cfg.toml: \[grid\] magnitude entries must be at "
                                           r"most 1e\+280 \(beyond it the windows' data leave "
                                           r"the float range\); got 1e\+308$"),
        ({"grid": {"noise": [1e300]}}, r"\[grid\] noise entries must be at most 1e\+280"),
        ({"grid": {"T": [10**8]}}, r"\[grid\] T entries must be at most 10000 steps"),
        ({"grid": {"attack": ["ramp"]}}, r"\[grid\] attack entries must be one of"),
        ({"grid": {"decoder": ["l2"]}}, r"\[grid\] decoder entries must be one of"),
        ({"grid": {"system": ["nope.toml"]}}, r"\[grid\] system: model file .*nope.toml"),
        ({"grid": {"system": [3]}}, r"\[grid\] system entries must be 'random' or a model"),
        ({"system": {"n_states": 0}}, r"\[system\].n_states must be >= 1"),
        ({"system": {"lam_range": [0.9, 0.5]}}, r"\[system\].lam_range must be \[low, high\]"),
        ({"system": {"lam_range": ["a", 1.0]}}, r"\[system\].lam_range\[0\] must be a number"),
        ({"grid": {"pattern": ["bursts"]}}, r"\[grid\] pattern entries must be one of"),
        ({"grid": {"attack": ["fixed"], "pattern": ["burst"]}}, r"attack 'fixed' .* no 'burst'"),
        ({"decoders": {"l0-budget": {"gate": 1}}},
         r"\[decoders.l0-budget\] unknown option\(s\) \['gate'\]"),
        ({"system": {"order": 3}}, r"\[system\]: unknown key\(s\) \['order'\]"),
        ({"decoders": {"l2": {}}}, r"\[decoders.l2\] unknown decoder"),
        ({"decoders": {"l0": 3}}, r"\[decoders.l0\] must be a table"),
        ({"decoders": {"l0": {"gate": 3}}}, r"\[decoders.l0\] unknown option\(s\) \['gate'\]"),
    ],
)
def test_bad_configs_are_rejected_with_the_key_named(data, match):
    with pytest.raises(SweepConfigError, match=match):
        parse_sweep_config(data, source="cfg.toml")


def test_cli_sweep_prints_the_table_and_reports_bad_configs(tmp_path, capsys):
    cfg = _write(tmp_path, SMALL.replace('decoder = ["lad", "l0", "group", "gated-kf"]',
                                         'decoder = ["l0"]').replace("T = [8, 12]", "T = [8]"))
    assert main(["sweep", str(cfg), "--out", str(tmp_path / "o"), "--workers", "0"]) == 0
    out = capsys.readouterr().out
    assert "T=8" in out and "l0" in out and "3 cells (3 computed, 0 reused)" in out
    assert (tmp_path / "o" / "phase.png").exists()
    bad = _write(tmp_path, "[grid]\nqq = [1]\n", "bad.toml")
    assert main(["sweep", str(bad), "--out", str(tmp_path / "b")]) == 2
    assert "secest: error:" in (err := capsys.readouterr().err) and "['qq']" in err
    assert main(["sweep", str(cfg), "--out", str(tmp_path / "o"), "--workers", "-1"]) == 2
    assert "--workers must be >= 0; got -1" in capsys.readouterr().err


def test_make_executor_rejects_an_unknown_engine():
    with pytest.raises(InputError, match=r"engine must be 'process' or 'dask'; got 'mpi'"):
        make_executor(1, engine="mpi")


def test_progress_line_only_on_a_terminal():
    class Tty(io.StringIO):
        def isatty(self):
            return True

    tty, pipe = Tty(), io.StringIO()
    for stream in (tty, pipe):
        bar = Progress(stream)
        bar.bar(2, 4, "tasks, 1/3 cells", "sweep")
        bar.close()
    assert tty.getvalue().startswith("\rsweep [") and "2/4 tasks, 1/3 cells" in tty.getvalue()
    assert pipe.getvalue() == ""


def test_attack_windows_have_q_attacked_sensors_per_step_or_qT_in_bursts():
    rng = np.random.default_rng(0)
    system = random_system(rng, 3, 5)
    Phi = system.observability(6)
    for kind in ("random", "fixed", "stealthy"):
        X0, Y, mask = attack_windows(rng, system, 4, 6, 2, kind, 10.0, 0.0)
        assert (mask.sum(axis=2) == 2).all()
        clean = (X0 @ Phi.T).reshape(4, 6, 5)
        assert np.array_equal(np.abs(Y - clean) > 1e-9, mask)
    _, _, mask = attack_windows(rng, system, 4, 6, 2, "fixed", 10.0, 0.0)
    assert (mask == mask[:, :1]).all()  # the same sensors at every step
    _, _, mask = attack_windows(rng, system, 4, 6, 2, "none", 10.0, 0.0)
    assert not mask.any()
    for kind in ("random", "stealthy"):  # a budget of qT = 12 entries, at most 2q = 4 a step
        X0, Y, mask = attack_windows(rng, system, 4, 6, 2, kind, 10.0, 0.0, pattern="burst")
        assert (mask.sum(axis=(1, 2)) == 12).all() and mask.sum(axis=2).max() <= 4
        if kind == "random":
            assert set(mask.sum(axis=2).ravel()) == {0, 4}
        clean = (X0 @ Phi.T).reshape(4, 6, 5)
        assert np.array_equal(np.abs(Y - clean) > 1e-9, mask)
    _, Y, mask = attack_windows(rng, system, 4, 6, 2, "stealthy", 1.0, 0.0, pattern="burst")
    # the budget adversary's entries tell one consistent story of x0 + z
    for y, m in zip(Y, mask, strict=True):
        x_z = np.linalg.lstsq(Phi[m.ravel()], y.ravel()[m.ravel()], rcond=None)[0]
        np.testing.assert_allclose(Phi[m.ravel()] @ x_z, y.ravel()[m.ravel()], atol=1e-9)


def test_shipped_examples_parse():
    root = Path(__file__).resolve().parents[1] / "examples"
    for name in ("sweep_quick.toml", "sweep_large.toml", "sweep_stealthy.toml", "sweep_burst.toml"):
        cfg = load_sweep_config(root / name)
        assert cfg.cells()
    quick = load_sweep_config(root / "sweep_quick.toml")
    assert json.dumps(quick.to_dict())
    # the grid read is the file's: one cell per combination of its axes (4 q x 2 T x 6 decoders)
    with open(root / "sweep_quick.toml", "rb") as fh:
        grid = tomllib.load(fh)["grid"]
    assert len(quick.cells()) == int(np.prod([len(v) for v in grid.values()])) == 48
    assert {c["decoder"] for c in quick.cells()} == set(grid["decoder"])


def test_decoders_of_a_scenario_see_the_same_windows():
    """Paired comparison: a cell's windows do not depend on the decoder or on the grid order."""
    from secest.experiments.sweep.run import _plan

    base = {"sweep": {"windows": 4, "systems": 2, "batch": 1}, "system": {"n_states": 3},
            "grid": {"q": [1], "T": [6], "decoder": ["lad", "l0", "irl1"]}}
    cfg = parse_sweep_config(base)
    tasks = _plan(cfg, list(enumerate(cfg.cells())))
    keys = {}
    for t in tasks:
        keys.setdefault(t.cell, []).append((t.system_seed.spawn_key, t.window_seed.spawn_key))
    assert keys[0] == keys[1] == keys[2] and len(set(keys[0])) == 4
    alone = parse_sweep_config({**base, "grid": {**base["grid"], "decoder": ["irl1"]}})
    t_alone = _plan(alone, list(enumerate(alone.cells())))
    assert [(t.system_seed.spawn_key, t.window_seed.spawn_key) for t in t_alone] == keys[2]


def test_dask_engine_without_dask_names_the_extra(monkeypatch):
    import sys

    # a None entry in sys.modules makes `import distributed` raise ImportError
    monkeypatch.setitem(sys.modules, "distributed", None)
    with pytest.raises(
        InputError,
        match=r"the dask engine needs dask: pip "
        r"install 'secest\[dask\]'",
    ):
        make_executor(1, engine="dask")
    with pytest.raises(InputError, match=r"the dask engine needs dask"):
        make_executor(1, scheduler="tcp://127.0.0.1:1")


def test_phase_table_and_figures_have_one_per_value_of_the_other_axes(tmp_path):
    rows = [{"values": {"T": 46, "q": q, "decoder": "l0", "magnitude": m, "noise": 0.0},
             "rate": rate, "time_median_ms": 1.0}
            for m, rate in ((100.0, 1.0), (1.0, 0.25)) for q in (1, 2)]
    table = format_phase_table(rows)
    assert "magnitude=100.0, noise=0.0  (phase.png)" in table
    assert "magnitude=1.0, noise=0.0  (phase_2.png)" in table
    assert table.count("100.0%") == 2 and table.count("25.0%") == 2
    first = plot_phases(tmp_path, SimpleNamespace(name="two magnitudes"), rows)
    assert first == tmp_path / "phase.png"
    assert sorted(p.name for p in tmp_path.glob("phase*.png")) == ["phase.png", "phase_2.png"]


@pytest.mark.parametrize("kind", ["random", "stealthy"])
def test_an_attack_beyond_the_float_range_is_an_input_error_without_a_warning(kind):
    # the signal is O(1e30) here, so magnitude 1e280 overflows once scaled by it
    rng = np.random.default_rng(0)
    system = LTISystem(np.diag([0.5, 0.6]), 1e30 * np.ones((3, 2)) + np.eye(3, 2))
    with pytest.raises(InputError, match=r"^\[grid\] magnitude = 1e\+280 times the "
                                                r"window's signal scale \(.*\) exceeds the float"):
        attack_windows(rng, system, 2, 4, 1, kind, 1e280, 0.0)



def test_a_dask_cluster_starts_while_another_holds_the_dashboard_port():
    # two sweeps (or another program) on one machine: the scheduler's HTTP port 8787 taken
    # made LocalCluster fail ("Port 8787 is already in use"); it now takes a free port
    pytest.importorskip("distributed")
    import socket

    holder = socket.socket()
    try:
        holder.bind(("", 8787))
        holder.listen()
    except OSError:
        pass  # already held by someone else: the situation under test
    try:
        executor, close = make_executor(1, engine="dask")
        try:
            assert executor.submit(sum, [1, 2]).result() == 3
        finally:
            close()
    finally:
        holder.close()


@pytest.mark.parametrize("pattern", ["per-step", "burst"])
def test_stealthy_sweep_windows_build_phi_once(pattern, monkeypatch):
    # the attacks take the sweep's Φ (they built Φ again for every window; the attack on the
    # caller's Φ equals the one on its own: test_attacks)
    system = random_system(np.random.default_rng(0), 3, 5)
    calls = []
    build = LTISystem.observability

    def counted(self, T):
        calls.append(T)
        return build(self, T)

    monkeypatch.setattr(LTISystem, "observability", counted)
    _, _, mask = attack_windows(np.random.default_rng(1), system, 4, 6, 2, "stealthy", 1.0, 0.0,
                                pattern=pattern)
    assert calls == [6] and (mask.sum(axis=(1, 2)) == 12).all()
