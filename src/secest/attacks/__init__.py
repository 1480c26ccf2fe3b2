"""Attack signals with their true support: ramp, sinusoid, bias, random-sensor noise, replay,
a stealthy attack in the range of Φ, bursts, and the coordinated attack on a window budget.

Every generator returns an :class:`Attack` of shape ``(N, p)`` (time on axis 0): the values and
the mask of entries the attacker controls. Attacks compose with ``a + b`` or :func:`combine`;
random ones take ``rng`` (a Generator, an int seed or None).

Modules: :mod:`.attack` (the ``Attack`` record and ``combine``), :mod:`.signals` (signals on
chosen sensors, independent of the system), :mod:`.adversaries` (attacks built from the system
to agree with another initial state); ``_support`` checks the sensors and steps they act on.
"""

from ._support import MAX_ATTACK
from .adversaries import budget_adversary, stealthy
from .attack import Attack, combine
from .signals import bias, burst, gaussian_noise, no_attack, ramp, replay, sinusoid

__all__ = [
    "MAX_ATTACK",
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
