"""Linear time-invariant systems and the stacked matrices of a decoding window.

``LTISystem`` is the one system type of secest: frozen, validated, with read-only arrays. It
builds the stacked observability matrix Φ = [C; CA; …; CA^(T-1)] of a window and the response
of the outputs to known inputs, which every decoder subtracts before decoding.
:func:`as_system` is the one place a python-control ``StateSpace`` becomes an ``LTISystem``.
"""

from __future__ import annotations

import re
from dataclasses import KW_ONLY, dataclass, field

import numpy as np

from ._validation import InputError, as_array, as_int, as_names, as_positive_float, freeze_arrays

__all__ = ["LTISystem", "Propagator", "as_system", "is_system", "plant_matrices"]


@dataclass(frozen=True, slots=True)
class LTISystem:
    """Discrete-time LTI system ``x(k+1) = A x(k) + B u(k)``, ``y(k) = C x(k)``.

    Parameters
    ----------
    A : array_like, shape (n_states, n_states)
        State matrix.
    C : array_like, shape (n_sensors, n_states)
        Output matrix; one row per sensor.
    B : array_like, shape (n_states, n_inputs), optional
        Input matrix. ``None`` means an autonomous system (no known inputs).
    dt : float, optional
        Sampling time in seconds (metadata; the model is already discrete).
    sensor_names, state_names, input_names : sequence of str, optional
        Names used in reports and plots; default ``y0, y1, …`` / ``x0, …`` / ``u0, …``.

    Raises
    ------
    InputError
        If a matrix has the wrong shape or non-finite entries, or ``dt`` is not positive.

    Examples
    --------
    >>> import numpy as np, secest
    >>> sys = secest.LTISystem(np.diag([0.5, 0.9]), np.ones((3, 2)))
    >>> sys.n_states, sys.n_sensors, sys.observability(4).shape
    (2, 3, (12, 2))
    """

    A: np.ndarray
    C: np.ndarray
    _: KW_ONLY  # B and dt by keyword, as python-control users expect: LTISystem(A, C, B=B)
    B: np.ndarray | None = None
    dt: float | None = None
    sensor_names: tuple[str, ...] | None = field(default=None)
    state_names: tuple[str, ...] | None = field(default=None)
    input_names: tuple[str, ...] | None = field(default=None)

    def __post_init__(self) -> None:
        A = as_array("A", self.A, 2)
        if A.shape[0] != A.shape[1] or A.shape[0] == 0:
            raise InputError(f"A must be a non-empty square matrix; got shape {A.shape}")
        n = A.shape[0]
        C = as_array("C", self.C, 2, (None, n), labels=(None, f"n_states={n}"))
        if C.shape[0] == 0:
            raise InputError("C must have at least one row (sensor); got 0 rows")
        object.__setattr__(self, "A", A.copy())  # own the data: the caller keeps theirs
        object.__setattr__(self, "C", C.copy())
        if self.B is not None:
            B = as_array("B", self.B, 2, (n, None), labels=(f"n_states={n}", None))
            object.__setattr__(self, "B", B.copy())
        if self.dt is not None:
            object.__setattr__(self, "dt", as_positive_float("dt", self.dt))
        object.__setattr__(
            self, "sensor_names", as_names("sensor_names", self.sensor_names, C.shape[0], "y")
        )
        object.__setattr__(self, "state_names", as_names("state_names", self.state_names, n, "x"))
        m = 0 if self.B is None else self.B.shape[1]
        object.__setattr__(self, "input_names", as_names("input_names", self.input_names, m, "u"))
        freeze_arrays(self, "A", "C", "B")

    @property
    def n_states(self) -> int:
        return self.A.shape[0]

    @property
    def n_sensors(self) -> int:
        return self.C.shape[0]

    @property
    def n_inputs(self) -> int:
        return 0 if self.B is None else self.B.shape[1]

    def observability(self, horizon: int) -> np.ndarray:
        """Stacked observability matrix Φ of a window of ``horizon`` steps.

        Returns
        -------
        Phi : ndarray, shape (horizon * n_sensors, n_states)
            Rows ``k*p … k*p+p-1`` are ``C A^k``, so ``Phi @ x0`` flattened row-major is the
            window's noise-free output ``Y`` of shape (horizon, n_sensors).

        Raises
        ------
        InputError
            If an entry of ``C A^k`` exceeds the float range (a fast-growing ``A`` over a long
            window), rather than a Φ holding infinities.
        """
        T = as_int("horizon", horizon, low=1)
        p, n = self.C.shape
        Phi = np.empty((T * p, n))
        block = self.C.copy()
        with np.errstate(over="ignore", invalid="ignore"):
            for k in range(T):
                Phi[k * p : (k + 1) * p] = block
                if k + 1 < T:  # C A^T is not part of the window
                    block = block @ self.A  # C A^(k+1)
        if not np.isfinite(Phi).all():
            k = int(np.flatnonzero(~np.isfinite(Phi).all(axis=1))[0]) // p
            raise InputError(
                f"C A^{k} overflows float64 (A's largest |eigenvalue| is "
                f"{np.abs(np.linalg.eigvals(self.A)).max():.3g}); expected a horizon={T} window "
                "whose outputs stay finite: rescale the model or shorten the window"
            )
        return Phi

    def propagator(self, steps: int) -> Propagator:
        """The map that carries ``x(0)`` to ``x(steps)`` under known inputs, prepared once.

        The one place that carries a window's ``x0`` to its last step (``steps = T − 1``) or
        one step on (``steps = 1``): ``x(s) = Aˢ x(0) + Σ_{j<s} A^(s−1−j) B u(j)``.

        Examples
        --------
        >>> import numpy as np, secest
        >>> sys = secest.LTISystem(np.diag([0.5, 2.0]), np.eye(2))
        >>> sys.propagator(3)(np.ones(2)).tolist()
        [0.125, 8.0]
        """
        s = as_int("steps", steps, low=0)
        n, m = self.n_states, self.n_inputs
        power = np.eye(n)
        inputs = np.zeros((n, s * m)) if m else None
        for j in range(s - 1, -1, -1):  # column block j is A^(s-1-j) B
            if inputs is not None:
                inputs[:, j * m : (j + 1) * m] = power @ self.B
            power = power @ self.A
        return Propagator(steps=s, power=power, inputs=inputs)

    def forced_response(self, U: object) -> np.ndarray:
        """Output response to known inputs from a zero initial state.

        Parameters
        ----------
        U : array_like, shape (T, n_inputs)
            Row ``k`` is ``u(k)``. ``y(k)`` depends on ``u(0) … u(k-1)``, so the last row only
            matters for the next window.

        Returns
        -------
        ndarray, shape (T, n_sensors)
            ``Γ U``: row ``k`` is ``Σ_{j<k} C A^(k-1-j) B u(j)``.
        """
        if self.B is None:
            raise InputError("U was given but the system has no input matrix B; pass U=None")
        m = self.B.shape[1]
        U = as_array("U", U, 2, (None, m), labels=(None, f"n_inputs={m}"))
        T = U.shape[0]
        out = np.empty((T, self.n_sensors))
        x = np.zeros(self.n_states)
        for k in range(T):
            out[k] = self.C @ x  # y(k) = C x(k)
            x = self.A @ x + self.B @ U[k]  # x(k+1) = A x(k) + B u(k)
        return out

    def forced_response_many(self, Us: np.ndarray) -> np.ndarray:
        """Vectorised :meth:`forced_response` for ``Us`` of shape (N, T, n_inputs)."""
        if self.B is None:
            raise InputError("Us was given but the system has no input matrix B; pass Us=None")
        m = self.B.shape[1]
        Us = as_array("Us", Us, 3, (None, None, m), labels=(None, None, f"n_inputs={m}"))
        N, T, _ = Us.shape
        out = np.empty((N, T, self.n_sensors))
        X = np.zeros((N, self.n_states))
        for k in range(T):
            out[:, k] = X @ self.C.T
            X = X @ self.A.T + Us[:, k] @ self.B.T
        return out

    def with_sensors(self, rows: object) -> LTISystem:
        """The same system measured only by the sensors ``rows`` (indices or names)."""
        idx = []
        for r in rows:  # type: ignore[union-attr]
            if isinstance(r, str):
                if r not in self.sensor_names:  # type: ignore[operator]
                    raise InputError(f"rows names unknown sensor {r!r}; known: {self.sensor_names}")
                idx.append(self.sensor_names.index(r))  # type: ignore[union-attr]
            else:
                idx.append(as_int("rows entry", r, low=0, high=self.n_sensors - 1))
        return LTISystem(
            self.A,
            self.C[idx],
            B=self.B,
            dt=self.dt,
            sensor_names=tuple(self.sensor_names[i] for i in idx),  # type: ignore[index]
            state_names=self.state_names,
            input_names=self.input_names,
        )

    @classmethod
    def from_statespace(cls, ss: object, *, sensor_names=None, state_names=None) -> LTISystem:
        """Build from a python-control ``StateSpace`` (discrete time; D must be zero).

        Names not given come from the ``StateSpace``'s output, state and input labels, unless
        they are python-control's defaults (``y[0]``, ``x[0]``, ``u[0]``, …), which become
        secest's (``y0``, ``x0``, ``u0``, …).

        Raises
        ------
        InputError
            If ``ss`` is continuous-time or has a non-zero feedthrough ``D``.
        """
        try:
            A, B, C, D = (np.asarray(getattr(ss, k)) for k in ("A", "B", "C", "D"))
        except AttributeError as err:
            raise InputError(
                f"ss must be a python-control StateSpace; got {type(ss).__name__}"
            ) from err
        dt = getattr(ss, "dt", None)
        if dt is None or dt is False or dt == 0:
            raise InputError(f"ss must be discrete-time (dt > 0 or True); got dt={dt!r}")
        D = as_array("D", D, D.ndim) if D.size else D
        if np.any(D != 0):
            raise InputError("ss has a non-zero feedthrough D; secest models y = C x only")
        return cls(
            A,
            C,
            B=B if B.size else None,
            dt=None if dt is True else float(dt),
            sensor_names=sensor_names or _labels(ss, "output_labels", "y"),
            state_names=state_names or _labels(ss, "state_labels", "x"),
            input_names=_labels(ss, "input_labels", "u") if B.size else None,
        )

    def to_statespace(self):
        """This system as a discrete-time python-control ``StateSpace`` (``D = 0``).

        Sampling time ``dt`` (``True``, python-control's "discrete, unspecified", when ``dt`` is
        None) and the sensor, state and input names carry over. python-control cannot hold a
        system without inputs: an autonomous system gets one input column of zeros, named
        ``"none"``. The gain convention differs: secest applies ``u = G x``, python-control's
        ``lqr``/``dlqr``/``place`` return ``K`` for ``u = −K x``, so ``K = −G``.

        Raises
        ------
        ImportError
            If python-control is not installed (``pip install 'secest[control]'``).

        Examples
        --------
        >>> import numpy as np, secest
        >>> ss = secest.LTISystem(np.diag([0.5, 0.9]), np.eye(2), dt=0.1).to_statespace()
        >>> ss.dt, ss.output_labels
        (0.1, ['y0', 'y1'])
        """
        try:
            import control
        except ImportError as err:
            raise ImportError(
                "LTISystem.to_statespace needs python-control: pip install 'secest[control]'"
            ) from err
        if self.B is None:
            B, inputs = np.zeros((self.n_states, 1)), ["none"]
        else:
            B, inputs = self.B, list(self.input_names)  # type: ignore[arg-type]
        return control.ss(
            self.A, B, self.C, np.zeros((self.n_sensors, B.shape[1])),
            True if self.dt is None else self.dt,
            inputs=inputs, outputs=list(self.sensor_names),  # type: ignore[arg-type]
            states=list(self.state_names),  # type: ignore[arg-type]
        )


