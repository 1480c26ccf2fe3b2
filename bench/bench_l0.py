"""``python -m bench.bench_l0``: streaming ``method="l0"`` per window — p50 / p95 / p99 / max.

Two cases, issue 12's: the quadrotor with the secure gain (5 sensors, q = its max_correctable,
1 cm measurement noise on every sensor, ``tol = 4 cm``) and the random systems of ``make bench``
(n = 10, p = 5, q = 2, noise-free, T = 46, pooled over systems). Each stream answers ``T + 2``
windows before its timing (the level trees are built once per window shape, on the first call:
that is a warm-up, not a per-window cost). Wall time and thread CPU time per update, side by
side: on a loaded machine the wall-time tail holds the waits for a core, the CPU tail the
decoder's own work. The paths say which windows Theorem 1's shortcut answered (``l0-guess``)
and which searched a level's tree (``l0-level{q}``). The machine's load average is printed.

With numba installed each case runs three streams on the same measurements, interleaved window
by window (the order alternating): ``engine="numba"`` (the default: a stream's update is one
compiled call where the warm start answers, the search's verification compiled too),
``engine="numba"`` through the front end (that step off: every window through
``SecureDecoder.solve``) and ``engine="numpy"`` (the reference, the code before any of it was
compiled). The other rows' ``× numba`` is the ratio of their median to numba's, and ``paired``
the median of the per-window ratios: measured side by side in one run, so a loaded machine
slows all alike. ``same answers`` counts the windows where both give the same status, path and
flags and ``x0`` within 1e-8 (relative).

``--profile`` prints instead where one quadrotor window's update goes, per stream: thread CPU
time medians of its parts called in turn on the same window (interleaved, the clock's own cost
in the "empty" row; the compiled step's state restored, untimed, before each call), and the
level trees' sizes.

    .venv/bin/python -m bench.bench_l0 [--windows 1000] [--systems 5] [--profile]
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

import secest

from .__main__ import (
    _CPU,
    _paths,
    _timed,
    _used,
    attacked_stream,
    quadrotor_case,
    random_system,
)

NOISE = 0.01  # 1 cm (and 0.01 rad)


#: the streams timed side by side: numba with its compiled step (the default), numba through
#: the front end (the step off: every window through ``SecureDecoder.solve``), numpy
FRONT = "numba, front end"


def _engines() -> tuple[str, ...]:
    """The streams to time: numba (the default), numba through the front end and numpy side
    by side, or numpy alone."""
    from secest.decoders.l0 import _load_kernels

    return ("numba", FRONT, "numpy") if _load_kernels() is not None else ("numpy",)


def _decoder(system, T, engine, **options):
    s = secest.StreamingDecoder(system, T, method="l0",
                                engine="numba" if engine == FRONT else engine, **options)
    if engine == FRONT:
        s._step = None  # every window through the front end
    return s


def stream_l0(system, T, Ys, engines=("numpy",), **options):
    """Per engine: µs per ``StreamingDecoder(method="l0").update`` (wall, CPU) and the results,
    the engines' streams fed the same rows, interleaved window by window."""
    streams = [_decoder(system, T, e, **options) for e in engines]
    for s in streams:
        for y in Ys[: T + 2]:
            s.update(y)
        s.reset()
        for y in Ys[: T - 1]:
            s.update(y)
    rows = Ys[T - 1 :]
    out = {e: ([], [], []) for e in engines}  # wall, cpu, results
    for i, y in enumerate(rows):
        order = range(len(streams)) if i % 2 == 0 else range(len(streams) - 1, -1, -1)
        for j in order:
            res, wall = _timed(_used(streams[j]), [y])
            w, c, r = out[engines[j]]
            w.append(wall[0])
            c.append(_CPU[0][0])
            r.append(res[0])
    return {e: (np.array(w), np.array(c), r) for e, (w, c, r) in out.items()}


def _same(a, b) -> bool:
    """Both answers alike: status, path, flags, and x0 within 1e-8 (relative)."""
    scale = max(float(np.abs(b.x0).max(initial=0.0)), 1.0) if np.isfinite(b.x0).all() else 1.0
    return (a.status == b.status and a.path == b.path
            and bool(np.array_equal(a.attacked, b.attacked))
            and bool(np.allclose(a.x0, b.x0, rtol=0, atol=1e-8 * scale, equal_nan=True)))


