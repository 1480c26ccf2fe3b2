"""``method="l0"``'s compiled streaming step (``secest.decoders.l0_step``) against the front end.

The step answers in one compiled call the windows the warm start answers under Theorem 1 and
hands every other window back to the front end, with the warm state untouched. On the same
stream a decoder with the step and one without it (``_step = None``: every window through
``SecureDecoder.solve`` and ``result``, the path the numpy engine and the l0 tests elsewhere
check against brute force) must give, window by window, the same status, path, message, flags,
``x0``, ``x_end``, objective and warm state: through noise with a user ``tol`` (the polish),
noise-free data (the relative ``tol``), a missing entry, an all-zero stretch, a jump far off
scale, a burst beyond ``q`` (the guess no explanation: the search) and an infinite entry.
"""

import numpy as np
import pytest

from secest import DecodeStatus, InputError, LTISystem, StreamingDecoder

from .helpers import random_system

k = pytest.importorskip("secest.decoders._numba_l0_step")

from secest.decoders.base import StepAnswer  # noqa: E402
from secest.decoders.l0_step import L0Step  # noqa: E402  (after the skip: numba installed)

T = 26  # Theorem 1's horizon for the system below at q = 2


class _Counting:
    """A step that counts the windows it answered itself (not handed to the front end)."""

    def __init__(self, step):
        self.step, self.GENERAL, self.answered = step, step.GENERAL, 0

    def __call__(self, y):
        out = self.step(y)
        if isinstance(out, StepAnswer):  # (else None, or the outcome GENERAL)
            self.answered += 1
        return out


def _system():
    return random_system(np.random.default_rng(8), n=6, p=5)


def _stream(rng, sysm, steps, noise, burst_at=()):
    """``q = 2`` attacked sensors per step, drawn anew, ~50× the signal; ``q + 1`` at the
    steps ``burst_at`` (outside the model: no explanation with at most 2 per step)."""
    x = rng.normal(size=6)
    Y = np.empty((steps, 5))
    for step in range(steps):
        y = sysm.C @ x + rng.normal(size=5) * noise
        idx = rng.choice(5, size=3 if step in burst_at else 2, replace=False)
        y[idx] += rng.normal(size=idx.size) * 50.0
        Y[step], x = y, sysm.A @ x
    return Y


def _near_tol_stream(rng, sysm, steps):
    """1 cm noise and attacks of a few ``tol = 4 cm`` on two sensors a step: rows the refit
    calls clean that the polish drops (their deleted residual beyond ``tol``)."""
    x = rng.normal(size=6)
    Y = np.empty((steps, 5))
    for step in range(steps):
        y = sysm.C @ x + rng.normal(size=5) * 0.01
        idx = rng.choice(5, size=2, replace=False)
        y[idx] += rng.choice([-1, 1], size=2) * rng.uniform(0.02, 0.3, size=2)
        Y[step], x = y, sysm.A @ x
    return Y


def _same(ra, rb, a, b):
    assert (ra.status, ra.path, ra.message) == (rb.status, rb.path, rb.message)
    scale = max(float(np.abs(rb.x0).max()), 1e-300) if rb.success else 1.0
    np.testing.assert_allclose(ra.x0, rb.x0, rtol=0, atol=1e-11 * scale)
    np.testing.assert_allclose(ra.x_end, rb.x_end, rtol=1e-10,
                               atol=1e-11 * np.abs(rb.x_end).max(initial=0.0))
    np.testing.assert_array_equal(ra.attacked, rb.attacked)
    np.testing.assert_array_equal(ra.missing, rb.missing)
    assert ra.objective == pytest.approx(rb.objective, rel=1e-10, abs=1e-300)
    np.testing.assert_allclose(ra.attack, rb.attack, rtol=0,
                               atol=1e-10 * np.abs(rb.attack).max(initial=1e-300))
    # the same warm state (a different one would only cost time: check it)
    np.testing.assert_array_equal(a._ws, b._ws)
    for j in (0, 1):
        if b._ws[j]:
            np.testing.assert_allclose(a._xs[j], b._xs[j], rtol=0,
                                       atol=1e-10 * max(float(np.abs(b._xs[j]).max()), 1e-300))


def _pair(sysm, **options):
    a = StreamingDecoder(sysm, T, method="l0", q=2, **options)
    b = StreamingDecoder(sysm, T, method="l0", q=2, **options)
    assert isinstance(a._step, L0Step) and a.decoder.full.theorem is not None
    a._step = _Counting(a._step)
    b._step = None  # the same stream through the front end
    return a, b


def _run(a, b, Y):
    paths = []
    for y in Y:
        ra, rb = a.update(y), b.update(y)
        if rb is None:
            assert ra is None
            continue
        _same(ra, rb, a, b)
        paths.append(ra.path)
    return paths


def test_the_step_answers_as_the_front_end_with_a_user_tol():
    """Noise and ``tol = 4σ`` (the polish); a burst beyond q (every window holding it has no
    explanation), a missing entry (the windows holding it are searched), a zero stretch."""
    rng = np.random.default_rng(3)
    sysm = _system()
    a, b = _pair(sysm, tol=0.04, attack_tol=0.05)
    Y = _stream(rng, sysm, 5 * T + 40, 0.01, burst_at=(T + 10,))
    Y[3 * T, 1] = np.nan
    Y[4 * T + 10 :] = 0.0  # (the last windows are all zero)
    paths = _run(a, b, Y)
    assert paths.count("l0-guess") > 30
    assert {"l0-level2", "zero-window", "l0"} <= set(paths)  # the search, zeros, none found
    assert a._step.answered == paths.count("l0-guess")  # every one the step's own


