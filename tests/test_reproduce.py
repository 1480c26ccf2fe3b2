"""The paper's reproduction: files written, the schema, and the claims that hold on the shipped
seed.

The claims are measured by `secest reproduce`; README "Reproducing the paper" lists which of the
paper's claims hold with the shipped parameters and which do not. These tests pin the ones that do
hold (and the l1 failure that is shown rather than hidden), on the shipped seed, with thresholds
near the measured values; tests/golden/reproduce.json pins every figure to 3 significant figures.
"""

import json

import pytest

from secest.cli import main

FIGURES = ["supports.png", "attack_heatmaps.png", "mitm_trajectories.png", "gps_spoofing.png"]


@pytest.fixture(scope="module")
def full(reproduce_full):
    return reproduce_full  # one run per session (conftest.py), also read by test_golden.py


def test_quick_reproduce_writes_every_file_with_the_schema(tmp_path, capsys):
    assert main(["reproduce", "--out", str(tmp_path), "--quick"]) == 0
    for name in FIGURES + ["results.json", "results.md", "config/mitm.toml",
                           "config/gps_spoofing.toml"]:
        assert (tmp_path / name).is_file(), name
    with open(tmp_path / "supports.png", "rb") as fh:
        assert fh.read(8) == b"\x89PNG\r\n\x1a\n"
    results = json.loads((tmp_path / "results.json").read_text())
    assert set(results["mitm"]) >= {"KF", "KF (gated)", "SE", "SE (l0)", "KF+SE", "KF+SE (paper)"}
    # the seed's draw first, then the next pair; a summary row per estimator over them
    draws = list(results["mitm_draws"])
    assert len(draws) == 2 and draws[0] == ",".join(results["info"]["mitm"]["sensors"][3:])
    assert set(results["mitm_summary"]) == set(results["mitm"])
    for name, row in results["mitm_summary"].items():
        vals = [results["mitm_draws"][d]["metrics"][name]["position_rmse"] for d in draws]
        assert row["worst"] == max(vals) and row["median"] == pytest.approx(sum(vals) / 2)
    for row in results["mitm"].values():
        assert set(row) == {"position_rmse", "final_position_error", "attack_estimate_rmse",
                            "exact_window_fraction", "support_fraction", "decode_ms_median",
                            "unanswered_windows"}
    assert set(results["gps_spoofing"]) == {"3", "5", "8"}
    for block in results["gps_spoofing"].values():
        assert set(block) >= {"KF", "KF+SE", "KF+SE (paper)"}
        for row in block.values():
            assert set(row) == {"path_error", "max_deviation"}
    assert results["info"]["quick"] is True
    assert "| KF+SE |" in capsys.readouterr().out


def test_mitm_kf_is_pulled_away_by_the_ramp(full):
    # the filters know the flight has no process noise (Q = 0): the KF is a growing-memory fit
    # of the whole flight, pulled by the ramp tens of sensor noises off (measured 0.199 m RMS
    # at 1 cm noise); its error at the landing has decayed with the stable loop
    mitm = full[1]["mitm"]
    assert mitm["KF"]["position_rmse"] > 0.1
    assert mitm["KF+SE"]["position_rmse"] < mitm["KF"]["position_rmse"] / 20


def test_mitm_l1_decoder_fails_on_the_persistent_ramp_and_this_is_shown(full):
    # l1 is a heuristic at the bound: a ramp on the weakly coupled p_x sensor defeats it on this
    # vehicle. The paper's "SE is mostly right" does not hold here; the table shows it.
    assert full[1]["mitm"]["SE"]["exact_window_fraction"] < 0.05  # measured: 0
    assert full[1]["mitm"]["SE"]["position_rmse"] > 3.0  # measured: 4.24 m


def test_mitm_l0_finds_the_attacked_sensors_where_l1_does_not(full):
    mitm = full[1]["mitm"]
    assert mitm["SE (l0)"]["support_fraction"] > 0.95  # measured: 0.989
    assert mitm["SE"]["support_fraction"] < 0.02  # measured: 0
    assert mitm["SE (l0)"]["position_rmse"] < mitm["SE"]["position_rmse"] / 10  # 0.014 vs 4.24


def test_mitm_default_kfse_recovers_the_path_where_algorithm_1_does_not(full):
    mitm = full[1]["mitm"]
    ours, paper = mitm["KF+SE"], mitm["KF+SE (paper)"]
    # issue 9's floor (0.1 m at <= 1 ms a window); measured 2.3 mm, 0.15 ms on the seed's draw
    assert ours["position_rmse"] < 0.005 and ours["final_position_error"] < 0.01
    assert ours["decode_ms_median"] < 1.0 and ours["unanswered_windows"] == 0
    # at least as good as the SE alone (l0, 1.4 cm) and much better than the gated KF (0.28 m)
    assert ours["position_rmse"] < mitm["SE (l0)"]["position_rmse"]
    assert ours["position_rmse"] < mitm["KF (gated)"]["position_rmse"] / 10
    # Algorithm 1 as written (subtract l1's ê from the prior on) stays decimetres off (0.13 m)
    assert paper["position_rmse"] > 0.1 and ours["position_rmse"] < paper["position_rmse"] / 20


