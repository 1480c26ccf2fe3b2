"""Attack signals on chosen sensors, independent of the system: none, ramp, sinusoid, bias,
Gaussian noise on sensors drawn anew each step, replay of recorded values, and bursts."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from .._validation import InputError, as_array, as_float, as_int, as_positive_float, as_rng
from ._support import active_steps, bounded, dims, nonzero_float, on_sensors, sensor_indices
from .attack import Attack


def no_attack(n_steps: int, n_sensors: int) -> Attack:
    """The empty attack (zeros, empty support)."""
    N, p = dims(n_steps, n_sensors)
    return Attack(np.zeros((N, p)), np.zeros((N, p), dtype=bool))


def ramp(
    n_steps: int,
    n_sensors: int,
    sensors: int | Sequence[int],
    slope: float,
    *,
    start: int = 0,
    stop: int | None = None,
) -> Attack:
    """A growing ramp ``e_i(k) = slope · (k − start + 1)`` on each of ``sensors`` for
    ``start <= k < stop`` (non-zero from its first step).

    Raises
    ------
    InputError
        For bad sizes, sensors, window or a zero/non-finite slope.
    """
    N, p = dims(n_steps, n_sensors)
    idx = sensor_indices(sensors, p)
    slope = nonzero_float("slope", slope)
    active = active_steps(N, start, stop)
    bounded("slope", slope, int(active.sum()))
    k = np.arange(N)
    return on_sensors(N, p, idx, active, slope * (k - k[active][0] + 1))


def sinusoid(
    n_steps: int,
    n_sensors: int,
    sensors: int | Sequence[int],
    amplitude: float,
    period: float,
    *,
    phase: float = 0.0,
    start: int = 0,
    stop: int | None = None,
) -> Attack:
    """``e_i(k) = amplitude · sin(2π (k − start) / period + phase)`` on ``sensors``.

    ``period`` is in steps (seconds / dt).

    Raises
    ------
    InputError
        For bad sizes, sensors, window, a non-positive period or a non-finite amplitude/phase.
    """
    N, p = dims(n_steps, n_sensors)
    idx = sensor_indices(sensors, p)
    amplitude = bounded("amplitude", as_float("amplitude", amplitude))
    period = as_positive_float("period", period)
    phase = as_float("phase", phase)
    active = active_steps(N, start, stop)
    k = np.arange(N) - np.flatnonzero(active)[0]
    return on_sensors(N, p, idx, active, amplitude * np.sin(2 * np.pi * k / period + phase))


def bias(
    n_steps: int,
    n_sensors: int,
    sensors: int | Sequence[int],
    value: float,
    *,
    start: int = 0,
    stop: int | None = None,
) -> Attack:
    """A constant offset ``e_i(k) = value`` on ``sensors`` for ``start <= k < stop``.

    Raises
    ------
    InputError
        For bad sizes, sensors, window, or a zero/non-finite value.
    """
    N, p = dims(n_steps, n_sensors)
    idx = sensor_indices(sensors, p)
    value = bounded("value", nonzero_float("value", value))
    active = active_steps(N, start, stop)
    return on_sensors(N, p, idx, active, np.full(N, value))


def gaussian_noise(
    n_steps: int,
    n_sensors: int,
    sensors: int | Sequence[int],
    std: float,
    *,
    count: int = 1,
    start: int = 0,
    stop: int | None = None,
    rng: object = None,
) -> Attack:
    """Gaussian noise of standard deviation ``std`` on ``count`` sensors per step, drawn anew
    each step (uniformly, without replacement) from ``sensors``.

    This is the paper's "Gaussian noise on one more, randomly chosen, measurement each step"
    with ``count=1``.

    Raises
    ------
    InputError
        For bad sizes, sensors or window, a non-positive ``std``, ``count`` outside
        ``[1, len(sensors)]``, or a bad ``rng``.
    """
    N, p = dims(n_steps, n_sensors)
    idx = sensor_indices(sensors, p)
    std = bounded("std", as_positive_float("std", std))
    count = as_int("count", count, low=1, high=idx.size)
    active = active_steps(N, start, stop)
    # draw for every step (active or not) so the stream does not depend on the window
    return _noise_on_drawn_sensors(as_rng(rng), (N, p), idx, std, range(N), [count] * N, active)


def replay(
    recorded: object,
    sensors: int | Sequence[int],
    *,
    n_steps: int | None = None,
    start: int = 0,
    stop: int | None = None,
) -> Attack:
    """Replace the measurements of ``sensors`` by recorded values (a replay attack).

    Parameters
    ----------
    recorded : array_like, shape (N, n_sensors)
        Values to play back, row ``k`` at step ``k`` (e.g. measurements recorded on an earlier,
        unattacked stretch, shifted in time by the caller). Only the columns ``sensors`` and the
        rows ``start <= k < stop`` are used.
    sensors : int or sequence of int
    n_steps : int, optional
        Must equal ``len(recorded)`` if given (a check).
    start, stop : int, optional
        Steps during which the replay is on.

    Returns
    -------
    Attack
        With ``replaced`` set on the attacked entries; :meth:`Attack.additive` gives the
        equivalent additive ``e`` once the clean measurements are known.

    Raises
    ------
    InputError
        If ``recorded`` is not a finite 2-D array, ``n_steps`` disagrees, or sensors or window
        are bad.
    """
    rec = as_array("recorded", recorded, 2)
    N, p = rec.shape
    if N == 0 or p == 0:
        raise InputError(f"recorded must have at least one row and column; got shape {rec.shape}")
    if n_steps is not None and as_int("n_steps", n_steps, low=1) != N:
        raise InputError(f"recorded has {N} rows; expected n_steps={n_steps}")
    idx = sensor_indices(sensors, p)
    active = active_steps(N, start, stop)
    values = np.zeros((N, p))
    mask = np.zeros((N, p), dtype=bool)
    rows = np.flatnonzero(active)
    values[np.ix_(rows, idx)] = rec[np.ix_(rows, idx)]
    mask[np.ix_(rows, idx)] = True
    return Attack(values, mask, mask.copy())


def burst(
    n_steps: int,
    n_sensors: int,
    size: int,
    std: float,
    *,
    n_bursts: int | None = None,
    steps: Sequence[int] | None = None,
    budget: int | None = None,
    sensors: int | Sequence[int] | None = None,
    rng: object = None,
) -> Attack:
    """Bursts: ``size`` sensors attacked at some steps, none at the others.

    At each burst step ``size`` sensors, drawn anew (uniformly, without replacement) from
    ``sensors``, get Gaussian values of standard deviation ``std``. The burst steps are given
    (``steps``), drawn at random (``n_bursts`` of them), or follow from a window ``budget`` of
    attacked entries: ``⌈budget / size⌉`` random steps, the last one with the remainder, so the
    attack has exactly ``budget`` entries. This is the attack of the paper's remark at the end of
    Section III: the budget ``Σ_k |supp(e(k))|`` is what matters, not its spread over the
    window (``size = 2q`` on half the steps has the budget ``qT`` of ``q`` per step).

    Parameters
    ----------
    n_steps, n_sensors : int
    size : int
        Sensors per burst step, ``1 <= size <= len(sensors)``.
    std : float
        Standard deviation of the attack values (> 0).
    n_bursts, steps, budget
        Exactly one: how many random burst steps, which steps, or how many attacked entries.
    sensors : int or sequence of int, optional
        Sensors the attacker may use; default all.
    rng : Generator, int or None

    Raises
    ------
    InputError
        For bad sizes, sensors, ``std``, not exactly one of ``n_bursts``/``steps``/``budget``,
        or more burst steps than ``n_steps``.
    """
    N, p = dims(n_steps, n_sensors)
    idx = sensor_indices(sensors, p, all_if_none=True)
    size = as_int("size", size, low=1, high=idx.size)
    std = bounded("std", as_positive_float("std", std))
    given = [name for name, v in (("n_bursts", n_bursts), ("steps", steps), ("budget", budget))
             if v is not None]
    if len(given) != 1:
        raise InputError(
            f"burst needs exactly one of n_bursts, steps, budget; got {given or 'none'}"
        )
    gen = as_rng(rng)
    counts = None
    if steps is not None:
        if isinstance(steps, (str, bytes)) or not isinstance(steps, (Sequence, np.ndarray)):
            raise InputError(f"steps must be a sequence of step indices; got {steps!r}")
        chosen = [as_int("steps entry", k, low=0, high=N - 1) for k in steps]
        if len(set(chosen)) != len(chosen):
            raise InputError(f"steps has repeated steps: {chosen}")
    else:
        if budget is not None:
            budget = as_int("budget", budget, low=1, high=N * idx.size)
            count = -(-budget // size)
            counts = [size] * (budget // size) + ([budget % size] if budget % size else [])
        else:
            count = as_int("n_bursts", n_bursts, low=1, high=N)
        if count > N:
            raise InputError(
                f"budget={budget} in bursts of size={size} needs {count} steps; expected at most "
                f"n_steps={N}"
            )
        chosen = sorted(int(k) for k in gen.choice(N, size=count, replace=False))
    if counts is None:
        counts = [size] * len(chosen)
    return _noise_on_drawn_sensors(gen, (N, p), idx, std, chosen, counts)


def _noise_on_drawn_sensors(gen: np.random.Generator, shape: tuple[int, int], sensors: np.ndarray,
                            std: float, steps: Sequence[int], counts: Sequence[int],
                            keep: np.ndarray | None = None) -> Attack:
    """At each of ``steps``, ``counts[i]`` sensors drawn without replacement from ``sensors``
    get N(0, std²) values; the draws are made (in this order) at every listed step, and kept
    where ``keep[k]`` (default everywhere)."""
    values = np.zeros(shape)
    mask = np.zeros(shape, dtype=bool)
    for k, c in zip(steps, counts, strict=True):
        hit = gen.choice(sensors, size=c, replace=False)
        noise = gen.normal(0.0, std, size=c)
        if keep is None or keep[k]:
            values[k, hit] = noise
            mask[k, hit] = True
    return Attack(values, mask)
