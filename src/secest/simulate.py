"""Simulation of the paper's two scenarios: receiver-side estimation and closed-loop tracking.

``simulate_receiver`` (man in the middle): the vehicle flies its own, uncorrupted loop and the
attack only reaches the measurements a remote receiver sees, so several estimators can be run on
the same data. ``simulate_tracking`` (GPS spoofing): the vehicle's controller acts on the
estimate, so a bad estimate bends the real path. Both draw all noise up front from ``rng``, so
the same seed gives the same noise whichever estimator runs.
"""

from __future__ import annotations

import types
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from ._validation import InputError, as_array, as_int, as_rng, freeze_arrays
from .attacks import Attack
from .filters import Estimate, FilterTrace, as_covariance
from .systems import LTISystem, as_system, plant_matrices

__all__ = ["FILTER_INPUTS", "Trajectory", "simulate_receiver", "simulate_tracking"]

#: What :func:`simulate_tracking` passes its estimator as ``u`` (see there).
FILTER_INPUTS = ("control", "reference", "none")
#: ``g`` counts as cancelled by the default feed-forward when ``‖B u_ff + g‖ <= GRAVITY_RTOL ‖g‖``.
GRAVITY_RTOL = 1e-9


@dataclass(frozen=True, slots=True)
class Trajectory:
    """A simulated run; time on axis 0, ``N`` steps.

    Attributes
    ----------
    states : ndarray, shape (N, n_states)
        True states ``x(k)``.
    measurements : ndarray, shape (N, n_sensors)
        What the estimators received: ``C x + v`` with the attack applied.
    clean : ndarray, shape (N, n_sensors)
        ``C x + v`` before the attack.
    attack : ndarray, shape (N, n_sensors)
        The additive attack actually applied, ``measurements − clean`` (replayed entries
        included).
    attack_mask : ndarray of bool, shape (N, n_sensors)
        The attack's true support.
    inputs : ndarray, shape (N, n_inputs) or None
        Inputs ``u(k)`` applied to the vehicle (after saturation); None without inputs.
    reference : ndarray, shape (N, n_states) or None
        The reference ``x_r(k)`` (tracking only).
    saturated : ndarray of bool, shape (N, n_inputs) or None
        Inputs clipped by the actuator limits (tracking only).
    process_noise : ndarray, shape (N, n_states)
        ``w(k)``, added to ``x(k+1)``.
    measurement_noise : ndarray, shape (N, n_sensors)
        ``v(k)``.
    estimates : mapping of str to FilterTrace
        Each estimator's trace (ê, flags, x̂ …), read-only.
    """

    states: np.ndarray
    measurements: np.ndarray
    clean: np.ndarray
    attack: np.ndarray
    attack_mask: np.ndarray
    inputs: np.ndarray | None
    reference: np.ndarray | None
    saturated: np.ndarray | None
    process_noise: np.ndarray
    measurement_noise: np.ndarray
    estimates: Mapping[str, FilterTrace]

    def __post_init__(self) -> None:
        freeze_arrays(
            self, "states", "measurements", "clean", "attack", "attack_mask", "inputs",
            "reference", "saturated", "process_noise", "measurement_noise",
        )
        object.__setattr__(self, "estimates", types.MappingProxyType(dict(self.estimates)))

    def __len__(self) -> int:
        return self.states.shape[0]

    @property
    def estimate(self) -> FilterTrace:
        """The only estimator's trace (tracking runs have exactly one).

        Raises
        ------
        InputError
            If the run has no estimator or more than one.
        """
        if len(self.estimates) != 1:
            raise InputError(
                f"estimate needs exactly one estimator; this run has {sorted(self.estimates)}; "
                "use estimates[name]"
            )
        return next(iter(self.estimates.values()))