def test_gps_kf_deviates_and_kfse_does_better_with_3_and_5_measurements(full):
    gps = full[1]["gps_spoofing"]  # the paper's closed-loop estimator model
    for label in ("3", "5"):
        assert gps[label]["KF"]["path_error"] > 100.0  # measured 347, 249 m
        assert gps[label]["KF+SE (paper)"]["path_error"] < gps[label]["KF"]["path_error"]
        assert gps[label]["KF+SE"]["path_error"] < gps[label]["KF"]["path_error"] / 3


def test_full_run_writes_the_figures(full):
    out, results = full
    for name in FIGURES + ["gps_spoofing_open_loop.png"]:
        assert (out / name).stat().st_size > 10_000, name
    assert results["info"]["mitm"]["horizon"] == 46 and results["info"]["mitm"]["q"] == 2


def test_run_lists_and_runs_one_scenario(tmp_path, capsys):
    assert main(["run", "--list"]) == 0
    assert "mitm" in capsys.readouterr().out
    cfg = tmp_path / "short.toml"
    from secest.experiments.scenario import scenario_toml
    from secest.scenarios import load_scenario

    cfg.write_text(scenario_toml(load_scenario("mitm").replace(duration=2.0)))
    assert main(["run", str(cfg), "--out", str(tmp_path / "o"), "--seed", "3"]) == 0
    for name in ("config.toml", "metrics.json", "trajectories.npz", "supports.png"):
        assert (tmp_path / "o" / name).is_file()
    assert "seed = 3" in (tmp_path / "o" / "config.toml").read_text()


def test_run_bad_input_is_one_line(tmp_path, capsys):
    assert main(["run", "mitm"]) == 2
    assert capsys.readouterr().err.count("\n") == 1
    bad = tmp_path / "bad.toml"
    bad.write_text(
        'name = "x"\nkind = "mitm"\nseed = 1\nduration = 1.0\n[attack]\ntarget = "p_q"\n'
    )
    assert main(["run", str(bad), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "[attack].target names 'p_q'" in err


def test_mitm_draws_are_every_pair_once_with_the_seed_draw_first():
    from secest.experiments.reproduce import mitm_draws
    from secest.experiments.scenario import extra_states
    from secest.scenarios import load_scenario

    s = load_scenario("mitm")
    draws = mitm_draws(s)
    assert len(draws) == 21 == len(set(draws))  # C(7, 2) pairs of the unmeasured states
    assert draws[0] == extra_states(s) == ("theta_y", "v_z")
    assert all(len(d) == 2 and "p_x" not in d for d in draws)


def test_mitm_default_kfse_keeps_the_floor_on_the_worst_draw():
    # issue 9: <= 0.2 m on the worst of the 21 draws, and the goal of 5 cm; the worst for
    # KF+SE, SE (l0) and KF (gated) is v_y,v_z (docs/results.md). Measured: KF+SE 0.0402 m,
    # SE (l0) 0.492 m, KF (gated) 6.52 m
    from secest.experiments.scenario import run_mitm
    from secest.scenarios import load_scenario

    m = run_mitm(load_scenario("mitm"), extra=("v_y", "v_z"), lqr_loop=False).metrics
    ours = m["KF+SE"]["position_rmse"]
    assert ours < 0.05
    assert ours < m["SE (l0)"]["position_rmse"] / 2 and ours < m["KF (gated)"]["position_rmse"] / 10


def test_an_interrupted_reproduce_leaves_out_as_it_was(tmp_path, monkeypatch):
    # the runs replaced by a stand-in (the real ones take minutes): what is tested is the writing
    import numpy as np

    import secest.experiments.reproduce as rep

    class Run:
        arrays = {"x": np.zeros(3)}
        metrics = {"SE": dict.fromkeys(rep.DRAW_KEYS, 1.0)}
        info = {"sensors": ["a", "b"]}

    monkeypatch.setattr(rep, "run_mitm", lambda *args, **kwargs: Run())
    monkeypatch.setattr(rep, "run_gps", lambda *args, **kwargs: Run())
    monkeypatch.setattr(rep, "format_results", lambda results: "table\n")

    def interrupted(run, out):
        raise KeyboardInterrupt  # after the configs and the arrays were written

    out = tmp_path / "out"
    out.mkdir()
    (out / "results.json").write_text("old\n")
    monkeypatch.setattr(rep, "figures", interrupted)
    with pytest.raises(KeyboardInterrupt):
        rep.reproduce(out, draws=1, workers=0)
    assert [p.name for p in out.iterdir()] == ["results.json"]
    assert (out / "results.json").read_text() == "old\n"
    assert [p.name for p in tmp_path.iterdir()] == ["out"]  # no staging folder left
    monkeypatch.setattr(rep, "figures", lambda run, out: [])
    results = rep.reproduce(out, draws=1, workers=0)
    assert json.loads((out / "results.json").read_text())["mitm"] == results["mitm"]
    assert sorted(p.name for p in out.iterdir()) == [
        "config", "gps_spoofing_open_loop_trajectories.npz", "gps_spoofing_trajectories.npz",
        "mitm_trajectories.npz", "results.json", "results.md"]
