"""``SecureDecoder``: the public front end over every decoding method.

It validates the window, subtracts the known-input response, drops missing (NaN) entries from
the program, brings the data to unit scale, hands the residual to the chosen method, and turns
the method's answer into a frozen :class:`DecodeResult` (one function, :meth:`result`; batches
in :meth:`_batch_result`) with the attacked entries flagged and the decoded state carried to the
window's newest step (``x_end``, with the one map :attr:`SecureDecoder.window_end`: no caller
carries ``x0`` itself).
"""

from __future__ import annotations

import dataclasses
import threading

import numpy as np

from .._packed import pack
from .._validation import InputError, as_array, as_float, as_int
from ..systems import LTISystem, as_system
from ._numba_layout import FIG_GAP, FIG_OBJECTIVE, answer_layout
from .base import (
    METHODS,
    RESCALE_EXP,
    BatchSolution,
    Guess,
    Method,
    Solution,
    StepAnswer,
    Window,
)
from .result import (
    SUCCESS_STATUSES,
    BatchDecodeResult,
    DecodeResult,
    DecodeStatus,
    PackedDecodeResult,
)

__all__ = ["SecureDecoder", "DEFAULT_METHOD", "ATTACK_RTOL"]

#: Default method: the fastest exact one available.
DEFAULT_METHOD = "fast"
#: Default threshold for ``attacked``: ``|Ê| > ATTACK_RTOL · ‖Y − ΓU‖∞`` of the window.
ATTACK_RTOL = 1e-6
_MASK_CACHE_SIZE = 32
#: guards every decoder's mask cache while it evicts and inserts (a decoder shared by threads:
#: the oldest key read by one thread could be popped by another; a module lock pickles)
_MASK_LOCK = threading.Lock()
_TINY = np.finfo(float).tiny
#: ``x_end`` is computed without an overflow guard while ``max|x0| · max row sum |A^(T−1)|``
#: stays below this (no partial sum can then overflow; the guard costs more than the product)
_SAFE = 2.0**1000


def _unobservable(n: int, rows: int) -> Solution:
    return Solution(
        x0=np.full(n, np.nan), status=DecodeStatus.UNOBSERVABLE,
        message="the observed entries do not determine x0: rank(Phi) < n_states",
        path="none", attack=np.zeros(rows),
    )


def _zero_window(n: int, rows: int) -> Solution:
    """``r = 0``: ``x0 = 0`` fits every row, the unique optimum of every method's program."""
    return Solution(
        x0=np.zeros(n), status=DecodeStatus.OPTIMAL, path="zero-window",
        message="all-zero window: x0 = 0 fits every row exactly (no attack)",
        attack=np.zeros(rows), gap=0.0, fitted=rows, objective=0.0,
    )


def _on_scale(guess: Guess | None, s: float) -> Guess | None:
    """``guess`` without the predicted states that are not on the data's scale ``s`` (a
    stream whose data jumped by many orders of magnitude): larger than ``2**RESCALE_EXP · s``
    they would only overflow, never steer."""
    if guess is None:
        return None
    limit = s * 2.0**RESCALE_EXP  # a Python float: inf, not a warning, beyond 1e308

    def keep(g):
        return bool(np.abs(g).max(initial=0.0) <= limit)

    x0, x_alt = (g if g is not None and keep(g) else None for g in (guess.x0, guess.x_alt))
    if x0 is guess.x0 and x_alt is guess.x_alt:
        return guess
    return Guess(x0, x_alt, guess.basis)


def _scaled(sol: Solution, e: int) -> Solution:
    """``sol`` for data ``2**e`` times larger (exact: a power of two)."""
    with np.errstate(over="ignore"):  # ‖Ê‖₁ of data near 1e308 may be infinite: say so
        return dataclasses.replace(
            sol, x0=np.ldexp(sol.x0, e),
            attack=None if sol.attack is None else np.ldexp(sol.attack, e),
            objective=float(np.ldexp(sol.objective, e)),
        )


def _l1_rows(E: np.ndarray) -> np.ndarray:
    """``‖E_i‖₁`` per row (infinite, not a warning, where data near 1e308 overflow the sum)."""
    with np.errstate(over="ignore"):
        return np.abs(E).sum(axis=1)


