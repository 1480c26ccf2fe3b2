"""``SecureDecoder``: the public front end over every decoding method.

It validates the window, subtracts the known-input response, drops missing (NaN) entries from
the program, hands the residual to the chosen method, and turns the method's answer into a
frozen :class:`DecodeResult` with the attacked entries flagged.
"""

from __future__ import annotations

import numpy as np

from .._validation import InputError, as_array, as_int
from ..systems import LTISystem
from .base import METHODS, Method, Solution, Window
from .result import SUCCESS_STATUSES, BatchDecodeResult, DecodeResult, DecodeStatus

__all__ = ["SecureDecoder", "DEFAULT_METHOD", "ATTACK_RTOL"]

#: Default method: the fastest exact one available.
DEFAULT_METHOD = "fast"
#: Default threshold for ``attacked``: ``|Ê| > ATTACK_RTOL · ‖Y − ΓU‖∞`` of the window.
ATTACK_RTOL = 1e-6
_MASK_CACHE_SIZE = 32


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
        if not isinstance(system, LTISystem):
            raise InputError(f"system must be an LTISystem; got {type(system).__name__}")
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
            try:
                tol = float(attack_tol)  # type: ignore[arg-type]
            except (TypeError, ValueError) as err:
                raise InputError(
                    f"attack_tol must be a finite number >= 0; got {attack_tol!r}"
                ) from err
            if not np.isfinite(tol) or tol < 0:
                raise InputError(f"attack_tol must be a finite number >= 0; got {attack_tol!r}")
            attack_tol = tol
        self.system = system
        self.horizon = T
        self.method = method
        self.attack_tol = attack_tol
        self.options = dict(options)
        Phi.setflags(write=False)
        self.phi = Phi
        self._cls = cls
        self._all_rows = np.arange(T * p)
        self._full = cls(Window(Phi, self._all_rows, T, p), **options)
        self._by_mask: dict[bytes, Method] = {}

    def __repr__(self) -> str:
        return (
            f"SecureDecoder(n_states={self.system.n_states}, n_sensors={self.system.n_sensors}, "
            f"horizon={self.horizon}, method={self.method!r})"
        )

    # -- inputs -------------------------------------------------------------------------------
    def _residual(self, Y: object, U: object) -> np.ndarray:
        """Validated ``Y − ΓU`` of shape (T, p); NaN marks missing entries."""
        T, p = self.horizon, self.system.n_sensors
        Y = as_array("Y", Y, 2, (T, p), allow_nan=True, labels=(f"horizon={T}", f"n_sensors={p}"))
        if U is None:
            return Y
        m = self.system.n_inputs
        U = as_array("U", U, 2, (T, m), labels=(f"horizon={T}", f"n_inputs={m}"))
        return Y - self.system.forced_response(U)

    def _method_for(self, missing: np.ndarray) -> Method | None:
        """The method prepared for this pattern of missing rows, or None if unobservable."""
        if not missing.any():
            return self._full
        key = missing.tobytes()
        method = self._by_mask.get(key)
        if method is None and key not in self._by_mask:
            rows = self._all_rows[~missing]
            Phi = self.phi[rows]
            if np.linalg.matrix_rank(Phi) < self.system.n_states:
                method = None
            else:
                method = self._cls(
                    Window(Phi, rows, self.horizon, self.system.n_sensors), **self.options
                )
            if len(self._by_mask) >= _MASK_CACHE_SIZE:
                self._by_mask.pop(next(iter(self._by_mask)))
            self._by_mask[key] = method
        return method

    # -- decoding -----------------------------------------------------------------------------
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
            If ``Y`` or ``U`` has the wrong shape or infinite entries, or ``U`` is given for a
            system without ``B``.
        """
        R = self._residual(Y, U)
        return self._decode_residual(R)

    def _decode_residual(self, R: np.ndarray) -> DecodeResult:
        flat = R.ravel()
        missing = np.isnan(flat)
        method = self._method_for(missing)
        r = flat[~missing] if missing.any() else flat
        if method is None:
            sol = Solution(
                x0=np.full(self.system.n_states, np.nan),
                status=DecodeStatus.UNOBSERVABLE,
                message="the observed entries do not determine x0: rank(Phi) < n_states",
                path="none",
                attack=np.zeros(r.size),
            )
        else:
            sol = method.solve(r)
        return self._result(sol, r, missing, method)

    def _result(
        self, sol: Solution, r: np.ndarray, missing: np.ndarray, method: Method | None
    ) -> DecodeResult:
        T, p = self.horizon, self.system.n_sensors
        attack_obs = sol.attack if sol.attack is not None else r - method.window.Phi @ sol.x0
        attack = np.zeros(T * p)
        attack[~missing] = attack_obs
        tol = self.attack_tol
        if tol is None:
            tol = ATTACK_RTOL * max(float(np.abs(r).max(initial=0.0)), np.finfo(float).tiny)
        attack = attack.reshape(T, p)
        return DecodeResult(
            x0=sol.x0,
            attack=attack,
            attacked=np.abs(attack) > tol,
            objective=float(np.abs(attack_obs).sum()),
            success=sol.status in SUCCESS_STATUSES,
            status=sol.status,
            message=sol.message,
            method=self.method,
            path=sol.path,
            missing=missing.reshape(T, p),
            gap=sol.gap,
        )

    def decode_many(self, Ys: object, Us: object = None) -> BatchDecodeResult:
        """Decode many windows of the same shape at once (many UAVs, or a recorded flight).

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
            Ys = Ys - self.system.forced_response_many(Us)
        N = Ys.shape[0]
        flat = Ys.reshape(N, T * p)
        results: list[DecodeResult | None] = [None] * N
        complete = ~np.isnan(flat).any(axis=1)
        idx = np.flatnonzero(complete)
        if hasattr(self._full, "solve_batch"):  # vectorised: complete windows in one call
            if complete.all():
                return self._batch_result(self._full.solve_batch(flat), flat)
            parts = [(i, self._decode_residual(Ys[i])) for i in np.flatnonzero(~complete)]
            if not idx.size:
                return _stack([r for _, r in parts], self.method, self.system.n_states, T, p)
            full = self._batch_result(self._full.solve_batch(flat[idx]), flat[idx])
            return _merge(full, idx, parts, N)
        if idx.size:
            sols = self._full.solve_many(flat[idx])
            no_missing = np.zeros(T * p, dtype=bool)
            for i, sol in zip(idx, sols, strict=True):
                results[i] = self._result(sol, flat[i], no_missing, self._full)
        for i in np.flatnonzero(~complete):
            results[i] = self._decode_residual(Ys[i])
        return _stack(results, self.method, self.system.n_states, T, p)


    def _batch_result(self, sol, flat: np.ndarray) -> BatchDecodeResult:
        """A vectorised method's batch answer (no missing entries) as a ``BatchDecodeResult``."""
        N = flat.shape[0]
        T, p = self.horizon, self.system.n_sensors
        attack = sol.attack.reshape(N, T, p)
        if self.attack_tol is None:
            tol = ATTACK_RTOL * np.maximum(np.abs(flat).max(axis=1), np.finfo(float).tiny)
            tol = tol[:, None, None]
        else:
            tol = self.attack_tol
        return BatchDecodeResult(
            x0=sol.x0,
            attack=attack,
            attacked=np.abs(attack) > tol,
            objective=np.abs(sol.attack).sum(axis=1),
            success=np.array([st in SUCCESS_STATUSES for st in sol.status], dtype=bool),
            status=sol.status,
            path=sol.path,
            method=self.method,
        )