def test_the_step_answers_as_the_front_end_on_noise_free_data_off_scale():
    """The relative ``tol`` and ``attack_tol``; the stream 2⁻¹⁰⁰ times smaller from a step on
    (the windows holding both scales have no explanation; those wholly off scale the front end
    rescales: the step hands them back)."""
    rng = np.random.default_rng(4)
    sysm = _system()
    a, b = _pair(sysm)
    Y = _stream(rng, sysm, 3 * T + 20, 0.0)
    Y[T + 30 :] *= 2.0**-100
    paths = _run(a, b, Y)
    off = 3 * T + 20 - (T + 30) - T + 1  # windows wholly off scale
    # the step's: the windows on scale but the first (searched); the front end's: those off
    # scale but their first (searched: the track is on the old scale), and the two scales
    assert a._step.answered == 30
    assert paths == (["l0-level2"] + ["l0-guess"] * 30 + ["l0"] * (T - 1) + ["l0-level2"]
                     + ["l0-guess"] * (off - 1))


def test_the_step_polishes_as_the_front_end():
    """Attacks of a few ``tol``: the polish drops rows in some windows (the front end's answer
    then differs from the refit's), and the step's answers are the front end's."""
    rng = np.random.default_rng(7)
    sysm = _system()
    a, b = _pair(sysm, tol=0.04)
    m = b.decoder.full
    Y = _near_tol_stream(rng, sysm, T + 60)
    dropped = 0
    for y in Y:
        seed = polished = None
        if b.measurements >= T - 1 and b._ws[0]:  # the front end's guess refitted, polished
            ws, xs = b._ws.copy(), b._xs.copy()
            r = np.vstack([b.window_rows[1:], y]).ravel()
            seed, polished = m._refit_guess(b._guess(None, True).x0, r, 0.04)
            b._ws[:], b._xs[:] = ws, xs  # (unkept: the update guesses again)
        ra, rb = a.update(y), b.update(y)
        if rb is None:
            continue
        _same(ra, rb, a, b)
        if rb.path == "l0-guess" and polished is not None:
            dropped += not np.array_equal(seed.clean, polished.clean)
    assert a._step.answered > 40 and dropped >= 3


def test_an_infinite_entry_changes_nothing():
    rng = np.random.default_rng(5)
    sysm = _system()
    a, b = _pair(sysm, tol=0.04)
    Y = _stream(rng, sysm, T + 10, 0.01)
    _run(a, b, Y[: T + 5])
    ring, ws, xs = a.window_rows.copy(), a._ws.copy(), a._xs.copy()
    bad = Y[T + 5].copy()
    bad[3] = np.inf
    with pytest.raises(InputError, match="y"):
        a.update(bad)
    np.testing.assert_array_equal(a.window_rows, ring)
    np.testing.assert_array_equal(a._ws, ws)
    np.testing.assert_array_equal(a._xs, xs)
    _run(a, b, Y[T + 5 :])
    assert a.measurements == b.measurements
    # a reset forgets the window and the warm start in the step's state too
    a.reset()
    b.reset()
    assert np.isnan(a.window_rows).all() and not a._ws.any()
    paths = _run(a, b, Y)
    assert paths[0] == "l0-level2" and paths[1:] == ["l0-guess"] * (len(paths) - 1)


def test_the_step_is_offered_only_where_the_warm_start_is_the_answer():
    sysm = _system()
    assert isinstance(StreamingDecoder(sysm, T, method="l0")._step, L0Step)
    # the numpy engine, no Theorem 1 (exhaustive, or a horizon below its bound), a budget,
    # known inputs: the front end decodes every window
    for options in ({"engine": "numpy"}, {"exhaustive": True}, {"budget": 3}):
        assert StreamingDecoder(sysm, T, method="l0", **options)._step is None
    assert StreamingDecoder(sysm, 8, method="l0")._step is None
    withB = LTISystem(sysm.A, sysm.C, B=np.ones((6, 1)))
    assert StreamingDecoder(withB, T, method="l0")._step is None
    assert L0Step.GENERAL == k.GENERAL


def test_a_guess_that_is_no_explanation_leaves_the_warm_state_to_the_front_end():
    """A window the warm start does not answer (a burst beyond q) is the front end's, from the
    warm state as it was: its guess is propagated once, by the front end."""
    rng = np.random.default_rng(6)
    sysm = _system()
    a, b = _pair(sysm, tol=0.04)
    Y = _stream(rng, sysm, T + 12, 0.01, burst_at=(T + 8,))
    paths = _run(a, b, Y[: T + 8])
    xs = a._xs.copy()
    ra, rb = a.update(Y[T + 8]), b.update(Y[T + 8])
    assert rb.status == DecodeStatus.SOLVER_FAILED and paths[-1] == "l0-guess"
    _same(ra, rb, a, b)
    # no answer: the track keeps the last x0, propagated once (by the front end's guess)
    np.testing.assert_allclose(a._xs[0], sysm.A @ xs[0], rtol=1e-12)