# -- helpers -----------------------------------------------------------------------------------
def _noise(rng: np.random.Generator, cov: object, size: int, N: int, name: str) -> np.ndarray:
    """``N`` draws of zero-mean Gaussian noise with covariance ``cov`` (PSD; None = none)."""
    if cov is None:
        return np.zeros((N, size))
    M = as_covariance(name, cov, size, definite=False)
    w, V = np.linalg.eigh(M)
    L = V * np.sqrt(np.clip(w, 0.0, None))  # M = L Lᵀ, also for singular M
    return rng.standard_normal((N, size)) @ L.T


def _check_estimator(name: str, est: object) -> None:
    if not callable(getattr(est, "step", None)):
        raise InputError(
            f"estimator {name!r} must have a step(y, u) method; got {type(est).__name__}"
        )


def _step(name: str, est: object, y: np.ndarray, u: np.ndarray | None) -> Estimate:
    out = est.step(y, u)  # type: ignore[attr-defined]
    if not isinstance(out, Estimate):
        raise InputError(
            f"estimator {name!r}.step must return a secest.filters.Estimate; "
            f"got {type(out).__name__}"
        )
    return out


def _check_attack(attack: object, N: int, p: int) -> Attack | None:
    if attack is None:
        return None
    if not isinstance(attack, Attack):
        raise InputError(
            f"attack must be a secest.attacks.Attack or None; got {type(attack).__name__}"
        )
    if attack.values.shape != (N, p):
        raise InputError(
            f"attack has shape {attack.values.shape}; expected (n_steps, n_sensors)={(N, p)}"
        )
    return attack


def _noises(rng: object, process_cov: object, meas_cov: object, n: int, p: int,
            N: int) -> tuple[np.ndarray, np.ndarray]:
    """``(W, V)``: process and measurement noise for ``N`` steps, drawn up front from separate
    child streams of ``rng`` (the same seed gives the same noise whichever estimator runs)."""
    w_rng, v_rng = as_rng(rng).spawn(2)
    return (_noise(w_rng, process_cov, n, N, "process_cov"),
            _noise(v_rng, meas_cov, p, N, "meas_cov"))


def _reset(estimator: object) -> None:
    if callable(getattr(estimator, "reset", None)):
        estimator.reset()  # type: ignore[attr-defined]


def _trajectory(X: np.ndarray, Yc: np.ndarray, Y: np.ndarray, attack: Attack | None,
                W: np.ndarray, V: np.ndarray, steps: Mapping[str, list[Estimate]], *,
                inputs: np.ndarray | None, reference: np.ndarray | None,
                saturated: np.ndarray | None) -> Trajectory:
    """The run's record: the attack as applied (``Y − Yc``), its support, each estimator's
    trace."""
    (N, n), p = X.shape, Y.shape[1]
    return Trajectory(
        states=X,
        measurements=Y,
        clean=Yc,
        attack=Y - Yc,
        attack_mask=np.zeros((N, p), dtype=bool) if attack is None else attack.mask.copy(),
        inputs=inputs,
        reference=reference,
        saturated=saturated,
        process_noise=W,
        measurement_noise=V,
        estimates={name: FilterTrace.from_estimates(s, n, p) for name, s in steps.items()},
    )


def _check_finite(X: np.ndarray, Yc: np.ndarray, x0: np.ndarray, first: int = 0) -> None:
    """InputError at the first step whose state or output left the float range (a large
    ``x0``, an unstable loop over many steps), rather than infinities in the result; ``X`` and
    ``Yc`` are the steps from ``first`` on."""
    bad = ~(np.isfinite(X).all(axis=1) & np.isfinite(Yc).all(axis=1))
    if bad.any():
        k = first + int(np.flatnonzero(bad)[0])
        raise InputError(
            f"the simulated state overflows float64 at step {k} (max |x(0)| = "
            f"{float(np.abs(x0).max()):.3g}); expected a run whose states and outputs stay "
            "finite: a smaller x0, fewer steps or a stable loop"
        )


