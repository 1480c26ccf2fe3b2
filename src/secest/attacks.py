"""Attack signals with their true support: ramp, sinusoid, bias, random-sensor noise, replay,
a stealthy attack in the range of Φ, bursts, and the coordinated attack on a window budget.

Every generator returns an :class:`Attack` of shape ``(N, p)`` (time on axis 0): the values and
the mask of entries the attacker controls. Attacks compose with ``a + b`` or :func:`combine`;
random ones take ``rng`` (a Generator, an int seed or None).
"""

from __future__ import annotations

import numbers
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ._validation import InputError, as_array, as_int, as_positive_float, as_rng, freeze_arrays
from .systems import LTISystem

__all__ = [
    "Attack",
    "bias",
    "budget_adversary",
    "burst",
    "combine",
    "gaussian_noise",
    "no_attack",
    "ramp",
    "replay",
    "sinusoid",
    "stealthy",
]


@dataclass(frozen=True, slots=True)
class Attack:
    """An attack on ``p`` sensors over ``N`` steps.

    Attributes
    ----------
    values : ndarray, shape (N, n_sensors)
        The additive attack ``e(k)`` on entries that are not ``replaced``; the value the
        measurement is replaced by on entries that are. Zero outside ``mask``.
    mask : ndarray of bool, shape (N, n_sensors)
        The true support: entries the attacker controls. A controlled entry may happen to be 0
        (a sinusoid's zero crossing, a replayed value equal to the truth).
    replaced : ndarray of bool, shape (N, n_sensors)
        Entries whose measurement is replaced outright (replay) rather than added to; a subset of
        ``mask``. Use :meth:`apply` to get attacked measurements, :meth:`additive` for ``e``.

    Raises
    ------
    InputError
        If the arrays' shapes differ, ``values`` is non-zero outside ``mask``, or ``replaced`` is
        not inside ``mask``.
    """

    values: np.ndarray
    mask: np.ndarray
    replaced: np.ndarray | None = None

    def __post_init__(self) -> None:
        values = as_array("values", self.values, 2).copy()  # own it: the caller keeps theirs
        mask = np.asarray(self.mask)
        if mask.shape != values.shape:
            raise InputError(f"mask has shape {mask.shape}; expected values' shape {values.shape}")
        mask = mask.astype(bool)
        if np.any(values[~mask] != 0):
            raise InputError("values is non-zero outside mask; expected zeros where mask is False")
        if self.replaced is None:
            replaced = np.zeros_like(mask)
        else:
            replaced = np.asarray(self.replaced)
            if replaced.shape != values.shape:
                raise InputError(
                    f"replaced has shape {replaced.shape}; expected values' shape {values.shape}"
                )
            replaced = replaced.astype(bool)
            if np.any(replaced & ~mask):
                raise InputError("replaced has entries outside mask; expected a subset of mask")
        object.__setattr__(self, "values", values)
        object.__setattr__(self, "mask", mask)
        object.__setattr__(self, "replaced", replaced)
        freeze_arrays(self, "values", "mask", "replaced")

    @property
    def n_steps(self) -> int:
        return self.values.shape[0]

    @property
    def n_sensors(self) -> int:
        return self.values.shape[1]

    @property
    def max_per_step(self) -> int:
        """Largest number of attacked sensors at one step (the ``q`` the attack needs)."""
        return int(self.mask.sum(axis=1).max(initial=0))

    def apply(self, Y: object, k: int | None = None) -> np.ndarray:
        """Attacked measurements: ``Y + e`` on additive entries, the attack's value on replaced.

        Parameters
        ----------
        Y : array_like, shape (N, n_sensors), or (n_sensors,) with ``k``
            Clean measurements (all steps, or step ``k`` alone).
        k : int, optional
            Step of a single measurement ``Y``.

        Raises
        ------
        InputError
            If ``Y`` has the wrong shape or ``k`` is out of range.
        """
        N, p = self.values.shape
        if k is None:
            labels = (f"n_steps={N}", f"n_sensors={p}")
            Y = as_array("Y", Y, 2, (N, p), allow_nan=True, labels=labels)
            return np.where(self.replaced, self.values, Y + self.values)
        k = as_int("k", k, low=0, high=N - 1)
        y = as_array("y", Y, 1, (p,), allow_nan=True, labels=(f"n_sensors={p}",))
        return np.where(self.replaced[k], self.values[k], y + self.values[k])

    def additive(self, Y: object) -> np.ndarray:
        """The additive attack ``e = apply(Y) − Y`` on clean measurements ``Y`` (N, n_sensors)."""
        Y = np.asarray(Y, dtype=float)
        return self.apply(Y) - Y

    def __add__(self, other: object) -> Attack:
        if not isinstance(other, Attack):
            return NotImplemented
        return combine(self, other)


