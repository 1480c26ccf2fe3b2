"""The figures the docs quote, against the golden results pinned in tests/golden/.

A failure lists every figure that moved. If the change was meant to move them, regenerate with
``make golden`` (``python -m tests.golden --write``) in the same commit and say why; otherwise
the change broke a result. See docs/testing.md.

- ``reproduce.json`` is compared with the session's one full ``reproduce`` run (shared with
  test_reproduce.py, so pinning it costs no extra run).
- ``sweep_quick.json`` is compared in full by ``python -m tests.golden --check``; here on the
  cells of the cheap decoders: a sweep's windows depend on the scenario (every axis but the
  decoder), not on which decoders run beside it, so a run with fewer decoders sees the same
  windows and must give the same rates.
"""

import tomllib

import pytest

from .golden import (
    SWEEP_QUICK,
    compare,
    design_table_figures,
    load,
    machine_note,
    pin,
    reproduce_figures,
    round_sig,
    run_sweep,
)

#: decoders of the quick sweep re-run in the suite (the others cost seconds per cell)
CHEAP_DECODERS = ["lad", "gated-kf"]
HINT = "\nIf meant, regenerate: make golden (python -m tests.golden --write); see docs/testing.md"


def test_reproduce_results_match_the_golden_results(reproduce_full):
    _, results = reproduce_full
    diffs = compare(reproduce_figures(results), load("reproduce"))
    assert not diffs, "\n".join(diffs) + HINT + machine_note()


def test_design_table_matches_the_golden_results():
    """The 3/5/8-sensor rows of docs/uav.md's design table (three designs, a few seconds)."""
    diffs = compare(design_table_figures(), load("design_table"))
    assert not diffs, "\n".join(diffs) + HINT + machine_note()


def test_golden_results_hold_every_row_of_the_design_table():
    """Every column of the table is pinned somewhere: the default design per set, the MITM
    set's design, and the margin designs of the GPS runs (the "σ_min (margin design)" column)."""
    table = load("design_table")
    assert sorted(table) == ["3", "5", "8"]
    rep = load("reproduce")["info"]
    rows = [table[k] for k in table] + [rep["mitm"]["design"]]
    rows += [rep["gps_spoofing"]["sets"][k]["design"] for k in ("3", "5", "8")]
    for d in rows:
        assert d["success"] is True
        for key in ("margin", "sigma_min", "cost_ratio", "gain_norm", "gain_ratio"):
            assert isinstance(d["secure"][key], float), key
        assert isinstance(d["secure"]["horizon"], int) and d["lqr"]["margin"] >= 0.0


def test_quick_sweep_rates_of_the_cheap_decoders_match_the_golden_results(tmp_path):
    with open(SWEEP_QUICK, "rb") as fh:
        cfg = tomllib.load(fh)
    assert set(CHEAP_DECODERS) < set(cfg["grid"]["decoder"])
    cfg["grid"]["decoder"] = CHEAP_DECODERS
    path = tmp_path / "quick_cheap.toml"
    path.write_text(_toml(cfg))
    got = run_sweep(path, tmp_path / "o", workers=0)
    golden = load("sweep_quick")
    wanted = {c: v for c, v in golden.items() if any(c.endswith(f"-{d}") for d in CHEAP_DECODERS)}
    assert set(got) == set(wanted) and len(got) == 8 * len(CHEAP_DECODERS)
    diffs = compare(got, wanted)
    assert not diffs, "\n".join(diffs) + HINT


def _toml(cfg: dict) -> str:
    """The sweep config back as TOML (tables of scalars and lists only)."""
    def value(v):
        if isinstance(v, str):
            return f'"{v}"'
        if isinstance(v, list):
            return "[" + ", ".join(value(x) for x in v) + "]"
        return repr(v)

    lines = []
    for table, body in cfg.items():
        lines.append(f"[{table}]")
        lines += [f"{k} = {value(v)}" for k, v in body.items() if not isinstance(v, dict)]
        for sub, inner in body.items():
            if isinstance(inner, dict):
                lines.append(f'[{table}."{sub}"]')
                lines += [f"{k} = {value(v)}" for k, v in inner.items()]
    return "\n".join(lines) + "\n"


# -- the comparison itself can fail ------------------------------------------------------------
@pytest.mark.parametrize(("actual", "ok"), [
    (1.2345, True), (1.2251, True), (1.2349, True),   # agree with 1.23 to 3 figures
    (1.2351, False), (1.2249, False), (1.3, False), (-1.23, False),
])
def test_a_float_matches_to_three_significant_figures(actual, ok):
    assert (compare({"x": actual}, {"x": 1.23}) == []) is ok


def test_small_figures_are_compared_on_their_own_scale():
    assert compare({"x": 6.554e-4}, {"x": 6.55e-4}) == []
    assert compare({"x": 6.56e-4}, {"x": 6.55e-4}) != []
    assert compare({"x": 3e-17}, {"x": 0.0}) == []  # numerical zero
    assert compare({"x": 1e-6}, {"x": 0.0}) != []


def test_structure_ints_and_strings_must_be_equal():
    pinned = {"rows": {"KF": {"n": 46, "name": "p_x", "f": None}}, "l": [1.0, 2.0]}
    assert compare({"rows": {"KF": {"n": 46, "name": "p_x", "f": None}}, "l": [1.0, 2.0]},
                   pinned) == []
    assert compare({"rows": {"KF": {"n": 45, "name": "p_x", "f": None}}, "l": [1.0, 2.0]},
                   pinned) == ["/rows/KF/n: 45, pinned 46"]
    assert compare({"rows": {}, "l": [1.0, 2.0]}, pinned)[0].startswith("/rows/KF: missing")
    assert "not pinned" in compare({**pinned, "new": 1}, pinned)[0]
    assert compare({"rows": pinned["rows"], "l": [1.0]}, pinned) == ["/l: length 1, pinned 2"]
    assert compare({"x": 1}, {"x": True}) != []  # a bool is not an int here


def test_pinning_rounds_to_three_figures_and_round_trips():
    figures = {"a": 2185.3, "b": [0.0006549, 12.449], "c": 7, "d": "lad", "e": 1e-17}
    pinned = pin(figures)
    assert pinned == {"a": 2190.0, "b": [0.000655, 12.4], "c": 7, "d": "lad", "e": 0.0}
    assert compare(figures, pinned) == []
    assert round_sig(0.18774273) == 0.188 and round_sig(-46.49) == -46.5