def _rows(name, timed, x_err=None) -> list[dict]:
    """One row per engine; the others carry the ratios to numba's, and the agreement."""
    rows = []
    for engine, (wall, cpu, res) in timed.items():
        row = _summary(f"{name}, {engine}", wall, cpu, res, x_err(res) if x_err else None)
        row["engine"] = engine
        if engine != "numba" and "numba" in timed:
            wall_nb, _, res_nb = timed["numba"]
            row["ratio_to_numba"] = float(np.median(wall) / np.median(wall_nb))
            row["paired_ratio"] = float(np.median(wall / wall_nb))
            row["same_answers"] = int(sum(_same(a, b) for a, b in zip(res_nb, res, strict=True)))
        rows.append(row)
    return rows


def _summary(name, wall, cpu, res, x_err):
    pct = lambda t, q: float(np.percentile(t, q))  # noqa: E731
    return {"case": name, "windows": len(res),
            "wall_ms": {k: pct(wall, q) / 1e3 for k, q in (("p50", 50), ("p95", 95), ("p99", 99),
                                                           ("max", 100))},
            "cpu_ms": {k: pct(cpu, q) / 1e3 for k, q in (("p50", 50), ("p99", 99), ("max", 100))},
            "success": float(np.mean([r.success for r in res])),
            "max_x0_error": x_err, "paths": _paths([r.path for r in res])}


def format_row(row) -> str:
    w, c = row["wall_ms"], row["cpu_ms"]
    paths = ", ".join(f"{k} {v}" for k, v in sorted(row["paths"].items()))
    err = "" if row["max_x0_error"] is None else f", max |x̂0 − x0| {row['max_x0_error']:.2g}"
    vs = ""
    if "ratio_to_numba" in row:
        vs = (f"  | × numba {row['ratio_to_numba']:.2f} (paired {row['paired_ratio']:.2f}), "
              f"same answers {row['same_answers']}/{row['windows']}")
    return (f"{row['case']:56s} p50 {w['p50']:6.3f} ms  p95 {w['p95']:6.3f}  p99 {w['p99']:6.3f}"
            f"  max {w['max']:7.3f}  | CPU p50 {c['p50']:6.3f} p99 {c['p99']:6.3f} max "
            f"{c['max']:7.3f}  | success {100 * row['success']:.1f}%{err}  | {paths}{vs}")


