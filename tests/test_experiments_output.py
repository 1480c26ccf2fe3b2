"""experiments.output.write_run: a scenario run on disk, staged so a failure leaves no half run."""

import json

import numpy as np
import pytest

from secest import InputError
from secest.experiments import output
from secest.experiments.result import ScenarioRun
from secest.scenarios import load_scenario


@pytest.fixture
def run():
    return ScenarioRun(load_scenario("mitm"), {"KF": {"position_rmse": 1.5}},
                       {"states": np.arange(6.0).reshape(3, 2)}, {"horizon": 3})


def _two_figures(run, out):
    paths = [out / "a.png", out / "b.png"]
    for path in paths:
        path.write_bytes(b"png")
    return paths


def test_a_run_is_written_whole(run, tmp_path, monkeypatch):
    monkeypatch.setattr(output, "figures", _two_figures)
    out = tmp_path / "new" / "run"
    paths = output.write_run(run, out)
    assert paths == [out / n for n in ("config.toml", "metrics.json", "trajectories.npz",
                                       "a.png", "b.png")]
    assert sorted(p.name for p in out.iterdir()) == sorted(p.name for p in paths)
    assert json.loads((out / "metrics.json").read_text())["metrics"] == run.metrics
    np.testing.assert_array_equal(np.load(out / "trajectories.npz")["states"], run.arrays["states"])
    assert [p.name for p in tmp_path.joinpath("new").iterdir()] == ["run"]  # no staging left


@pytest.mark.parametrize("existing", [False, True])
def test_a_run_that_fails_part_way_leaves_the_folder_as_it_was(run, tmp_path, monkeypatch,
                                                               existing):
    """A figure that cannot be drawn after the metrics were written: no config.toml,
    metrics.json or trajectories.npz of a half run (they used to be left behind)."""
    def broken(run, out):
        (out / "a.png").write_bytes(b"png")
        raise RuntimeError("no display")

    monkeypatch.setattr(output, "figures", broken)
    out = tmp_path / "run"
    if existing:
        out.mkdir()
        (out / "metrics.json").write_text("{\"old\": 1}\n")
    with pytest.raises(RuntimeError, match="no display"):
        output.write_run(run, out)
    if existing:
        assert [p.name for p in out.iterdir()] == ["metrics.json"]
        assert (out / "metrics.json").read_text() == "{\"old\": 1}\n"
    else:
        assert not out.exists()
    assert [p.name for p in tmp_path.iterdir()] == (["run"] if existing else [])


def test_an_out_that_is_a_file_is_refused(run, tmp_path):
    target = tmp_path / "file"
    target.write_text("x")
    with pytest.raises(InputError, match=f"^out {target}: exists and is not a folder; "
                       "expected a folder or a new path$"):
        output.write_run(run, target)
