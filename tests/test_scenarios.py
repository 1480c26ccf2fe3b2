"""Scenario files: the shipped ones load, every key is checked, errors name the key."""

import pytest

from secest import InputError
from secest.experiments.scenario import scenario_toml
from secest.io import ModelFileError
from secest.scenarios import list_scenarios, load_scenario, scenario_from_mapping, scenario_path


def test_shipped_scenarios_are_listed_and_load():
    assert list_scenarios() == ["gps_spoofing", "mitm"]
    mitm = load_scenario("mitm")
    assert mitm.kind == "mitm" and mitm.model.random_extra == 2 and mitm.attack.signal == "ramp"
    gps = load_scenario(scenario_path("gps_spoofing"))
    assert list(gps.model.measurement_sets) == ["3", "5", "8"]
    # the default KF+SE drops flagged sensors (the paper's subtract-all is the reference row)
    assert gps.estimator.model == "closed-loop" and gps.estimator.correction == "drop-flagged"
    assert mitm.estimator.method == "l0" and mitm.estimator.compare_methods == ("fast",)


def test_resolved_toml_loads_back_to_the_same_scenario(tmp_path):
    for name in list_scenarios():
        s = load_scenario(name)
        path = tmp_path / f"{name}.toml"
        path.write_text(scenario_toml(s))
        assert load_scenario(path) == s


BASE = {"name": "x", "kind": "mitm", "seed": 1, "duration": 1.0}


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        ({"kind": "wat"}, r"kind must be one of \['mitm', 'gps_spoofing'\]; got 'wat'"),
        ({"durration": 2}, r"unknown key\(s\) \['durration'\]"),
        ({"duration": -1.0}, "duration must be > 0 seconds; got -1.0"),
        ({"seed": 1.5}, "seed must be an integer; got 1.5"),
        ({"attack": {"slpoe": 1}}, r"\[attack\]: unknown key\(s\) \['slpoe'\]"),
        ({"attack": {"signal": "square"}},
         r"\[attack\].signal must be 'ramp' or 'sinusoid'; got 'square'"),
        ({"noise": {"measurement_std": -1}},
         r"\[noise\].measurement_std must be in \[0, 1e6\]; got -1.0"),
        ({"noise": {"measurement_std": "big"}},
         r"\[noise\].measurement_std must be a number; got 'big'"),
        ({"reference": {"start": [1, 2]}}, r"\[reference\].start must have 3 entries"),
        ({"model": {"measure": "p_x"}}, r"\[model\].measure must be an array; got 'p_x'"),
        ({"controller": {"design": "pid"}},
         r"\[controller\].design must be 'secure' or 'lqr'; got 'pid'"),
        ({"estimator": {"correction": "magic"}}, r"\[estimator\].correction must be"),
        ({"estimator": {"q": -3}}, r"\[estimator\].q must be >= -1"),
        ({"kind": "gps_spoofing"}, r"\[model\].measurement_sets is required"),
        ({"name": 3}, r"s.toml: name must be a string; got 3"),
        ({"model": {"measurement_sets": ["p_x"]}},
         r"\[model\].measurement_sets must be a table; got \['p_x'\]"),
        ({"attack": 3}, r"s.toml: \[attack\] must be a table; got 3"),
        ({"estimator": {"model": "magic"}},
         r"\[estimator\].model must be 'closed-loop' or 'open-loop'; got 'magic'"),
        ({"reference": {"path": "square"}},
         r"\[reference\].path must be 'hold' or 'circle'; got 'square'"),
        ({"estimator": {"correction": "none"}},
         r"\[estimator\].correction must be 'subtract-all', 'subtract-flagged' or "
         r"'drop-flagged'; got 'none'"),
        ({"estimator": {"horizon": -1}},
         r"\[estimator\].horizon must be >= 0 \(0: Theorem 1's\); got -1"),
        ({"model": {"vehicle": "plane"}},
         r"\[model\].vehicle must be 'quadrotor' \(the one model shipped\); got 'plane'"),
        ({"model": {"random_extra": -1}}, r"\[model\].random_extra must be >= 0; got -1"),
        ({"reference": {"start": [1e308, 0.0, 0.0]}},
         r"\[reference\].start must be within 1e6 m of the origin; got \[1e\+308, 0.0, 0.0\]"),
    ],
)
def test_bad_scenarios_name_the_key(changes, message):
    with pytest.raises(ModelFileError, match=message):
        scenario_from_mapping({**BASE, **changes}, source="s.toml")


def test_missing_top_level_key_and_unknown_name():
    with pytest.raises(ModelFileError, match="s.toml: missing key 'seed'"):
        scenario_from_mapping({"name": "x", "kind": "mitm", "duration": 1.0}, source="s.toml")
    with pytest.raises(ModelFileError, match="no such file"):
        load_scenario("nope")
    with pytest.raises(ModelFileError, match=r"no shipped scenario 'nope'; expected one of "
                                             r"\['gps_spoofing', 'mitm'\]"):
        scenario_path("nope")


def test_negative_seed_is_rejected_with_its_name(tmp_path, capsys):
    from secest.cli import main
    from secest.scenarios import load_scenario

    with pytest.raises(ModelFileError, match="seed must be >= 0; got -1"):
        scenario_from_mapping({**BASE, "seed": -1}, source="s.toml")
    with pytest.raises(InputError, match="seed must be >= 0; got -2"):
        load_scenario("mitm").replace(seed=-2)
    for argv in (["run", "mitm", "--out", str(tmp_path / "o"), "--seed", "-1"],
                 ["reproduce", "--quick", "--out", str(tmp_path / "o"), "--seed", "-1"]):
        assert main(argv) == 2
        err = capsys.readouterr().err
        assert err.strip() == "secest: error: --seed must be >= 0; got -1"


def test_a_duration_shorter_than_the_window_is_refused_before_any_decoding():
    from secest.experiments.scenario import run_scenario

    short = load_scenario("mitm").replace(duration=0.5)  # 20 steps at 40 Hz, T = 46
    with pytest.raises(InputError, match=(r"duration=0.5 s gives 20 steps, fewer than the window "
                                          r"T=46 of the secure design; expected a duration of at "
                                          r"least 1.15 s")):
        run_scenario(short)