_DEFAULT_LABEL = re.compile(r"^[a-z]+\[\d+\]$")  # python-control's y[0], x[0], u[0]


def _labels(ss: object, attr: str, prefix: str) -> tuple[str, ...] | None:
    """``ss``'s labels ``attr`` unless absent or python-control's defaults."""
    labels = getattr(ss, attr, None)
    if not labels or all(isinstance(v, str) and _DEFAULT_LABEL.match(v) for v in labels):
        return None
    return tuple(labels)


def is_system(obj: object) -> bool:
    """Whether ``obj`` is a system :func:`as_system` accepts (an ``LTISystem``, or anything with
    python-control's ``A``, ``B``, ``C``, ``D`` attributes) rather than an array."""
    if isinstance(obj, LTISystem):
        return True
    return not isinstance(obj, np.ndarray) and all(hasattr(obj, k) for k in ("A", "B", "C", "D"))


def as_system(obj: object, name: str = "system") -> LTISystem:
    """``obj`` as an :class:`LTISystem`: itself, or a python-control ``StateSpace`` converted by
    :meth:`LTISystem.from_statespace`. The one coercion every public function taking a system
    uses (design and simulation functions also take arrays: they ask :func:`is_system` first).

    Raises
    ------
    InputError
        If ``obj`` is neither, naming ``name``; or for a StateSpace ``from_statespace`` refuses.

    Examples
    --------
    >>> import numpy as np, secest
    >>> from secest.systems import as_system
    >>> sys = secest.LTISystem(np.eye(2), np.eye(2))
    >>> as_system(sys) is sys
    True
    """
    if isinstance(obj, LTISystem):
        return obj
    if is_system(obj):
        return LTISystem.from_statespace(obj)
    raise InputError(
        f"{name} must be an LTISystem or a python-control StateSpace; got {type(obj).__name__}"
    )