def combine(*attacks: Attack) -> Attack:
    """Sum of attacks: values add, masks unite.

    Additive attacks may overlap (a ramp plus noise on the same sensor); a replaced entry may
    not be touched by any other attack, since the order would then matter.

    Raises
    ------
    InputError
        If no attack is given, one is not an ``Attack``, the shapes differ, or a replaced entry
        overlaps another attack.
    """
    if not attacks:
        raise InputError("combine needs at least one Attack; got none")
    for i, a in enumerate(attacks):
        if not isinstance(a, Attack):
            raise InputError(f"attacks[{i}] must be an Attack; got {type(a).__name__}")
    shape = attacks[0].values.shape
    for i, a in enumerate(attacks[1:], start=1):
        if a.values.shape != shape:
            raise InputError(f"attacks[{i}] has shape {a.values.shape}; expected {shape}")
    count = np.sum([a.mask for a in attacks], axis=0)
    replaced = np.any([a.replaced for a in attacks], axis=0)
    if np.any(replaced & (count > 1)):
        raise InputError(
            "a replayed (replaced) entry overlaps another attack; "
            "expected replay on its own sensors"
        )
    values = np.sum([a.values for a in attacks], axis=0)
    return Attack(values, count > 0, replaced)


# -- helpers -----------------------------------------------------------------------------------
def _dims(n_steps: object, n_sensors: object) -> tuple[int, int]:
    return as_int("n_steps", n_steps, low=1), as_int("n_sensors", n_sensors, low=1)


def _sensors(value: object, p: int, name: str = "sensors") -> np.ndarray:
    """Distinct sensor indices in ``[0, p)`` from an int or a sequence of ints."""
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


def _active(N: int, start: object, stop: object) -> np.ndarray:
    """Boolean (N,) of the steps ``start <= k < stop``."""
    start = as_int("start", start, low=0, high=N - 1)
    stop = N if stop is None else as_int("stop", stop, low=start + 1, high=N)
    active = np.zeros(N, dtype=bool)
    active[start:stop] = True
    return active


def _finite(name: str, value: object) -> float:
    try:
        out = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError) as err:
        raise InputError(f"{name} must be a number; got {value!r}") from err
    if not np.isfinite(out):
        raise InputError(f"{name} must be finite; got {value!r}")
    return out


def _on_sensors(N: int, p: int, sensors: np.ndarray, active: np.ndarray, signal: np.ndarray):
    values = np.zeros((N, p))
    mask = np.zeros((N, p), dtype=bool)
    for i in sensors:
        values[active, i] = signal[active]
        mask[active, i] = True
    return Attack(values, mask)