def _merge(full: BatchDecodeResult, idx: np.ndarray, parts, N: int) -> BatchDecodeResult:
    """Windows ``idx`` from a batch answer, the others from single results."""
    x0 = np.empty((N,) + full.x0.shape[1:])
    attack = np.empty((N,) + full.attack.shape[1:])
    attacked = np.empty(attack.shape, dtype=bool)
    objective = np.empty(N)
    success = np.empty(N, dtype=bool)
    status: list = [None] * N
    path: list = [None] * N
    x0[idx], attack[idx], attacked[idx] = full.x0, full.attack, full.attacked
    objective[idx], success[idx] = full.objective, full.success
    for j, i in enumerate(idx):
        status[i], path[i] = full.status[j], full.path[j]
    for i, r in parts:
        x0[i], attack[i], attacked[i] = r.x0, r.attack, r.attacked
        objective[i], success[i], status[i], path[i] = r.objective, r.success, r.status, r.path
    return BatchDecodeResult(x0, attack, attacked, objective, success, tuple(status), tuple(path),
                             full.method)


def _stack(results, method: str, n: int, T: int, p: int) -> BatchDecodeResult:
    N = len(results)
    out = BatchDecodeResult(
        x0=np.array([r.x0 for r in results]).reshape(N, n),
        attack=np.array([r.attack for r in results]).reshape(N, T, p),
        attacked=np.array([r.attacked for r in results]).reshape(N, T, p),
        objective=np.array([r.objective for r in results], dtype=float),
        success=np.array([r.success for r in results], dtype=bool),
        status=tuple(r.status for r in results),
        path=tuple(r.path for r in results),
        method=method,
    )
    return out