def _measure(C, x, v, attack: Attack | None, k: int):
    clean = C @ x + v  # y = C x + v
    y = clean if attack is None else attack._apply(clean, k)  # clean: made here
    return clean, y


def _limits(name: str, value: object, m: int, fill: float) -> np.ndarray:
    if value is None:
        return np.full(m, fill)
    if np.ndim(value) == 0:  # type: ignore[arg-type]
        value = np.full(m, as_array(name, [value], 1)[0])
    return as_array(name, value, 1, (m,), labels=(f"n_inputs={m}",))


# -- receiver side (MITM) ------------------------------------------------------------------------
def simulate_receiver(
    system: LTISystem,
    x0: object,
    n_steps: int,
    *,
    estimators: Mapping[str, object] | None = None,
    process_cov: object = None,
    meas_cov: object = None,
    attack: Attack | None = None,
    inputs: object = None,
    rng: object = None,
) -> Trajectory:
    """Simulate a vehicle on its own loop while an attacker corrupts the link to a receiver.

    ``x(k+1) = A x(k) + B u(k) + w(k)`` (``A`` the closed loop, ``u`` optional known inputs) is
    unaffected by the attack; the receiver sees ``y(k) = C x(k) + v(k) + e(k)`` and every
    estimator is stepped with ``(y(k), u(k−1))`` on the same data.

    Parameters
    ----------
    system : LTISystem or python-control StateSpace
        The vehicle's loop ``(A, C, B)``.
    x0 : array_like, shape (n_states,)
        Initial state.
    n_steps : int
        ``N``, the number of measurements.
    estimators : mapping of str to estimator, optional
        Objects with ``step(y, u) -> Estimate`` (any filter of :mod:`secest.filters`); each is
        ``reset()`` (when it has that method) before the run.
    process_cov, meas_cov : array_like, optional
        Covariances of ``w`` (n_states) and ``v`` (n_sensors): matrix, diagonal or scalar;
        default no noise.
    attack : Attack, optional
        Of shape (n_steps, n_sensors).
    inputs : array_like, shape (n_steps, n_inputs), optional
        Known inputs ``u(k)``; needs ``B``.
    rng : Generator, int or None
        Seeds the noise (process and measurement noise use separate child streams).

    Returns
    -------
    Trajectory

    Raises
    ------
    InputError
        For a bad system, state, size, covariance, attack, inputs, estimator or ``rng``.
    """
    system = as_system(system)
    n, p, m = system.n_states, system.n_sensors, system.n_inputs
    N = as_int("n_steps", n_steps, low=1)
    x = as_array("x0", x0, 1, (n,), labels=(f"n_states={n}",))
    if inputs is not None:
        if m == 0:
            raise InputError("inputs were given but the system has no input matrix B")
        U = as_array("inputs", inputs, 2, (N, m), labels=(f"n_steps={N}", f"n_inputs={m}"))
    else:
        U = None
    attack = _check_attack(attack, N, p)
    estimators = dict(estimators or {})
    for name, est in estimators.items():
        _check_estimator(name, est)
    W, V = _noises(rng, process_cov, meas_cov, n, p, N)
    for est in estimators.values():
        _reset(est)

    # the attack does not reach the loop: the whole run first, the attack applied once, then
    # every estimator over the same measurements
    X = np.empty((N, n))
    Yc = np.empty((N, p))
    with np.errstate(over="ignore", invalid="ignore"):  # checked below, as one error
        for k in range(N):
            X[k] = x
            Yc[k] = system.C @ x + V[k]  # y = C x + v
            x = system.A @ x + W[k]  # x(k+1) = A x(k) + B u(k) + w(k)
            if U is not None:
                x = x + system.B @ U[k]
    _check_finite(X, Yc, X[0])
    Y = Yc.copy() if attack is None else attack._apply(Yc)  # Yc: checked just above
    steps: dict[str, list[Estimate]] = {name: [] for name in estimators}
    for k in range(N):
        u_prev = None if U is None or k == 0 else U[k - 1]
        for name, est in estimators.items():
            steps[name].append(_step(name, est, Y[k], u_prev))
    return _trajectory(X, Yc, Y, attack, W, V, steps,
                       inputs=None if U is None else U.copy(), reference=None, saturated=None)


