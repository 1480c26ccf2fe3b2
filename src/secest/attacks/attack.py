"""The attack record: values on the entries the attacker controls, the mask of those entries
(the true support) and the entries replaced outright; attacks compose with ``+``."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .._validation import InputError, as_array, as_int, freeze_arrays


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
            return self._apply(as_array("Y", Y, 2, (N, p), allow_nan=True, labels=labels))
        k = as_int("k", k, low=0, high=N - 1)
        y = as_array("y", Y, 1, (p,), allow_nan=True, labels=(f"n_sensors={p}",))
        return self._apply(y, k)

    def _apply(self, Y: np.ndarray, k: int | None = None) -> np.ndarray:
        """:meth:`apply` on checked measurements (a simulation's, checked where it made them)."""
        if k is None:
            return np.where(self.replaced, self.values, Y + self.values)
        return np.where(self.replaced[k], self.values[k], Y + self.values[k])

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