class SecureDecoder:
    """Decode windows of ``horizon`` steps of a system whose sensors may be attacked.

    Parameters
    ----------
    system : LTISystem
    horizon : int
        Window length ``T``; Φ (``T·p × n``) must have rank ``n``.
    method : str
        ``"qr-lp"`` (the paper's QR form), ``"lad"`` (the same optimum via LAD regression), or any
        other name in ``secest.decoders.METHODS``. Default: the fastest exact method.
    attack_tol : float, optional
        Absolute threshold above which an entry of ``Ê`` is flagged ``attacked``. Default
        ``ATTACK_RTOL`` times the window's largest ``|Y − ΓU|``; with measurement noise pass a few
        noise standard deviations.
    **options
        Method-specific options (see the method's class).

    Raises
    ------
    InputError
        For an unknown method or option, a bad horizon, or rank(Φ) < n.

    Notes
    -----
    Any finite real window gets an answer with an honest ``status``: an all-zero window is
    decoded as ``x0 = 0`` (path ``"zero-window"``), data near the ends of the float range is
    scaled by a power of two before the method sees it, and a pattern of missing entries that
    leaves rank(Φ) < n is ``unobservable``.

    Examples
    --------
    >>> import numpy as np, secest
    >>> sys = secest.LTISystem(
    ...     np.diag([0.5, 0.8, 0.9]), np.random.default_rng(0).normal(size=(5, 3))
    ... )
    >>> dec = secest.SecureDecoder(sys, horizon=8)
    >>> Y = (dec.phi @ np.ones(3)).reshape(8, 5); Y[2, 1] += 100.0
    >>> res = dec.decode(Y)
    >>> bool(np.allclose(res.x0, 1.0)), bool(res.attacked[2, 1]), int(res.attacked.sum())
    (True, True, 1)
    """

    def __init__(
        self,
        system: LTISystem,
        horizon: int,
        method: str = DEFAULT_METHOD,
        *,
        attack_tol: float | None = None,
        **options: object,
    ) -> None:
        system = as_system(system)  # an LTISystem, or a python-control StateSpace converted
        if method not in METHODS:
            raise InputError(f"method must be one of {sorted(METHODS)}; got {method!r}")
        cls = METHODS[method]
        unknown = sorted(set(options) - set(cls.options))
        if unknown:
            raise InputError(
                f"method {method!r} takes options {list(cls.options) or 'none'}; got {unknown}"
            )
        n, p = system.n_states, system.n_sensors
        T = as_int("horizon", horizon, low=1)
        Phi = system.observability(T)
        rank = np.linalg.matrix_rank(Phi)
        if rank < n:
            raise InputError(
                f"horizon={T} gives rank(Phi)={rank}; expected n_states={n} "
                "(the window is too short or (A, C) is unobservable)"
            )
        if attack_tol is not None:
            attack_tol = as_float("attack_tol", attack_tol, low=0)
        self.system = system
        self.horizon = T
        self.method = method
        self.attack_tol = attack_tol
        self.options = dict(options)
        Phi.setflags(write=False)
        self.phi = Phi
        self._cls = cls
        #: the map carrying a window's x0 to its newest step, ``x(T−1)`` (``x_end`` of every
        #: result; the filters' window fits carry their refitted x0 with its ``power``)
        self.window_end = system.propagator(T - 1)
        self._end_gain = float(np.abs(self.window_end.power).sum(axis=1).max())
        self._all_rows = np.arange(T * p)
        #: the method prepared for the complete window
        self.full = cls(Window(Phi, self._all_rows, T, p), **options)
        self._by_mask: dict[bytes, Method | None] = {}
        self._no_missing = np.zeros((T, p), dtype=bool)  # shared by results (read-only)
        self._no_missing.setflags(write=False)
        #: the fixed fields of a compiled step's results (``PackedDecodeResult``), and where
        #: the step's answer buffer holds the arrays
        o_xe, o_at, o_figs, o_flags, _ = answer_layout(T * p, n)
        self._step_fields = (method, self._no_missing, slice(0, o_xe), slice(o_xe, o_at),
                             slice(o_at, o_figs), (T, p), o_figs + FIG_GAP,
                             o_figs + FIG_OBJECTIVE, slice(8 * o_flags, 8 * o_flags + T * p),
                             slice(8 * o_flags + (T - 1) * p, 8 * o_flags + T * p))

    def __repr__(self) -> str:
        return (
            f"SecureDecoder(n_states={self.system.n_states}, n_sensors={self.system.n_sensors}, "
            f"horizon={self.horizon}, method={self.method!r})"
        )

    # -- inputs -------------------------------------------------------------------------------
    def _residual(self, Y: object, U: object) -> tuple[np.ndarray, np.ndarray | None]:
        """Validated ``Y − ΓU`` of shape (T, p) (NaN marks missing entries) and ``U``."""
        T, p = self.horizon, self.system.n_sensors
        Y = as_array("Y", Y, 2, (T, p), allow_nan=True, labels=(f"horizon={T}", f"n_sensors={p}"))
        if U is None:
            return Y, None
        m = self.system.n_inputs
        U = as_array("U", U, 2, (T, m), labels=(f"horizon={T}", f"n_inputs={m}"))
        with np.errstate(over="ignore", invalid="ignore"):
            R = Y - self.system.forced_response(U)
        return self.check_finite("Y - Gamma U", R), U

    @staticmethod
    def check_finite(name: str, R: np.ndarray) -> np.ndarray:
        """``R`` unless an entry is infinite (finite inputs whose combination overflowed)."""
        if np.isinf(R).any():
            raise InputError(
                f"{name} overflows float64 (an entry is infinite); expected inputs whose "
                "known-input response stays within about 1e308"
            )
        return R

    def method_for(self, missing: np.ndarray | None) -> Method | None:
        """The method prepared for this pattern of missing rows (flat bool, length T·p; None:
        nothing missing), or None if the observed rows do not determine x0."""
        if missing is None or not missing.any():
            return self.full
        key = missing.tobytes()
        method = self._by_mask.get(key)
        if method is None and key not in self._by_mask:
            rows = self._all_rows[~missing]
            Phi = self.phi[rows]
            if rows.size < self.system.n_states or (
                np.linalg.matrix_rank(Phi) < self.system.n_states
            ):
                method = None
            else:
                method = self._cls(
                    Window(Phi, rows, self.horizon, self.system.n_sensors), **self.options
                )
            with _MASK_LOCK:
                if len(self._by_mask) >= _MASK_CACHE_SIZE:
                    self._by_mask.pop(next(iter(self._by_mask)))
                self._by_mask[key] = method
        return method

    # -- decoding -----------------------------------------------------------------------------
    def solve(self, method: Method | None, r: np.ndarray, guess: Guess | None = None) -> Solution:
        """``method``'s answer for the observed residual ``r`` (None: unobservable), the data
        brought to unit scale first for ``scale_free`` methods; ``guess`` is passed to
        ``warm_start`` methods."""
        n = self.system.n_states
        if method is None:
            return _unobservable(n, r.size)
        s = float(np.abs(r).max(initial=0.0))
        if s == 0.0:
            return _zero_window(n, r.size)
        guess = _on_scale(guess, s) if method.warm_start else None
        e = int(np.frexp(s)[1])
        if abs(e) <= method.rescale_beyond or not method.scale_free:
            return method.solve(r, guess)
        if guess is not None:
            guess = Guess(*(None if g is None else np.ldexp(g, -e)
                            for g in (guess.x0, guess.x_alt)), guess.basis)
        return _scaled(method.solve(np.ldexp(r, -e), guess), e)

    def decode(self, Y: object, U: object = None) -> DecodeResult:
        """Decode one window.

        Parameters
        ----------
        Y : array_like, shape (horizon, n_sensors)
            Row ``k`` is ``y(k)``; NaN entries are missing measurements.
        U : array_like, shape (horizon, n_inputs), optional
            Known inputs; row ``k`` is ``u(k)``.

        Returns
        -------
        DecodeResult

        Raises
        ------
        InputError
            If ``Y`` or ``U`` has the wrong shape or infinite entries, ``U`` is given for a
            system without ``B``, or ``Y − ΓU`` overflows.
        """
        R, U = self._residual(Y, U)
        flat = R.ravel()
        missing = np.isnan(flat)
        if not missing.any():
            missing = None
        r = flat if missing is None else flat[~missing]
        return self.result(self.solve(self.method_for(missing), r), r, missing, U)

    def attack_threshold(self, r_inf: float | np.ndarray) -> float | np.ndarray:
        """The ``attacked`` threshold for a window whose largest ``|Y − ΓU|`` is ``r_inf`` (or
        for each of many windows: an array in, an array out)."""
        if self.attack_tol is not None:
            return self.attack_tol
        return ATTACK_RTOL * np.maximum(r_inf, _TINY)

    def x_end(self, x0: object, U: object = None) -> np.ndarray:
        """``x0`` (shape (n,) or (N, n)) carried to the window's newest step with the window's
        inputs ``U`` ((T, m) or (N, T, m); None: none), by :attr:`window_end`; infinite, not a
        warning, where it overflows. NaN entries of ``x0`` give NaN.

        Raises
        ------
        InputError
            If ``x0`` or ``U`` has the wrong shape, or ``U`` is given for a system without ``B``.
        """
        n, T = self.system.n_states, self.horizon
        nd = np.ndim(x0)
        if nd not in (1, 2):
            raise InputError(f"x0 must have shape (n_states,) or (N, n_states) with "
                             f"n_states={n}; got shape {np.shape(x0)}")
        x0 = as_array("x0", x0, nd, (n,) if nd == 1 else (None, n),
                      allow_nan=True, labels=(f"n_states={n}",) if nd == 1 else None)
        if U is not None:
            m = self.system.n_inputs
            if not m:
                raise InputError("U was given, but the system has no inputs (B is None)")
            shape = (T, m) if nd == 1 else (x0.shape[0], T, m)
            U = as_array("U", U, len(shape), shape)
        return self._carry_to_end(x0, U)

    def _carry_to_end(self, x0: np.ndarray, U: np.ndarray | None = None) -> np.ndarray:
        """:meth:`x_end` on checked arrays (every result is built with it)."""
        to_end = self.window_end
        if U is None or to_end.inputs is None:
            # one window (the streaming case): |x_end| <= max row sum |A^(T−1)| · max|x0|,
            # so only near the float range can it overflow (a NaN x0 takes the guarded path,
            # or gives NaN without a warning); the guard is cheaper than an errstate
            if x0.ndim == 1 and max(map(abs, x0.tolist())) * self._end_gain < _SAFE:
                return to_end.power @ x0
            U = None
        with np.errstate(over="ignore", invalid="ignore"):
            return to_end(x0, U)

    def result(self, sol: Solution, r: np.ndarray, missing: np.ndarray | None,
               U: np.ndarray | None = None) -> DecodeResult:
        """The :class:`DecodeResult` of ``sol`` for the observed residual ``r`` (``missing``:
        flat bool mask of the left-out entries, None when nothing is missing; ``U``: the
        window's known inputs, (T, m), None when there are none). ``sol`` may be a compiled
        step's :data:`~secest.decoders.base.StepAnswer` (a complete window, no inputs): the
        result is then a :class:`~secest.decoders.result.PackedDecodeResult`, its arrays views
        of the call's read-only buffer made when a field is first read."""
        if sol.__class__ is StepAnswer:  # made with one write, each field when first read
            return pack(PackedDecodeResult, (sol, self._step_fields))
        T, p = self.horizon, self.system.n_sensors
        attack_obs = sol.attack
        if attack_obs is None:
            attack_obs = r - self.method_for(missing).window.Phi @ sol.x0
        if missing is None:
            attack = attack_obs.reshape(T, p)  # the method's own array: no copy
            missing_2d = self._no_missing
        else:
            attack = np.zeros(T * p)
            attack[~missing] = attack_obs
            attack = attack.reshape(T, p)
            missing_2d = missing.reshape(T, p)
        objective = sol.objective
        if objective != objective:  # NaN: not computed by the method
            objective = float(_l1_rows(attack_obs[None])[0])
        if sol.attacked is not None and missing is None:  # flagged by a compiled step
            attacked = sol.attacked.reshape(T, p)
        else:
            tol = self.attack_threshold(float(np.abs(r).max(initial=0.0)))
            attacked = np.abs(attack) > tol
        return DecodeResult(
            x0=sol.x0,
            x_end=sol.x_end if sol.x_end is not None and U is None else self._carry_to_end(
                sol.x0, U),
            attack=attack,
            attacked=attacked,
            objective=objective,
            success=sol.status in SUCCESS_STATUSES,
            status=sol.status,
            message=sol.message,
            method=self.method,
            path=sol.path,
            missing=missing_2d,
            gap=sol.gap,
        )

    def decode_many(self, Ys: object, Us: object = None) -> BatchDecodeResult:
        """Decode many windows of the same shape at once (many UAVs, or a recorded flight).

        Complete windows go to the method's ``solve_batch`` in their order (consecutive windows
        of one trajectory help a ``batch`` method's guess); windows with missing entries are
        decoded one by one. With ``method="fast", threads=k`` the batch is shared out among k
        cores as they go: the objectives are the same every run, but a window's path and the
        last bits of its ``x0`` can differ from run to run (``threads=1``: the same bits).

        Parameters
        ----------
        Ys : array_like, shape (N, horizon, n_sensors)
        Us : array_like, shape (N, horizon, n_inputs), optional

        Returns
        -------
        BatchDecodeResult
        """
        T, p = self.horizon, self.system.n_sensors
        Ys = as_array(
            "Ys", Ys, 3, (None, T, p), allow_nan=True,
            labels=(None, f"horizon={T}", f"n_sensors={p}"),
        )
        if Us is not None:
            if self.system.B is None:
                raise InputError("Us was given but the system has no input matrix B; pass Us=None")
            m = self.system.n_inputs
            Us = as_array(
                "Us", Us, 3, (Ys.shape[0], T, m),
                labels=(f"N={Ys.shape[0]}", f"horizon={T}", f"n_inputs={m}"),
            )
            with np.errstate(over="ignore", invalid="ignore"):
                Ys = self.check_finite("Ys - Gamma Us", Ys - self.system.forced_response_many(Us))
        N = Ys.shape[0]
        flat = Ys.reshape(N, T * p)
        missing = np.isnan(flat)
        complete = ~missing.any(axis=1)
        if N and complete.all():  # the common batch: the method's arrays as they are
            sol = self._solve_batch(flat)
            return self._batch_result(sol.x0, sol.attack, flat, sol.status, sol.path, Us,
                                      sol.objective)
        X = np.empty((N, self.system.n_states))
        E = np.zeros((N, T * p))
        status: list = [None] * N
        path: list = [None] * N
        idx = np.flatnonzero(complete)
        if idx.size:
            sol = self._solve_batch(flat[idx])
            X[idx], E[idx] = sol.x0, sol.attack
            for j, i in enumerate(idx):
                status[i], path[i] = sol.status[j], sol.path[j]
        for i in np.flatnonzero(~complete):
            r = flat[i][~missing[i]]
            method = self.method_for(missing[i])
            one = self.solve(method, r)
            X[i] = one.x0
            E[i, ~missing[i]] = one.attack if one.attack is not None else (
                r - method.window.Phi @ one.x0)
            status[i], path[i] = one.status, one.path
        return self._batch_result(X, E, np.where(missing, 0.0, flat), tuple(status), tuple(path),
                                  Us)

    def _solve_batch(self, R: np.ndarray) -> BatchSolution:
        """``self.full``'s batch answer for complete windows, each brought to unit scale as
        :meth:`solve` does (zero windows answered directly)."""
        method = self.full
        N, rows = R.shape
        n = self.system.n_states
        s = np.abs(R).max(axis=1, initial=0.0)
        zero = s == 0.0
        e = np.frexp(s)[1]
        e[(np.abs(e) <= method.rescale_beyond) | zero | (not method.scale_free)] = 0
        live = np.flatnonzero(~zero)
        X = np.zeros((N, n))
        E = np.zeros((N, rows))
        status = [DecodeStatus.OPTIMAL] * N
        path = ["zero-window"] * N
        message = [_zero_window(n, 0).message] * N
        gap = np.zeros(N)
        if live.size == N and not e.any():  # the common batch: every window as it is
            return method.solve_batch(R)
        if live.size:
            el = e[live][:, None]
            sol = method.solve_batch(np.ldexp(R[live], -el))
            X[live], E[live] = np.ldexp(sol.x0, el), np.ldexp(sol.attack, el)
            gap[live] = sol.gap
            for j, i in enumerate(live):
                status[i], path[i], message[i] = sol.status[j], sol.path[j], sol.message[j]
        return BatchSolution(X, E, tuple(status), tuple(path), tuple(message), gap)

    def _batch_result(self, X, E, R, status, path, Us=None, objective=None) -> BatchDecodeResult:
        """The one place a :class:`BatchDecodeResult` is built (attacks on every row, zero at
        missing entries; ``R`` the residuals with zeros there; ``Us`` the windows' inputs;
        ``objective``: ``‖E_i‖₁`` when the method computed it)."""
        N = X.shape[0]
        T, p = self.horizon, self.system.n_sensors
        tol = self.attack_threshold(np.abs(R).max(axis=1, initial=0.0))
        if self.attack_tol is None:
            tol = tol[:, None, None]  # one threshold per window
        attack = E.reshape(N, T, p)
        return BatchDecodeResult(
            x0=X,
            x_end=self._carry_to_end(X, Us),
            attack=attack,
            attacked=np.abs(attack) > tol,
            objective=_l1_rows(E) if objective is None else objective,
            success=np.array([st in SUCCESS_STATUSES for st in status], dtype=bool),
            status=status,
            path=path,
            method=self.method,
        )