# -- closed loop (GPS spoofing) ------------------------------------------------------------------
def simulate_tracking(
    A0: object,
    B: object = None,
    C: object = None,
    G: object = None,
    estimator: object = None,
    reference: object = None,
    x0: object = None,
    *,
    g: object = None,
    u_ff: object = None,
    u_min: object = None,
    u_max: object = None,
    process_cov: object = None,
    meas_cov: object = None,
    attack: Attack | None = None,
    filter_input: str = "control",
    name: str = "estimate",
    rng: object = None,
) -> Trajectory:
    """Simulate LQG reference tracking on the estimate: ``u = u_ff + G (x̂ − x_r)``, saturated.

    At each step ``k``: ``y(k) = C x(k) + v(k)`` is attacked, the estimator turns it into
    ``x̂(k|k)``, the controller applies ``u(k) = clip(u_ff + G (x̂(k|k) − x_r(k)), u_min, u_max)``
    and the vehicle moves ``x(k+1) = A0 x(k) + B u(k) + g + w(k)``.

    Parameters
    ----------
    A0 : array_like, shape (n, n), or LTISystem or python-control StateSpace
        Open-loop dynamics; a system brings its ``B`` and ``C`` (give the other arguments by
        keyword: ``simulate_tracking(plant, G=G, estimator=kf, reference=Xr, x0=x0)``).
    B : array_like, shape (n, m)
        Inputs.
    C : array_like, shape (p, n)
        Sensors (the estimator's ``C`` should match).
    G : array_like, shape (m, n)
        Feedback gain with ``A0 + B G`` stable (``G = −K`` for an LQR gain ``K``).
    estimator : object
        Anything with ``step(y, u) -> Estimate`` (a filter of :mod:`secest.filters`); it is
        ``reset()`` before the run when it has that method.
    reference : array_like, shape (N, n)
        ``x_r(k)``; its length sets the number of steps.
    x0 : array_like, shape (n,)
        True initial state (the estimator's prior is its own).
    g : array_like, shape (n,), optional
        Constant term of the dynamics (gravity); default none.
    u_ff : array_like, shape (m,) or (N, m), optional
        Feed-forward input. Default: the ``u`` with ``B u_ff = −g`` (hover thrust for a
        quadrotor), or zero without ``g``.
    u_min, u_max : float or array_like of shape (m,), optional
        Actuator limits; default unbounded.
    process_cov, meas_cov : array_like, optional
        Covariances of ``w`` and ``v`` (matrix, diagonal or scalar); default no noise.
    attack : Attack, optional
        Of shape (N, p).
    filter_input : {"control", "reference", "none"}
        What the estimator gets as ``u`` at step ``k``:

        - ``"control"``: ``u(k−1) − u_ff``, the applied (saturated) input less the feed-forward,
          for an open-loop model ``LTISystem(A0, C, B)``; exact when ``B u_ff + g = 0``.
        - ``"reference"``: ``−G x_r(k−1)``, for the paper's closed-loop model
          ``LTISystem(A0 + B G, C, B)`` (what ``Quadrotor.closed_loop(G, …)`` builds), which
          treats ``B G (x̂ − x)`` and saturation as noise.
        - ``"none"``: nothing, for an autonomous model.
    name : str
        Key of the estimator's trace in ``Trajectory.estimates``.
    rng : Generator, int or None
        Seeds the noise (separate child streams for process and measurement noise).

    Returns
    -------
    Trajectory

    Raises
    ------
    InputError
        For mismatched or non-finite matrices, bad limits (``u_min > u_max``), ``g`` not in the
        range of ``B`` when ``u_ff`` is defaulted, a bad ``filter_input``, attack, estimator or
        ``rng``.
    """
    A0, B, C = plant_matrices(A0, B, C, need_C=True, a_name="A0",
                              after="G, estimator, reference, x0")
    (n, m), p = B.shape, C.shape[0]
    for arg, value in (("G", G), ("estimator", estimator), ("reference", reference),
                       ("x0", x0)):
        if value is None:
            raise InputError(f"{arg} is required; got None")
    G = as_array("G", G, 2, (m, n), labels=(f"n_inputs={m}", f"n_states={n}"))
    Xr = as_array("reference", reference, 2, (None, n), labels=(None, f"n_states={n}"))
    N = Xr.shape[0]
    if N == 0:
        raise InputError("reference has 0 rows; expected at least one step")
    x = as_array("x0", x0, 1, (n,), labels=(f"n_states={n}",))
    gv = np.zeros(n) if g is None else as_array("g", g, 1, (n,), labels=(f"n_states={n}",))
    if u_ff is None:
        Uff = np.zeros((N, m))
        if g is not None and np.any(gv):
            sol = np.linalg.lstsq(B, -gv, rcond=None)[0]  # B u_ff = −g
            resid = float(np.linalg.norm(B @ sol + gv))
            if resid > GRAVITY_RTOL * float(np.linalg.norm(gv)):
                raise InputError(
                    f"g is not in the range of B (residual {resid:.3g}); pass u_ff explicitly"
                )
            Uff[:] = sol
    elif np.ndim(u_ff) == 1:  # type: ignore[arg-type]
        Uff = np.tile(as_array("u_ff", u_ff, 1, (m,), labels=(f"n_inputs={m}",)), (N, 1))
    else:
        Uff = as_array("u_ff", u_ff, 2, (N, m), labels=(f"n_steps={N}", f"n_inputs={m}"))
    lo = _limits("u_min", u_min, m, -np.inf)
    hi = _limits("u_max", u_max, m, np.inf)
    if np.any(lo > hi):
        raise InputError(f"u_min must not exceed u_max; got u_min={lo}, u_max={hi}")
    if filter_input not in FILTER_INPUTS:
        raise InputError(f"filter_input must be one of {list(FILTER_INPUTS)}; got {filter_input!r}")
    attack = _check_attack(attack, N, p)
    _check_estimator(name, estimator)
    W, V = _noises(rng, process_cov, meas_cov, n, p, N)
    _reset(estimator)

    X = np.empty((N, n))
    Yc = np.empty((N, p))
    Y = np.empty((N, p))
    U = np.empty((N, m))
    sat = np.zeros((N, m), dtype=bool)
    steps: list[Estimate] = []
    u_filter = None
    for k in range(N):
        X[k] = x
        with np.errstate(over="ignore", invalid="ignore"):  # checked here, as one error
            Yc[k], Y[k] = _measure(C, x, V[k], attack, k)
        _check_finite(X[k : k + 1], Yc[k : k + 1], X[0], first=k)
        est = _step(name, estimator, Y[k], u_filter)
        steps.append(est)
        u_raw = Uff[k] + G @ (est.x - Xr[k])  # u = u_ff + G (x̂ − x_r)
        U[k] = np.clip(u_raw, lo, hi)
        sat[k] = U[k] != u_raw
        with np.errstate(over="ignore", invalid="ignore"):
            x = A0 @ x + B @ U[k] + gv + W[k]  # x(k+1) = A0 x + B u + g + w
        if filter_input == "control":
            u_filter = U[k] - Uff[k]
        elif filter_input == "reference":
            u_filter = -(G @ Xr[k])  # x(k+1) = (A0 + B G) x + B (−G x_r) + B G (x̂ − x)
    # the Trajectory freezes the reference: a copy, not the caller's array
    return _trajectory(X, Yc, Y, attack, W, V, {name: steps},
                       inputs=U, reference=Xr.copy(), saturated=sat)