def plant_matrices(A: object, B: object, C: object = None, *, need_C: bool = False,
                   after: str = "Q, R",
                   a_name: str = "A") -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """Checked ``(A, B, C)`` from arrays or from a system given as ``A``: the one coercion of
    a plant for the functions that take either (design, closed-loop simulation).

    With a system, ``B`` and ``C`` come from it and must not be given again (the other arguments
    ``after`` are then passed by keyword). ``C`` is checked when given or ``need_C``. ``a_name``
    is the state matrix's name in messages (``A0`` for an open loop).

    Raises
    ------
    InputError
        If a matrix has the wrong shape or is not finite, a system has no ``B``, or ``B``/``C``
        are given beside a system.
    """
    system = as_system(A) if is_system(A) else None
    if system is not None:
        if B is not None or C is not None:
            raise InputError(
                f"B and C come from the system given as the first argument; got them again "
                f"(pass {after} by keyword)"
            )
        if system.B is None:
            raise InputError(
                "the system has no input matrix B; expected one (LTISystem(A, C, B=B))"
            )
        A, B, C = system.A, system.B, system.C
    A = as_array(a_name, A, 2)
    if A.shape[0] != A.shape[1] or A.shape[0] == 0:
        raise InputError(f"{a_name} must be a non-empty square matrix; got shape {A.shape}")
    n = A.shape[0]
    if B is None:
        raise InputError("B is required (the input matrix, shape (n_states, n_inputs)); got None")
    B = as_array("B", B, 2, (n, None), labels=(f"n_states={n}", None))
    if B.shape[1] == 0:
        raise InputError("B must have at least one column (input); got 0 columns")
    if C is None:
        if need_C:
            raise InputError("C is required (the sensors, shape (n_sensors, n_states)); got None")
        return A, B, None
    C = as_array("C", C, 2, (None, n), labels=(None, f"n_states={n}"))
    if C.shape[0] == 0:
        raise InputError("C must have at least one row (sensor); got 0 rows")
    return A, B, C


