"""The estimators a scenario compares (its rows: KF, KF (gated), SE per decoder, KF+SE) and the
one decode of each window per method that the SE and KF+SE rows share."""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from ..decoders import StreamingDecoder
from ..decoders.secure import DEFAULT_METHOD
from ..filters import GatedKalmanFilter, KalmanFilter, SecureKalmanFilter
from ..scenarios import Scenario
from ..systems import LTISystem
from .config import attack_tol, decoder_method, filter_noise, method_options


@dataclass(frozen=True, slots=True)
class DecodedStream:
    """One method's single pass over a stream: every window's result, once."""

    results: tuple  # DecodeResult per step, None while the window fills
    seconds: np.ndarray  # decode time of each decoded window


def decode_stream(system, T, method, tol, Ys, options=None) -> DecodedStream:
    """Decode the window ending at each step, once; the SE and every KF+SE on it share this.

    ``Ys`` is a checked record (a simulation's ``measurements``: float64, (N, n_sensors), no
    infinite entry): its rows go to the decoder unchecked (``StreamingDecoder._update``).
    """
    stream = StreamingDecoder(system, horizon=T, method=method, attack_tol=tol, **(options or {}))
    results, seconds = [], []
    update = stream._update  # the rows were checked where they were made
    for k in range(Ys.shape[0]):
        t0 = time.perf_counter()
        res = update(Ys[k])
        dt = time.perf_counter() - t0
        results.append(res)
        if res is not None:
            seconds.append(dt)
    return DecodedStream(tuple(results), np.array(seconds))


def with_fallback(primary: DecodedStream, backup: DecodedStream) -> DecodedStream:
    """``primary``'s answers, ``backup``'s where ``primary`` has none (``success`` False)."""
    results, seconds, i = [], [], 0
    for r, b in zip(primary.results, backup.results, strict=True):
        if r is None:
            results.append(None)
            continue
        ok = r.success
        results.append(r if ok else b)
        seconds.append(primary.seconds[i] + (0.0 if ok else backup.seconds[i]))
        i += 1
    return DecodedStream(tuple(results), np.array(seconds))


def secure_estimates(system, T, decoded: DecodedStream, tol, E_true):
    """The SE alone: x̂(k) = the window's x0 carried to its end (the result's ``x_end``). A
    window the method cannot answer (``success`` False) is skipped: x̂ is the previous estimate
    carried one step, so a receiver always has a position; before the first answer there is
    none (NaN, not scored).
    """
    N, p = E_true.shape
    step = system.propagator(1)
    x_hat = np.full((N, system.n_states), np.nan)
    e_hat = np.full((N, p), np.nan)
    exact = np.zeros(N, dtype=bool)
    support = np.zeros(N, dtype=bool)
    answered = np.zeros(N, dtype=bool)
    for k, res in enumerate(decoded.results):
        if res is None:
            continue
        if res.success:
            answered[k] = True
            x_hat[k] = res.x_end
            window = E_true[k - T + 1 : k + 1]
            exact[k] = bool(np.all(np.abs(res.attack - window) <= tol))
            support[k] = bool(np.array_equal(res.attacked[-1], E_true[k] != 0))
        elif k > 0:
            x_hat[k] = step(x_hat[k - 1])  # skipped: carried on (NaN before the first answer)
        e_hat[k] = res.attack[-1]
    windows = np.array([r is not None for r in decoded.results])
    return x_hat, e_hat, exact[windows], support[windows], answered[windows]

#: The paper's Algorithm 1 as written: l1 decoder, ỹ = y − ê(k), plain KF from the prior.
PAPER_KFSE = {"correction": "subtract-all", "gate": None, "start": "prior", "fusion": "none"}


def kfse_rows(s: Scenario) -> list[tuple[str, str, dict]]:
    """(row name, method, filter options) of every KF+SE a scenario compares: the paper's
    Algorithm 1 as the reference row, then the default estimator with the scenario's decoder
    (and with each compared decoder)."""
    ours = {"correction": s.estimator.correction, "gate": s.estimator.gate,
            "start": s.estimator.start}
    method = decoder_method(s)
    rows = [("KF+SE (paper)", DEFAULT_METHOD, PAPER_KFSE), ("KF+SE", method, ours)]
    rows += [(f"KF+SE ({m})", m, ours) for m in s.estimator.compare_methods if m != method]
    return rows


def se_rows(s: Scenario) -> dict[str, str]:
    """Method -> SE row name: the paper's l1 as "SE", every other decoder run as "SE (m)"."""
    out = {DEFAULT_METHOD: "SE"}
    for m in (decoder_method(s), *s.estimator.compare_methods):
        out.setdefault(m, f"SE ({m})")
    return out


def make_estimators(s: Scenario, system: LTISystem, T: int, *, own_decoders: bool = True,
                **prior) -> dict:
    """Every estimator a scenario compares, by row name, on one model and prior. Without
    ``own_decoders`` the KF+SE filters are fed decode results by the caller (one decode of each
    window per method, shared)."""
    Qf, Rf = filter_noise(s, system.n_states, system.n_sensors)
    tol = attack_tol(s)
    out = {
        "KF": KalmanFilter(system, Qf, Rf, **prior),
        "KF (gated)": GatedKalmanFilter(system, Qf, Rf, gate=s.estimator.gate, **prior),
    }
    for name, m, options in kfse_rows(s):
        out[name] = SecureKalmanFilter(
            system, Qf, Rf, T, method=m if own_decoders else None, attack_tol=tol,
            decoder_options=method_options(s, m) if own_decoders else None,
            decoded_by=None if own_decoders else m, **options, **prior,
        )
    return out


def finite_or_none(v: float) -> float | None:
    return v if math.isfinite(v) else None


def array_tag(name: str) -> str:
    """Array-key form of a method name: "KF+SE (drop-flagged)" -> "KFSE_drop_flagged"."""
    return (name.replace("+", "").replace(" (", "_").replace(")", "").replace("-", "_")
            .replace(" ", "_"))
