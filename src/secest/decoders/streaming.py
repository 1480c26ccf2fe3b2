"""``StreamingDecoder``: decode the sliding window ending at each new measurement.

One measurement in, the window's :class:`DecodeResult` out (None until ``horizon`` measurements
have arrived). The window lives in a ring buffer, the known-input response is one product with a
block-Toeplitz matrix built once, and for a method that declares ``warm_start`` the previous
window's answer steers the next through a :class:`~secest.decoders.base.Guess`: the last exact
fit (a ``Solution`` fitting more than ``n`` rows) propagated one step predicts the zero-residual
rows, and a generic vertex propagated seeds the simplex. What steers only speeds the search: the
answer is the one :meth:`SecureDecoder.decode` gives (certified, or re-solved by HiGHS). The
decoder is used through its public interface only (``method_for``, ``solve``, ``result``);
``result`` also carries the window's ``x0`` to its newest step (``x_end``) with the ring's inputs.
"""

from __future__ import annotations

from collections import deque

import numpy as np

from .._validation import _F64, InputError, as_array, as_row
from ..systems import LTISystem
from .base import Guess, Method, Solution, StepAnswer, next_rows
from .result import DecodeResult, DecodeStatus
from .secure import DEFAULT_METHOD, SecureDecoder

__all__ = ["StreamingDecoder"]


def _has_nan(y: np.ndarray) -> bool:
    """Whether the checked row ``y`` (no infinite entry) has a missing entry: NaN entries make
    its sum NaN, nothing else does (an overflow of the sum is infinite, not NaN)."""
    total = sum(y.tolist())
    return total != total


