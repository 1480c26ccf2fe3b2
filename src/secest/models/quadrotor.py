"""The paper's quadrotor: a 10-state, 3-input discrete model at 40 Hz, with names and limits.

``quadrotor()`` returns a frozen :class:`Quadrotor` holding ``x(k+1) = A0 x(k) + B u(k) + g``;
``measure`` builds the output matrix of a choice of measured states, ``open_loop`` the plant a
design function takes (``secest.design.lqr(quad.open_loop(...), Q=quad.Q, R=quad.R)``) and
``closed_loop`` the ``LTISystem`` of ``A0 + B G`` that the secure estimator works on.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .._validation import InputError, as_array, freeze_arrays
from ..systems import LTISystem

__all__ = ["STATE_NAMES", "INPUT_NAMES", "Quadrotor", "quadrotor"]

STATE_NAMES: tuple[str, ...] = (
    "p_x", "v_x", "theta_x", "omega_x",
    "p_y", "v_y", "theta_y", "omega_y",
    "p_z", "v_z",
)  # fmt: skip
INPUT_NAMES: tuple[str, ...] = ("theta_ref_x", "theta_ref_y", "F")

DT = 0.025  # s (40 Hz)
MASS = 1.3  # kg
THRUST_EFFICIENCY = 0.91
GRAVITY = 9.81  # m/s², z positive down (NED)
MAX_ANGLE = math.radians(35.0)  # angle commands ±35°
MAX_THRUST = 18.0  # N
# LQR weights used with this model (the LBMPC quadrotor code's).
LQR_Q = np.diag([20.0, 1.0, 0.01, 0.01, 20.0, 1.0, 0.01, 0.01, 20.0, 1.0])
LQR_R = 8.0 * np.diag([1.0, 1.0, 0.1])

# One horizontal axis [p, v, θ, ω] driven by the angle command θ_ref (attitude loop included).
_A_AXIS = np.array(
    [
        [1.0, 0.025, 0.0031, 0.0],
        [0.0, 1.0, 0.2453, 0.0],
        [0.0, 0.0, 0.7969, 0.0225],
        [0.0, 0.0, -1.7976, 0.9767],
    ]
)
_B_AXIS = np.array([0.0, 0.0, 0.01, 0.9921])


def measurement_matrix(names: tuple[str, ...], state_names: tuple[str, ...]) -> np.ndarray:
    """Rows of the identity selecting ``names`` among ``state_names`` (in the order given).

    Raises
    ------
    InputError
        If a name is not a state, is repeated, or no name is given.
    """
    if not names:
        raise InputError(f"measure needs at least one state name; expected some of {state_names}")
    C = np.zeros((len(names), len(state_names)))
    for row, name in enumerate(names):
        if not isinstance(name, str) or name not in state_names:
            raise InputError(f"unknown state {name!r}; expected one of {state_names}")
        C[row, state_names.index(name)] = 1.0
    if len(set(names)) != len(names):
        raise InputError(f"measure got repeated state names: {names}")
    return C


@dataclass(frozen=True, slots=True)
class Quadrotor:
    """Linearised quadrotor ``x(k+1) = A0 x(k) + B u(k) + g`` about hover.

    Attributes
    ----------
    A0 : ndarray, shape (10, 10)
        Open-loop state matrix; block-diagonal over the x, y and z axes.
    B : ndarray, shape (10, 3)
        Input matrix for ``u = [theta_ref_x, theta_ref_y, F]``.
    g : ndarray, shape (10,)
        Gravity's effect per step (non-zero on ``p_z``, ``v_z`` only). ``B @ [0, 0, hover_thrust]``
        cancels it.
    dt : float
        Sampling time, 0.025 s.
    state_names, input_names : tuple of str
        ``("p_x", "v_x", "theta_x", "omega_x", "p_y", …, "v_z")`` and
        ``("theta_ref_x", "theta_ref_y", "F")``.
    hover_thrust : float
        ``m g / η = 1.3 · 9.81 / 0.91`` ≈ 14.01 N.
    u_min, u_max : ndarray, shape (3,)
        Input limits: angle commands ±35° (in radians), thrust 0–18 N.
    Q, R : ndarray
        The LQR weights used with this model: ``Q = diag(20, 1, .01, .01, 20, 1, .01, .01, 20, 1)``,
        ``R = 8 diag(1, 1, 0.1)``.

    Notes
    -----
    z is positive down (NED): thrust enters ``v_z`` with a negative sign. The fourth state of a
    horizontal axis is the attitude loop's internal rate state (θ̇ = −8θ + ω in continuous time),
    not the body rate itself.
    """

    A0: np.ndarray
    B: np.ndarray
    g: np.ndarray
    dt: float
    state_names: tuple[str, ...]
    input_names: tuple[str, ...]
    hover_thrust: float
    u_min: np.ndarray
    u_max: np.ndarray
    Q: np.ndarray
    R: np.ndarray

    def __post_init__(self) -> None:
        freeze_arrays(self, "A0", "B", "g", "u_min", "u_max", "Q", "R")

    @property
    def n_states(self) -> int:
        return self.A0.shape[0]

    @property
    def n_inputs(self) -> int:
        return self.B.shape[1]

    @property
    def u_hover(self) -> np.ndarray:
        """The input that holds hover: ``[0, 0, hover_thrust]`` (``B u_hover + g = 0``)."""
        return np.array([0.0, 0.0, self.hover_thrust])

    def measure(self, *state_names: str) -> np.ndarray:
        """Output matrix ``C`` whose rows select the named states, in the order given.

        Examples
        --------
        >>> from secest.models import quadrotor
        >>> quadrotor().measure("p_x", "p_y", "p_z").shape
        (3, 10)

        Raises
        ------
        InputError
            If a name is not one of ``state_names`` or is repeated.
        """
        return measurement_matrix(tuple(state_names), self.state_names)

    def open_loop(self, *sensors: str) -> LTISystem:
        """``LTISystem(A0, C, B)`` measuring ``sensors`` (state names); ``g`` is left out."""
        return self._measured(self.A0, sensors)

    def closed_loop(self, G: object, *sensors: str) -> LTISystem:
        """``LTISystem(A0 + B G, C, B)`` under ``u = G x + u_ext``, measuring ``sensors``.

        ``B`` is kept as the input matrix of any extra, known input ``u_ext`` (e.g. ``-G x_r``
        when tracking a reference); ``g`` is assumed cancelled by the hover thrust.

        Raises
        ------
        InputError
            If ``G`` is not 3×10 and finite, or a sensor name is unknown.
        """
        G = as_array("G", G, 2, (self.n_inputs, self.n_states),
                     labels=(f"n_inputs={self.n_inputs}", f"n_states={self.n_states}"))
        return self._measured(self.A0 + self.B @ G, sensors)

    def _measured(self, A: np.ndarray, sensors: tuple[str, ...]) -> LTISystem:
        """``LTISystem(A, C, B)`` with this model's ``B``, ``dt`` and names, measuring
        ``sensors``."""
        return LTISystem(
            A,
            self.measure(*sensors),
            B=self.B,
            dt=self.dt,
            sensor_names=tuple(sensors),
            state_names=self.state_names,
            input_names=self.input_names,
        )


def quadrotor() -> Quadrotor:
    """The paper's quadrotor model (see :class:`Quadrotor`).

    Examples
    --------
    >>> from secest.models import quadrotor
    >>> quad = quadrotor()
    >>> quad.A0.shape, quad.B.shape, round(quad.hover_thrust, 2)
    ((10, 10), (10, 3), 14.01)
    """
    dt = DT
    A0 = np.zeros((10, 10))
    B = np.zeros((10, 3))
    A0[0:4, 0:4] = _A_AXIS
    A0[4:8, 4:8] = _A_AXIS
    A0[8:10, 8:10] = [[1.0, dt], [0.0, 1.0]]
    B[0:4, 0] = _B_AXIS
    B[4:8, 1] = _B_AXIS
    integrator = np.array([dt**2 / 2, dt])
    B[8:10, 2] = integrator * (-THRUST_EFFICIENCY / MASS)
    g = np.zeros(10)
    g[8:10] = integrator * GRAVITY
    return Quadrotor(
        A0=A0,
        B=B,
        g=g,
        dt=dt,
        state_names=STATE_NAMES,
        input_names=INPUT_NAMES,
        hover_thrust=MASS * GRAVITY / THRUST_EFFICIENCY,
        u_min=np.array([-MAX_ANGLE, -MAX_ANGLE, 0.0]),
        u_max=np.array([MAX_ANGLE, MAX_ANGLE, MAX_THRUST]),
        Q=LQR_Q.copy(),
        R=LQR_R.copy(),
    )