# -- generators --------------------------------------------------------------------------------
def no_attack(n_steps: int, n_sensors: int) -> Attack:
    """The empty attack (zeros, empty support)."""
    N, p = _dims(n_steps, n_sensors)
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
    N, p = _dims(n_steps, n_sensors)
    idx = _sensors(sensors, p)
    slope = _finite("slope", slope)
    if slope == 0:
        raise InputError("slope must be non-zero; got 0 (use no_attack for no attack)")
    active = _active(N, start, stop)
    k = np.arange(N)
    return _on_sensors(N, p, idx, active, slope * (k - k[active][0] + 1))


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
    N, p = _dims(n_steps, n_sensors)
    idx = _sensors(sensors, p)
    amplitude = _finite("amplitude", amplitude)
    period = as_positive_float("period", period)
    phase = _finite("phase", phase)
    active = _active(N, start, stop)
    k = np.arange(N) - np.flatnonzero(active)[0]
    return _on_sensors(N, p, idx, active, amplitude * np.sin(2 * np.pi * k / period + phase))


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
    N, p = _dims(n_steps, n_sensors)
    idx = _sensors(sensors, p)
    value = _finite("value", value)
    if value == 0:
        raise InputError("value must be non-zero; got 0 (use no_attack for no attack)")
    active = _active(N, start, stop)
    return _on_sensors(N, p, idx, active, np.full(N, value))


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
    N, p = _dims(n_steps, n_sensors)
    idx = _sensors(sensors, p)
    std = as_positive_float("std", std)
    count = as_int("count", count, low=1, high=idx.size)
    active = _active(N, start, stop)
    gen = as_rng(rng)
    values = np.zeros((N, p))
    mask = np.zeros((N, p), dtype=bool)
    # draw for every step (active or not) so the stream does not depend on the window
    for k in range(N):
        chosen = gen.choice(idx, size=count, replace=False)
        noise = gen.normal(0.0, std, size=count)
        if active[k]:
            values[k, chosen] = noise
            mask[k, chosen] = True
    return Attack(values, mask)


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
    idx = _sensors(sensors, p)
    active = _active(N, start, stop)
    values = np.zeros((N, p))
    mask = np.zeros((N, p), dtype=bool)
    rows = np.flatnonzero(active)
    values[np.ix_(rows, idx)] = rec[np.ix_(rows, idx)]
    mask[np.ix_(rows, idx)] = True
    return Attack(values, mask, mask.copy())


def stealthy(
    system: LTISystem,
    n_steps: int,
    q: int,
    *,
    z: object = None,
    scale: float = 1.0,
    sensors: int | Sequence[int] | None = None,
    rng: object = None,
) -> Attack:
    """Make ``q`` sensors per step agree with the trajectory from ``x0 + z`` instead of ``x0``.

    At step ``k`` the attack is ``e_i(k) = (C A^k z)_i`` on the ``q`` sensors (among ``sensors``)
    where ``|C A^k z|`` is largest, so on its support it equals ``Φ z`` of any window: the attacked
    rows tell a consistent story of a different initial state. Above the correctable bound
    (``q ≥ |supp(Φ z)| / 2``) no decoder can tell the two apart; at the bound it defeats the l1
    decoder on most windows though ``x0`` stays the unique sparsest explanation (see the
    design notes). Known inputs do not change ``e``: both trajectories receive them.

    Parameters
    ----------
    system : LTISystem
    n_steps : int
    q : int
        Sensors attacked per step, ``1 <= q <= len(sensors)``.
    z : array_like, shape (n_states,), optional
        The state offset; default a random direction of norm ``scale``.
    scale : float, optional
        Norm of the random ``z`` (ignored when ``z`` is given).
    sensors : int or sequence of int, optional
        Sensors the attacker may use; default all.
    rng : Generator, int or None
        For the random ``z``.

    Raises
    ------
    InputError
        For a bad system, sizes, ``q``, ``z``, ``scale``, sensors or ``rng``.
    """
    if not isinstance(system, LTISystem):
        raise InputError(f"system must be an LTISystem; got {type(system).__name__}")
    n, p = system.n_states, system.n_sensors
    N = as_int("n_steps", n_steps, low=1)
    idx = np.arange(p) if sensors is None else _sensors(sensors, p)
    q = as_int("q", q, low=1, high=idx.size)
    z = _direction(z, scale, rng, n)
    values = np.zeros((N, p))
    mask = np.zeros((N, p), dtype=bool)
    xz = z.copy()
    for k in range(N):
        out = system.C @ xz  # C A^k z
        top = idx[np.argsort(-np.abs(out[idx]), kind="stable")[:q]]
        values[k, top] = out[top]
        mask[k, top] = True
        xz = system.A @ xz
    return Attack(values, mask)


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
    N, p = _dims(n_steps, n_sensors)
    idx = np.arange(p) if sensors is None else _sensors(sensors, p)
    size = as_int("size", size, low=1, high=idx.size)
    std = as_positive_float("std", std)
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
    values = np.zeros((N, p))
    mask = np.zeros((N, p), dtype=bool)
    for k, c in zip(chosen, counts, strict=True):
        hit = gen.choice(idx, size=c, replace=False)
        values[k, hit] = gen.normal(0.0, std, size=c)
        mask[k, hit] = True
    return Attack(values, mask)