class StreamingDecoder:
    """Sliding-window secure decoder for one measurement stream.

    Parameters
    ----------
    system : LTISystem
    horizon : int
        Window length ``T``.
    method : str, optional
        Any ``SecureDecoder`` method; ``"fast"`` (the default) is warm-started window to window.
    attack_tol : float, optional
        Keyword only, as in :class:`SecureDecoder`.
    **options
        Method options, as in :class:`SecureDecoder`.

    Examples
    --------
    >>> import numpy as np, secest
    >>> C = np.random.default_rng(0).normal(size=(5, 3))
    >>> sys = secest.LTISystem(np.diag([0.5, 0.8, 0.9]), C)
    >>> stream = secest.StreamingDecoder(sys, horizon=8)
    >>> x = np.ones(3)
    >>> for k in range(10):
    ...     y = sys.C @ x; y[k % 5] += 50.0      # one spoofed sensor, a different one each step
    ...     res = stream.update(y); x = sys.A @ x
    >>> bool(np.allclose(res.x0, np.diag([0.5, 0.8, 0.9]) ** 2 @ np.ones(3)))
    True
    """

    def __init__(self, system: LTISystem, horizon: int, method: str = DEFAULT_METHOD,
                 **options: object) -> None:
        # attack_tol and the method's options are the decoder's: it validates them
        self.decoder = SecureDecoder(system, horizon, method, **options)
        self.system = system = self.decoder.system  # converted once, by the decoder
        self.horizon = T = self.decoder.horizon
        p, m = system.n_sensors, system.n_inputs
        self._Y = np.full((T, p), np.nan)
        self._U = np.zeros((T, m))
        self._count = 0
        # ΓU as one product: Γ[k*p:(k+1)*p, j*m:(j+1)*m] = C A^(k-1-j) B for j < k
        self._Gamma = None
        if system.B is not None:
            G = np.zeros((T * p, T * m))
            blocks = []  # blocks[i] = C A^i B
            AiB = system.B
            for _ in range(T - 1):
                blocks.append(system.C @ AiB)
                AiB = system.A @ AiB
            for k in range(1, T):
                for j in range(k):
                    G[k * p : (k + 1) * p, j * m : (j + 1) * m] = blocks[k - 1 - j]
            self._Gamma = G
        # warm state: ws = (have the exact-fit track, have the previous x0, the previous optimum
        # was a generic vertex, its basis is known), xs = (last exact-fit x0 propagated, previous
        # window's x0), bs = that generic vertex's basis (rows of a complete window)
        self._ws = np.zeros(4, np.int64)
        self._xs = np.zeros((2, system.n_states))
        self._bs = np.zeros(system.n_states, np.int64)
        full = self.decoder.full
        #: one compiled call per update where the method offers it (no known inputs); the step
        #: then holds the ring buffer and the warm state (packed for its call), used here too
        self._step = full.stepper(system.A, self.decoder) if system.B is None else None
        if self._step is not None:
            self._Y, self._ws, self._xs, self._bs = self._step.state
        self._flat = self._Y.reshape(-1)  # the ring as the window's residual (a view)
        self._result = self.decoder.result  # (bound once: the stepped update's one call)
        self._row = (p,)
        self._ready = T - 1  # measurements after which an update decodes
        #: the window's rows ``y(k−T+1) … y(k)``, oldest first (NaN: missing or not yet
        #: arrived), and the inputs applied after each (the newest's 0 until ``u_prev`` gives
        #: it; None without ``B``): read-only views of the ring, which a filter's window
        #: fusion reads rather than keep the rows a second time
        self.window_rows = self._Y.view()
        self.window_rows.setflags(write=False)
        self.window_inputs = None
        if system.B is not None:
            self.window_inputs = self._U.view()
            self.window_inputs.setflags(write=False)
        self._nan_rows: deque[bool] = deque([True] * T, maxlen=T)  # the buffer starts all NaN
        self._n_nan = T

    def __repr__(self) -> str:
        return f"StreamingDecoder({self.decoder!r}, measurements={self._count})"

    @property
    def measurements(self) -> int:
        """How many measurements have arrived since construction or :meth:`reset`."""
        return self._count

    def reset(self) -> None:
        """Forget the window and the warm start."""
        self._Y[:] = np.nan
        self._U[:] = 0.0
        self._count = 0
        self._ws[:] = 0
        self._nan_rows = deque([True] * self.horizon, maxlen=self.horizon)
        self._n_nan = self.horizon

    def update(self, y: object, u: object = None, *, u_prev: object = None) -> DecodeResult | None:
        """Add ``y(k)`` (and the input ``u(k)`` applied after it) and decode the newest window.

        Parameters
        ----------
        y : array_like, shape (n_sensors,)
            The newest measurement; NaN entries are missing and left out of the program.
        u : array_like, shape (n_inputs,), optional
            The known input applied at this step (zero when omitted). It affects the next
            windows' outputs, not this one's.
        u_prev : array_like, shape (n_inputs,), optional
            ``u(k−1)``, for callers that learn an input only with the next measurement (as
            :class:`secest.filters.SecureKalmanFilter` does); it replaces the ``u`` given with
            the previous update.

        Returns
        -------
        DecodeResult or None
            The window of the last ``horizon`` measurements; None while fewer have arrived.

        Raises
        ------
        InputError
            If ``y`` or ``u`` has the wrong length or infinite entries, or ``u`` is given for a
            system without ``B``.
        """
        step = self._step
        if (step is not None and u is None and u_prev is None and type(y) is np.ndarray
                and y.dtype is _F64 and y.shape == self._row and self._count >= self._ready
                and y.flags.carray):
            # one compiled call, which checks the row's entries as it copies them (None: an
            # infinite entry, nothing changed; the check below then reports it). Any other row
            # (read-only, strided: not ``carray``) is checked below and copied in _update:
            # numba would compile the step anew for its layout mid-stream (seconds)
            out = step(y)
            if out is not None:
                return self._stepped(out, y)
        y = as_row("y", y, self.system.n_sensors)
        sys = self.system
        for name, val in (("u", u), ("u_prev", u_prev)):
            if val is not None and sys.B is None:
                raise InputError(
                    f"{name} was given but the system has no input matrix B; pass {name}=None"
                )
        m = sys.n_inputs
        if u is not None:
            u = as_array("u", u, 1, (m,), labels=(f"n_inputs={m}",))
        if u_prev is not None:
            u_prev = as_array("u_prev", u_prev, 1, (m,), labels=(f"n_inputs={m}",))
        return self._update(y, u, u_prev)

    def _update(self, y: np.ndarray, u: np.ndarray | None = None,
                u_prev: np.ndarray | None = None) -> DecodeResult | None:
        """:meth:`update` on a checked row and inputs: ``y`` float64 of shape (n_sensors,) with
        no infinite entry, ``u`` and ``u_prev`` of shape (n_inputs,) or None (and None without
        ``B``). The entry of callers that checked them already (a filter's step, a batch run
        over a checked record), so that no row is checked twice."""
        step = self._step
        if step is not None and u is None and u_prev is None and self._count >= self._ready:
            if not y.flags.carray:  # the step is compiled for a contiguous, writeable row
                y = y.copy()
            return self._stepped(step(y), y)
        nan_row = _has_nan(y)
        B = self.system.B
        if u_prev is not None:
            self._U[-1] = u_prev
        T = self.horizon
        u_first = self._U[0].copy() if B is not None else None
        # ring shift: a window is small (T·p floats); a roll is one copy
        self._Y[:-1] = self._Y[1:]
        self._Y[-1] = y
        self._n_nan += int(nan_row) - int(self._nan_rows[0])  # steps with a missing entry
        self._nan_rows.append(nan_row)
        if B is not None:
            self._U[:-1] = self._U[1:]
            self._U[-1] = 0.0 if u is None else u
        self._count += 1
        if self._count < T:
            return None
        return self._decode(u_first)

    def _stepped(self, out, y: np.ndarray) -> DecodeResult:
        """The result of one compiled step (``out``: its ``StepAnswer``, or its outcome where
        it did not answer itself) on the row ``y`` it shifted into the ring."""
        self._count += 1
        answered = out.__class__ is StepAnswer  # the step's own answer
        if not answered and out.code == self._step.GENERAL:  # a missing entry, a zero scale
            nan_row = _has_nan(y)
            self._n_nan += int(nan_row) - int(self._nan_rows[0])
            self._nan_rows.append(nan_row)
            return self._decode(None)
        if self._n_nan:  # (none missing: the kernel saw every entry finite)
            self._n_nan -= int(self._nan_rows[0])
            self._nan_rows.append(False)
        if answered:
            return self._result(out, self._flat, None)
        # HiGHS answered (the kernel did not certify): the warm state learns from it here
        self._remember(self.decoder.full, out.solution)
        return self.decoder.result(out.solution, self._flat, None)

    def _decode(self, u_first: np.ndarray | None) -> DecodeResult:
        """Decode the window in the ring buffer through the decoder's front end."""
        T, p = self.horizon, self.system.n_sensors
        R = self._Y
        if self._Gamma is not None:
            with np.errstate(over="ignore", invalid="ignore"):
                R = R - (self._Gamma @ self._U.ravel()).reshape(T, p)
            SecureDecoder.check_finite("Y - Gamma U", R)
        dec = self.decoder
        flat = R.ravel()
        missing = np.isnan(flat) if self._n_nan else None
        method = dec.method_for(missing)
        r = flat if missing is None else flat[~missing]
        guess = None
        if method is not None and method.warm_start:
            guess = self._guess(u_first, method is dec.full)
        sol = dec.solve(method, r, guess)
        self._remember(method, sol)
        return dec.result(sol, r, missing, None if self._Gamma is None else self._U)

    def _propagate(self, x: np.ndarray | None, u_first: np.ndarray | None) -> np.ndarray | None:
        """x0 of this window from the previous window's x0: x(k+1) = A x(k) + B u(k)."""
        if x is None:
            return None
        with np.errstate(over="ignore", invalid="ignore"):  # an overflow is no guess
            x = self.system.A @ x
            if u_first is not None and self._count > self.horizon:
                x = x + self.system.B @ u_first
        return x if np.isfinite(x).all() else None

    def _guess(self, u_first: np.ndarray | None, complete: bool) -> Guess:
        """The previous answers propagated one step: the exact-fit track is the better guess
        after a window whose optimum was not an exact fit of the data (an l1 "spontaneous
        error" jumps; the true state does not); such a generic vertex, propagated, is where a
        simplex starts if needed, its basis one step on the
        rows that start takes first when this window is ``complete`` too. (The compiled step
        does the same in ``stream_step``.)"""
        ws, xs = self._ws, self._xs
        basis = None
        if complete and ws[3]:
            p = self.system.n_sensors
            basis = next_rows(self._bs, p)
        x_track = self._propagate(xs[0] if ws[0] else None, u_first)
        ws[0] = x_track is not None
        if x_track is not None:
            xs[0] = x_track
        x_prev = None
        if ws[1] and (x_track is None or ws[2]):
            x_prev = self._propagate(xs[1], u_first)
            if x_prev is not None:
                xs[1] = x_prev
        if x_track is None:
            return Guess(x0=x_prev, basis=basis)
        return Guess(x0=x_track, x_alt=x_prev if ws[2] else None, basis=basis)

    def _remember(self, method: Method | None, sol: Solution) -> None:
        """Keep what the next window's guess needs from this answer."""
        ws, xs = self._ws, self._xs
        ws[2] = ws[3] = 0
        if method is None:  # unobservable: nothing to carry
            ws[0] = ws[1] = 0
            return
        if sol.status != DecodeStatus.OPTIMAL:
            ws[1] = 0
            return
        ws[1] = 1
        xs[1] = sol.x0
        if sol.fitted < 0 or sol.fitted > self.system.n_states:
            ws[0] = 1  # an exact fit (or a method that does not count)
            xs[0] = sol.x0
        else:
            ws[2] = 1
            if sol.basis is not None and method is self.decoder.full:
                ws[3] = 1
                self._bs[:] = sol.basis