@dataclass(frozen=True, slots=True)
class Propagator:
    """``x(steps)`` from ``x(0)`` and the inputs ``u(0) … u(steps−1)``; see
    :meth:`LTISystem.propagator`.

    Attributes
    ----------
    steps : int
    power : ndarray, shape (n_states, n_states)
        ``A^steps``.
    inputs : ndarray, shape (n_states, steps * n_inputs) or None
        ``[A^(steps−1) B, …, A B, B]``; None without ``B``.
    """

    steps: int
    power: np.ndarray
    inputs: np.ndarray | None

    def __post_init__(self) -> None:
        freeze_arrays(self, "power", "inputs")

    def __call__(self, x0: np.ndarray, U: np.ndarray | None = None) -> np.ndarray:
        """``Aˢ x0 + Σ_j A^(s−1−j) B u(j)``; ``U`` of shape (≥ steps, n_inputs), rows past
        ``steps`` unused; ``x0`` of shape (n_states,) or (N, n_states), with ``U`` then of
        shape (≥ steps, n_inputs) or (N, ≥ steps, n_inputs). Not validated (an inner loop's
        helper; callers validate once)."""
        x = x0 @ self.power.T  # x(s) = Aˢ x(0) ...
        if U is not None and self.inputs is not None and self.steps:
            used = U[..., : self.steps, :]  # ... + Σ A^(s−1−j) B u(j)
            x = x + used.reshape(*used.shape[:-2], -1) @ self.inputs.T
        return x