def budget_adversary(
    system: LTISystem,
    n_steps: int,
    budget: int,
    *,
    max_per_step: int | None = None,
    z: object = None,
    scale: float = 1.0,
    sensors: int | Sequence[int] | None = None,
    rng: object = None,
) -> Attack:
    """The coordinated attack on a window budget: ``budget`` entries agree with ``x0 + z``.

    The attacked entries are the ``budget`` entries of ``Φ z`` (over the window, among
    ``sensors``) where ``|Φ z|`` is largest — at most ``max_per_step`` at one step — and there
    ``e = Φ z``: the data then tell the story of ``x0 + z`` on as much of the window's
    ``|Φ z|`` as the budget buys. With ``max_per_step = q`` and ``budget = qT`` this is
    :func:`stealthy`. Inside Theorem 1's budget (``budget ≤ qT``, condition (iii):
    ``|supp(Φz)| > 2qT``) ``x0 + z`` still needs more attacked entries than ``x0``, so ``x0``
    stays the unique sparsest explanation; plain l1 is defeated when the attacked part of
    ``|Φ z|`` outweighs the rest.

    Parameters
    ----------
    system : LTISystem
    n_steps : int
    budget : int
        Attacked entries in the window, ``1 <= budget <= n_steps · len(sensors)``.
    max_per_step : int, optional
        Most attacked sensors at one step; default all of ``sensors``.
    z, scale, sensors, rng
        As for :func:`stealthy`.

    Raises
    ------
    InputError
        For a bad system, sizes, budget, ``max_per_step``, ``z``, ``scale``, sensors or ``rng``,
        or a budget above ``n_steps · max_per_step``.
    """
    if not isinstance(system, LTISystem):
        raise InputError(f"system must be an LTISystem; got {type(system).__name__}")
    n, p = system.n_states, system.n_sensors
    N = as_int("n_steps", n_steps, low=1)
    idx = np.arange(p) if sensors is None else _sensors(sensors, p)
    cap = idx.size if max_per_step is None else as_int(
        "max_per_step", max_per_step, low=1, high=idx.size)
    budget = as_int("budget", budget, low=1, high=N * idx.size)
    if budget > N * cap:
        raise InputError(
            f"budget={budget} exceeds n_steps * max_per_step = {N * cap}; expected at most that"
        )
    z = _direction(z, scale, rng, n)
    out = (system.observability(N) @ z).reshape(N, p)  # Φ z, step by step
    values = np.zeros((N, p))
    mask = np.zeros((N, p), dtype=bool)
    # entries by decreasing |Φz| (stable: ties by step, then sensor), greedily under the cap
    flat = np.argsort(-np.abs(out[:, idx]).ravel(), kind="stable")
    used = np.zeros(N, dtype=int)
    left = budget
    for f in flat:
        k, j = divmod(int(f), idx.size)
        if used[k] < cap:
            used[k] += 1
            mask[k, idx[j]] = True
            values[k, idx[j]] = out[k, idx[j]]
            left -= 1
            if left == 0:
                break
    return Attack(values, mask)


def _direction(z: object, scale: object, rng: object, n: int) -> np.ndarray:
    """The attacker's state offset ``z``: as given (non-zero), else random of norm ``scale``."""
    if z is None:
        scale = as_positive_float("scale", scale)
        v = as_rng(rng).normal(size=n)
        return scale * v / np.linalg.norm(v)
    z = as_array("z", z, 1, (n,), labels=(f"n_states={n}",))
    if not np.any(z):
        raise InputError("z must be non-zero; got the zero vector")
    return z
