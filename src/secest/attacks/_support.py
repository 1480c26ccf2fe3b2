"""Where an attack acts, checked once for every generator: the window's size, the sensors (an
index or a sequence of distinct indices), the active steps, and the placing of one signal on
chosen sensors."""

from __future__ import annotations

import numbers
from collections.abc import Sequence

import numpy as np

from .._validation import InputError, as_float, as_int
from .attack import Attack


def dims(n_steps: object, n_sensors: object) -> tuple[int, int]:
    """``(N, p)``: both integers >= 1."""
    return as_int("n_steps", n_steps, low=1), as_int("n_sensors", n_sensors, low=1)


def sensor_indices(value: object, p: int, *, all_if_none: bool = False) -> np.ndarray:
    """Distinct sensor indices in ``[0, p)`` from an int or a sequence of ints (all ``p``
    sensors for None with ``all_if_none``)."""
    name = "sensors"
    if value is None and all_if_none:
        return np.arange(p)
    if isinstance(value, numbers.Integral) and not isinstance(value, bool):
        value = [value]
    if isinstance(value, (str, bytes)) or not isinstance(value, (Sequence, np.ndarray)):
        raise InputError(f"{name} must be a sensor index or a sequence of them; got {value!r}")
    idx = [as_int(f"{name} entry", v, low=0, high=p - 1) for v in value]
    if not idx:
        raise InputError(f"{name} must name at least one sensor; got {list(value)!r}")
    if len(set(idx)) != len(idx):
        raise InputError(f"{name} has repeated sensors: {idx}")
    return np.array(idx, dtype=int)


def active_steps(N: int, start: object, stop: object) -> np.ndarray:
    """Boolean (N,) of the steps ``start <= k < stop`` (``stop`` None: to the end)."""
    start = as_int("start", start, low=0, high=N - 1)
    stop = N if stop is None else as_int("stop", stop, low=start + 1, high=N)
    active = np.zeros(N, dtype=bool)
    active[start:stop] = True
    return active


#: The largest size a signal may reach (a ramp's last value, a bias, an amplitude, a noise
#: std): inside the float range with room for the measurements it is added to, and for a
#: Gaussian draw of many standard deviations.
MAX_ATTACK = 1e300


def bounded(name: str, value: float, steps: int = 1) -> float:
    """``value`` if ``|value| · steps <= MAX_ATTACK`` (the signal's largest entry), else an
    InputError naming ``name``."""
    if not abs(value) <= MAX_ATTACK / steps:
        reach = f"|{name}| · {steps} steps" if steps > 1 else f"|{name}|"
        raise InputError(f"{name}={value:g} is too large; expected {reach} <= MAX_ATTACK="
                         f"{MAX_ATTACK:g} (the attack must stay inside the float range)")
    return value


def nonzero_float(name: str, value: object) -> float:
    """A finite, non-zero number (an attack of size 0 is no attack)."""
    out = as_float(name, value)
    if out == 0:
        raise InputError(f"{name} must be non-zero; got 0 (use no_attack for no attack)")
    return out


def on_sensors(N: int, p: int, sensors: np.ndarray, active: np.ndarray,
               signal: np.ndarray) -> Attack:
    """The attack putting ``signal[k]`` on every one of ``sensors`` at the active steps."""
    values = np.zeros((N, p))
    mask = np.zeros((N, p), dtype=bool)
    cols = np.asarray(sensors)
    rows = np.flatnonzero(active)
    values[np.ix_(rows, cols)] = signal[rows, None]
    mask[np.ix_(rows, cols)] = True
    return Attack(values, mask)
