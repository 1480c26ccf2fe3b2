"""The benchmark runs and its fast rows are exact (timing itself is never tested)."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def test_bench_quick_run_writes_a_table_with_every_fast_answer_optimal(tmp_path):
    out = tmp_path / "bench.json"
    proc = subprocess.run(
        [sys.executable, "-m", "bench", "--quick", "--windows", "20", "--systems", "2",
         "--out", str(out)],
        cwd=ROOT, capture_output=True, text=True, timeout=600,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "streaming update" in proc.stdout and "machine calibration" in proc.stdout
    doc = json.loads(out.read_text())
    assert [c["T"] for c in doc["cases"]][:3] == [16, 46, 100]
    for case in doc["cases"]:
        rows = {r["method"]: r for r in case["rows"]}
        assert rows["qr-lp (paper, scipy HiGHS)"]["ratio_to_qr_lp"] == 1.0
        fast_rows = [r for name, r in rows.items() if "fast" in name or "batched" in name
                     or "streaming" in name]
        assert len(fast_rows) >= 4
        assert all(r["certified_optimal"] == 1.0 for r in fast_rows), case["case"]
        # the reference is the smallest certified objective of lad and fast: lad agreeing on
        # (nearly) every window checks that fast's objective is not below the true optimum
        assert rows["lad (LAD dual, scipy HiGHS)"]["certified_optimal"] >= 0.9, case["case"]
    # timings are reported, never asserted (they depend on the machine): only that they are
    assert isinstance(doc["calibration"]["numpy_solve_10x10_us"], float)
    # l0 streams: every window explained (noise-free random systems; the quadrotor within tol)
    assert doc["l0_streaming"] and all(r["success"] == 1.0 for r in doc["l0_streaming"])
    assert "l0 stream" in proc.stdout
    prof = doc["streaming_profile"]
    if "note" not in prof:  # numba present: the profile pools every stream
        assert 0 < prof["share_predicted"] + prof["share_simplex"] <= 1.0
        assert isinstance(prof["certificate_in_kernel_mean_us"], float)


def test_profile_simplex_splits_the_kernel_time():
    pytest.importorskip("numba")
    code = ("import json; from bench.profile_simplex import main; "
            "print(json.dumps(main(systems=1, steps=60, starts=True)))")
    proc = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True,
                          timeout=600)
    assert proc.returncode == 0, proc.stderr[-2000:]
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    assert 0 < out["simplex_windows"] <= out["windows"] == 60
    assert out["kernel_median_us"] > 0 and out["dual_simplex_median_us"] > 0  # no timing order
    assert out["pivots_median"] >= 1
    # each window once, in sequence: the same split (no timing order asserted)
    assert out["cold_kernel_median_us"] > 0 and out["cold_dual_simplex_median_us"] > 0
    assert out["cold_start_basis_median_us"] > 0 and out["cold_per_pivot_us"] > 0
    # --starts: every simplex window is retried from IRLS, the others where the kernel had them
    assert 0 < out["start_irls_windows"] <= out["simplex_windows"]
    # the fixed seed has simplex windows after a simplex window (the propagated vertex) and after
    # an exact fit (the prediction): a start path that never runs fails here
    assert 0 < out["start_vertex_windows"] <= out["simplex_windows"]
    assert 0 < out["start_prediction_windows"] <= out["simplex_windows"]
    assert out["start_irls_pivots_mean"] >= 1
    # the witness's trade-offs: both verdicts occur on the fixed seed, some witnesses at the
    # first step and some later, and some windows need the witness again after the simplex
    assert out["witness_found"] > 0 and out["witness_farkas"] > 0
    assert 0 < out["found_after_step_1_or_more"] < out["witness_found"]
    assert out["found_after_step_1_or_more"] >= out["found_after_step_8_or_more"]
    assert 0 < out["after_simplex_simplex"] + out["after_simplex_predicted"] <= out[
        "simplex_windows"]


def test_profile_simplex_against_a_checkout_compares_the_kernels_window_by_window():
    """``--against``: the harness runs two checkouts' kernels on the same windows (here this
    checkout against itself, so it tests the harness, not the kernel: the same path, pivots and
    zeros on every window), and the stream has windows of each kind it reports."""
    pytest.importorskip("numba")
    code = ("import json; from bench.profile_simplex import against; "
            f"print(json.dumps(against({str(ROOT / 'src')!r}, rounds=1)))")
    proc = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True,
                          timeout=600)
    assert proc.returncode == 0, proc.stderr[-2000:]
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    assert out["same_code_pivots_zeros"] == out["windows"] == out["all_windows"] == 1000
    assert out["simplex_windows"] > 0 and out["predicted_windows"] > 0
    assert 0 < out["alt_snapped_windows"] < out["windows"]
    assert out["alt_snapped_this_median_us"] > 0 and out["alt_snapped_other_median_us"] > 0


def test_bench_streaming_reports_the_tail_and_its_make_up():
    pytest.importorskip("numba")
    proc = subprocess.run(
        [sys.executable, "-m", "bench.bench_streaming", "--repeats", "1", "--only", "quadrotor"],
        cwd=ROOT, capture_output=True, text=True, timeout=600,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    out = proc.stdout
    assert "p99/p50" in out and "above p99" in out and "fast-predict" in out
    # every window the stream decoded is in one of the path lines (no window lost)
    counts = [int(line.split()[1]) for line in out.splitlines() if " windows (" in line]
    assert sum(counts) == 1000


def test_bench_mitm_decodes_counts_one_decode_per_window_and_method_when_shared():
    pytest.importorskip("numba")  # the compiled streaming step is among the counted decodes
    proc = subprocess.run(
        [sys.executable, "-m", "bench.bench_mitm_decodes", "--repeats", "1", "--duration", "2"],
        cwd=ROOT, capture_output=True, text=True, timeout=600,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    out = json.loads(proc.stdout)
    # fast on the flown loop and on the LQR loop beside it; l0 on the flown loop
    assert out["decodes_per_window"]["shared"] == {"fast": 2.0, "l0": 1.0}
    # before the sharing: SE, KF+SE (paper) and KF+SE (fast) each decoded with fast, SE (l0)
    # and KF+SE with l0
    assert out["decodes_per_window"]["own"] == {"fast": 4.0, "l0": 2.0}
    assert out["kfse_position_rmse"]["shared"] == out["kfse_position_rmse"]["own"]


def test_bench_threads_runs_every_row_with_every_answer_at_the_optimum():
    pytest.importorskip("numba")
    proc = subprocess.run([sys.executable, "-m", "bench.bench_threads", "--rounds", "1"],
                          cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-2000:]
    lines = proc.stdout.splitlines()
    rows = [ln for ln in lines if ln.startswith(("1 thread", "threads=2", "two decoders",
                                                  "the same, after"))]
    assert len(rows) == 5  # (threads=2 twice: the decoder's schedule and static halves)
    assert all(ln.rstrip().endswith("100.0%") for ln in rows), rows
    procs = next(ln for ln in lines if ln.startswith("two processes at once"))
    assert len(procs.split()[-1].split("/")) == 2  # each worker's µs per window


def test_pivot_rules_gain_kernel_with_one_candidate_is_the_decoders_simplex():
    """bench._pivot_gain repeats the decoder's dual simplex with one rule changed; with one
    candidate row its rule is the decoder's (dual steepest edge), so it must take the decoder's
    pivots on every window, or its gain-k figures compare two implementations, not two rules."""
    pytest.importorskip("numba")
    import numpy as np
    from bench._pivot_gain import gain_simplex, run_kernel
    from bench.pivot_rules import capture

    windows = capture(1, 60)
    assert len(windows) >= 20
    for Phi, r, pert, basis in windows:
        PhiT = np.ascontiguousarray(Phi.T)
        want = run_kernel(Phi, PhiT, r, pert, basis, 0)
        assert want > 0
        assert gain_simplex(Phi, PhiT, r, pert, basis, 1) == want
