"""Vehicle models: linearised plants with their names, limits and measurement helpers.

``quadrotor()`` is the UAV of the paper (numbers from the public LBMPC quadrotor code).
"""

from .quadrotor import STATE_NAMES, Quadrotor, quadrotor

__all__ = ["STATE_NAMES", "Quadrotor", "quadrotor"]