def measure(rng, windows=1000, systems=5) -> list[dict]:
    """The two cases' rows (times in ms), one per engine: the quadrotor with 1 cm noise, the
    random systems."""
    rows = []
    engines = _engines()
    case = _quad_stream(rng, windows)
    if case is not None:
        name, system, T, q, X, Yn = case
        timed = stream_l0(system, T, Yn, engines, q=q, tol=4 * NOISE)

        def err(res):  # window i starts at x(i)
            return max(float(np.abs(r.x0 - X[i]).max()) for i, r in enumerate(res))

        rows += _rows(f"l0 stream, {name.split(',')[0]}, q={q}, 1 cm", timed, err)
    pooled = {e: ([], [], []) for e in engines}
    for _ in range(systems):
        sysr = random_system(rng)
        Ys = attacked_stream(rng, sysr, windows // systems + 46 - 1, 2)
        for e, (w, c, r) in stream_l0(sysr, 46, Ys, engines, q=2).items():
            pooled[e][0].append(w)
            pooled[e][1].append(c)
            pooled[e][2].extend(r)
    rows += _rows("l0 stream, random n=10 p=5 q=2 T=46",
                  {e: (np.concatenate(w), np.concatenate(c), r) for e, (w, c, r) in pooled.items()})
    return rows


def _quad_stream(rng, windows):
    """The quadrotor case's system, horizon, q and attacked noisy rows (as :func:`measure`)."""
    quad = quadrotor_case()
    if quad is None:
        return None
    name, system, T, _ = quad
    q = secest.analyze(system).max_correctable or 1
    steps = windows + T - 1
    X = np.empty((steps, system.n_states))
    Y = np.empty((steps, system.n_sensors))
    x = rng.normal(size=system.n_states)
    for k in range(steps):
        X[k], Y[k] = x, system.C @ x
        x = system.A @ x
    E = np.zeros_like(Y)  # q sensors attacked per step, drawn anew, ~100× the signal
    for k in range(steps):
        idx = rng.choice(system.n_sensors, size=q, replace=False)
        E[k, idx] = rng.normal(size=q) * 1e2 * (1 + np.abs(Y[k]).max())
    return name, system, T, q, X, Y + E + rng.normal(0.0, NOISE, size=Y.shape)


def _timed_parts(parts, repeats, before=None) -> dict:
    """Thread CPU ns of each part, called in turn ``repeats`` times (the order alternating),
    ``before`` (untimed) ahead of each call."""
    tt = time.thread_time_ns
    times = {k: [] for k in parts}
    names = list(parts)
    for i in range(repeats):
        for k in names if i % 2 else names[::-1]:
            if before is not None:
                before()
            f = parts[k]
            t0 = tt()
            f()
            times[k].append(tt() - t0)
    return times


def _next_updates(s, rows) -> list:
    tt = time.thread_time_ns
    upd = []
    for y in rows:
        t0 = tt()
        s.update(y)
        upd.append(tt() - t0)
    return upd


def _print_parts(title, times, upd) -> None:
    print(title)
    for k, t in times.items():
        print(f"  {k:52s} {np.median(t) / 1e3:7.1f}")
    print(f"  {'StreamingDecoder.update (' + str(len(upd)) + ' next windows)':52s} "
          f"{np.median(upd) / 1e3:7.1f}")


def state_buffers(step) -> tuple:
    """A compiled step's two packed state buffers (float, int): the bases of its ``state``
    views (the ring buffer and the warm state), whatever else the step keeps."""
    return step.state[0].base, step.state[1].base


def call_buffers(step, n: int, m: int) -> tuple:
    """The output arguments of a compiled step's call (``step._run(*step._args, y, *these)``):
    its one answer buffer where the step has one (``_size``: answer_layout's length), else the
    older interface's ``out`` (x0, x_end, the attack) and ``attacked`` (so that ``ab_step``
    times either checkout)."""
    size = getattr(step, "_size", None)
    if size is not None:
        return (np.empty(size),)
    return np.empty(2 * n + m), np.empty(m, dtype=np.bool_)


def _profile_step(s, name, rows, repeats) -> None:
    """The compiled step's parts of one window's update (the stream's state restored, untimed,
    before each call, so that every call decodes the same window)."""
    step = s._step
    bf, bi = state_buffers(step)
    sf, si = bf.copy(), bi.copy()

    def restore():
        bf[:] = sf
        bi[:] = si

    y = rows[0]
    m = s.window_rows.size
    bufs = call_buffers(step, s.system.n_states, m)
    o = step(y)
    restore()
    parts = {
        "empty (the clock)": lambda: None,
        "_numba_l0_step.stream_guess (the compiled call)": lambda: step._run(*step._args, y, *bufs),
        "L0Step (the call, its message and StepAnswer)": lambda: step(y),
        "SecureDecoder.result (the packed DecodeResult)": lambda: s.decoder.result(o, s._flat,
                                                                                   None),
        "its first field read (fills the result)": lambda: s.decoder.result(o, s._flat,
                                                                            None).x0,
        "StreamingDecoder.update (step + result)": lambda: s.update(y),
    }
    times = _timed_parts(parts, repeats, restore)
    restore()
    upd = _next_updates(s, rows)
    _print_parts(f"{name}, engine=numba (its compiled step): CPU µs, medians of {repeats} calls "
                 f"on one window (path {s.decoder.result(o, s._flat, None).path})", times, upd)


def _profile_engine(engine, name, system, T, q, Yn, repeats):
    """Print one engine's parts of a quadrotor window's update; returns its method."""
    s = _decoder(system, T, engine, q=q, tol=4 * NOISE)
    if s._step is not None:
        for y in Yn[: T + 49]:
            s.update(y)
        _profile_step(s, name, Yn[T + 49 :], repeats)
        return s.decoder.full
    for y in Yn[: T + 50]:
        s.update(y)
    dec, m = s.decoder, s.decoder.full
    r = s.window_rows.reshape(-1).copy()
    g = s._guess(None, True)
    tol = m._tol(r)
    seed = m._refit(g.x0, r, tol, (1.0,))
    sol = m.solve_guess(r, g.x0)
    parts = {"empty (the clock)": lambda: None}
    if engine == FRONT:
        parts["L0._refit_guess (one compiled call: refit, polish)"] = (
            lambda: m._refit_guess(g.x0, r, tol))
    else:
        parts["L0._refit (numpy: lstsq)"] = lambda: m._refit(g.x0, r, tol, (1.0,))
        parts["L0._polish (numpy: QR, leverages)"] = lambda: m._polish(seed, r, tol)
    parts.update({
        "L0.solve_guess (the method)": lambda: m.solve_guess(r, g.x0),
        "SecureDecoder.solve (front end + method)": lambda: dec.solve(m, r, g),
        "SecureDecoder.result (the DecodeResult)": lambda: dec.result(sol, r, None),
        "StreamingDecoder._guess (propagation)": lambda: s._guess(None, True),
    })
    times = _timed_parts(parts, repeats)
    upd = _next_updates(s, Yn[T + 50 :])
    _print_parts(f"{name}, engine={engine}: CPU µs, medians of {repeats} calls on one window "
                 f"({int(seed.clean.sum())} of {r.size} rows clean)", times, upd)
    return m


def profile(rng, repeats=2000) -> None:
    """Print where a quadrotor window's update goes, per engine (module notes)."""
    case = _quad_stream(rng, 250)
    if case is None:
        print("profile: secest.models.quadrotor not available")
        return
    name, system, T, q, _, Yn = case
    methods = {}
    for engine in _engines():
        methods[engine] = _profile_engine(engine, name.split(",")[0], system, T, q, Yn, repeats)
    m = methods[engine]  # (numpy's, or numba's alone: the same trees)
    levels = [m._level(k) for k in range(q + 1)]
    print("level trees (leaves of n + 2 rows; leaf test: numpy's batched product, on numba "
          "after a compiled pass): "
          + ", ".join(f"q'={k}: {lv if isinstance(lv, int) else lv.n_leaves}"
                      for k, lv in enumerate(levels)))
    _profile_search(methods, Yn[:T].ravel().copy(), levels[-1], repeats // 10)


def _profile_search(methods, r, level, repeats) -> None:
    """A searched window (a stream's first: no guess): ``L0.solve_guess`` per engine and the
    leaf test of the last level's tree, numpy's and numba's (the compiled pass, then numpy's
    test on the leaves left), interleaved."""
    from secest.decoders.l0_search import leaf_test
    from secest.decoders.l0_tree import LEAF_FACTOR, survivors

    leaf_tol = LEAF_FACTOR * 4 * NOISE
    parts = {f"L0.solve_guess, engine={e}": (lambda m=m: m.solve_guess(r, None))
             for e, m in methods.items() if e != FRONT}
    parts[f"leaf test of q'={level.q} (numpy: batched product)"] = (
        lambda: survivors(level.rows, level.nulls, r, leaf_tol))
    if "numba" in methods:
        parts[f"leaf test of q'={level.q} (numba: compiled pass, numpy on the rest)"] = (
            lambda: leaf_test(methods["numba"], level.rows, level.nulls, r, leaf_tol))
    times = _timed_parts(parts, repeats)
    paths = {e: m.solve_guess(r, None).path for e, m in methods.items()}
    print(f"a searched window (the stream's first; paths {paths}): CPU µs, medians of "
          f"{repeats} calls")
    for k, t in times.items():
        print(f"  {k:66s} {np.median(t) / 1e3:7.1f}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench.bench_l0",
                                 description=__doc__.split("\n")[0])
    ap.add_argument("--windows", type=int, default=1000)
    ap.add_argument("--systems", type=int, default=5)
    ap.add_argument("--seed", type=int, default=2016)
    ap.add_argument("--profile", action="store_true",
                    help="where a quadrotor window's update goes, per engine")
    args = ap.parse_args(argv)
    load = os.getloadavg()
    print(f"bench_l0 — load average {load[0]:.2f} {load[1]:.2f} {load[2]:.2f}; BLAS threads "
          f"{os.environ.get('OPENBLAS_NUM_THREADS')}")
    if args.profile:
        profile(np.random.default_rng(args.seed))
    else:
        for row in measure(np.random.default_rng(args.seed), args.windows, args.systems):
            print(format_row(row))
    load = os.getloadavg()
    print(f"load average after: {load[0]:.2f} {load[1]:.2f} {load[2]:.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
