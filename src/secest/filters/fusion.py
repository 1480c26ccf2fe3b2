"""What :class:`~secest.filters.SecureKalmanFilter` does with a decoded window beyond ``ê(k)``.

:class:`WindowFit` is the window's clean rows as one measurement of its first state (prepared
once: Φ, its whitening, the process noise inside the window); the filter's ``start="window"``
restarts from it. :class:`WindowFusion` is ``fusion="window"``: a lagged Kalman filter over the
rows that have left the window, and at each exact window a copy of it run over the window's
rows (its Notes say why). The rows themselves are held once: by
the filter's :class:`secest.StreamingDecoder` (its ``window_rows`` and ``window_inputs``), or,
for a filter handed its decode results, by a :class:`WindowRows` of the same layout.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.linalg import solve_triangular as _solve_triangular
from scipy.linalg.lapack import dgeqrf as _dgeqrf
from scipy.linalg.lapack import dormqr as _dormqr
from scipy.linalg.lapack import dposv as _dposv
from scipy.stats import chi2

from ..decoders import DecodeResult
from ..systems import LTISystem
from .kalman import KalmanFilter

__all__ = ["FUSION_CONSISTENCY", "PERSISTENCE", "WindowFit", "WindowFusion", "WindowRows",
           "persistent", "within_attack_model"]

#: ``fusion="window"``: a window whose clean rows disagree with the lagged filter beyond this
#: χ² quantile (n degrees of freedom) is not fused once the filter has started
#: (:class:`WindowFusion`'s Notes).
FUSION_CONSISTENCY = 0.999
#: ``fusion="window"``: a sensor an exact window flags in this fraction of the horizon's steps in
#: a row (at least 2) is left out of the fusion over the whole window, if that stays within the
#: answer's own count of attacked sensors per step (:func:`persistent`; its Notes).
PERSISTENCE = 0.25
#: a window's clean rows determine x0 when the QR's smallest pivot is above this fraction of the
#: largest (relative: scale-free)
RANK_RTOL = 1e-12


class WindowFit:
    """The window's clean rows as a measurement ``z = H x0 + v``, ``v ~ N(0, I)``.

    Prepared once per filter: Φ of the window (whitened once when ``R`` is diagonal), the
    process noise the window's deterministic model leaves out at its end,
    ``Q_window = Σ_{i<T−1} Aⁱ Q Aⁱᵀ``, and, when ``Q ≠ 0``, the covariance of the window's rows
    given its first state (``R`` per step plus the process noise inside the window).
    ``end_power`` is ``A^(T−1)``, which carries a fit to the window's end (:meth:`at_end`):
    a decoder's ``window_end.power`` (default: ``LTISystem.propagator`` builds it).
    """

    def __init__(self, system: LTISystem, Q: np.ndarray, R: np.ndarray, horizon: int,
                 end_power: np.ndarray | None = None) -> None:
        T, A = horizon, system.A
        self.system, self.horizon, self.R = system, T, R
        self._end = system.propagator(T - 1).power if end_power is None else end_power
        self.Phi = system.observability(T)
        r = np.diag(R)
        diagonal = bool(np.all(R == np.diag(r)))
        #: 1/sqrt(R_ii) per window row, when R is diagonal (else whitened step by step)
        self._w = np.tile(1.0 / np.sqrt(r), T) if diagonal else None
        self._WPhi = self.Phi * self._w[:, None] if diagonal else None
        Qw = np.zeros_like(Q)
        for _ in range(T - 1):
            Qw = A @ Qw @ A.T + Q  # Σ_{i<T−1} Aⁱ Q Aⁱᵀ
        self.Q_window = 0.5 * (Qw + Qw.T)
        #: covariance of the window's rows given x(s) when Q ≠ 0: R per step plus the process
        #: noise w(s) … w(k−1) reaching row t through C A^(t−1−j)
        self._Sigma = None
        if np.any(Q):
            C, n, p = system.C, system.n_states, system.n_sensors
            G = np.zeros((T * p, (T - 1) * n))
            for t in range(1, T):
                Ak = np.eye(n)
                for j in range(t - 1, -1, -1):  # C A^(t−1−j) for j = t−1 … 0
                    G[t * p:(t + 1) * p, j * n:(j + 1) * n] = C @ Ak
                    Ak = A @ Ak
            Sigma = np.kron(np.eye(T), R) + G @ np.kron(np.eye(T - 1), Q) @ G.T
            self._Sigma = 0.5 * (Sigma + Sigma.T)

    def info(self, res: DecodeResult, attacked: np.ndarray | None = None,
             process_noise: bool = False, full_rank: bool = True
             ) -> tuple[np.ndarray, np.ndarray] | None:
        """The window's clean rows ``S`` (not ``attacked``, default the result's flags, nor
        missing) as ``(H, z)`` with ``z = H x0 + v``, ``v ~ N(0, I)``: ``W Φ_S = Q_S H`` (QR;
        ``W`` the whitening of ``R`` per step, or with ``process_noise`` of the rows' whole
        noise given ``x0``, ``R`` plus the process noise in the window) and
        ``z = H x̂0 + Q_Sᵀ W Ê_S`` (``r_S − Φ_S x̂0 = Ê_S``: the decoder's residual). None when
        there are fewer than n such rows, or with ``full_rank`` when they have rank < n (a
        pivot within ``RANK_RTOL`` of the largest); without it a rank-deficient ``H`` is
        returned (it says nothing of ``x0`` along its null space, which the fusion's prior
        covers)."""
        T, p, n = self.horizon, self.system.n_sensors, self.system.n_states
        clean = ~((res.attacked if attacked is None else attacked) | res.missing)
        if process_noise and self._Sigma is not None:
            # the rows' noise given x(s) is v + the process noise inside the window:
            # whiten with the Cholesky factor of that covariance restricted to the clean rows
            c = clean.ravel()
            if c.sum() < n:
                return None
            L = np.linalg.cholesky(self._Sigma[np.ix_(c, c)])
            WPhi_S = _solve_triangular(L, self.Phi[c], lower=True)
            We = _solve_triangular(L, res.attack.ravel()[c], lower=True)
        elif self._WPhi is not None:  # diagonal R: the whitened Φ is prepared
            c = clean.ravel()
            WPhi_S, We = self._WPhi[c], res.attack.ravel()[c] * self._w[c]
        else:
            rows, rhs = [], []
            for k in range(T):  # whiten step by step: R_S is block diagonal over the steps
                c = np.flatnonzero(clean[k])
                if c.size == 0:
                    continue
                L = np.linalg.cholesky(self.R[np.ix_(c, c)])  # R_c = L Lᵀ
                rows.append(np.linalg.solve(L, self.Phi[k * p + c]))
                rhs.append(np.linalg.solve(L, res.attack[k, c]))
            if not rows:
                return None
            WPhi_S, We = np.vstack(rows), np.concatenate(rhs)
        if WPhi_S.shape[0] < n:
            return None
        # W Φ_S = Q H by LAPACK directly (numpy's qr costs more in call overhead than in flops)
        qr, tau, _, info = _dgeqrf(WPhi_S)
        H = np.triu(qr[:n])
        d = np.abs(np.diag(H))
        if info != 0 or (full_rank and d.min() <= RANK_RTOL * d.max()):
            return None  # rank < n: these rows do not determine x0
        QtWe, _, info = _dormqr("L", "T", qr, tau, We[:, None], lwork=max(1, n))  # Qᵀ W Ê_S
        if info != 0:
            return None
        return H, H @ res.x0 + QtWe[:n, 0]

    def fit(self, res: DecodeResult, attacked: np.ndarray | None = None
            ) -> tuple[np.ndarray, np.ndarray] | None:
        """The weighted least-squares fit of ``x0`` on the window's clean rows (not
        ``attacked``, default the result's flags) and its covariance: with ``(H, z)`` of
        :meth:`info`, ``x0 = H⁻¹ z`` and ``H⁻¹ H⁻ᵀ = (Φ_Sᵀ R_S⁻¹ Φ_S)⁻¹``; None when those rows
        do not determine ``x0``."""
        info = self.info(res, attacked)
        if info is None:
            return None
        H, z = info
        Hinv = _solve_triangular(H, np.eye(H.shape[0]))
        return Hinv @ z, Hinv @ Hinv.T

    def at_end(self, res: DecodeResult, attacked: np.ndarray | None = None
               ) -> tuple[np.ndarray, np.ndarray] | None:
        """:meth:`fit` carried to the window's newest step, with its covariance: the decoder's
        ``x_end`` plus ``A^(T−1)`` times the refit's change of ``x0`` (the map is affine; the
        window's inputs are in ``x_end`` already), ``P = A^(T−1) cov A^(T−1)ᵀ + Q_window``.
        None when the rows do not determine ``x0``."""
        fit = self.fit(res, attacked)
        if fit is None:
            return None
        x0, cov0 = fit
        M = self._end
        P = M @ cov0 @ M.T + self.Q_window
        return res.x_end + M @ (x0 - res.x0), 0.5 * (P + P.T)


class WindowRows:
    """The window's rows ``y(k−T+1) … y(k)``, oldest first, and the input applied after each
    (the newest's is not known yet and not read), for a filter without a decoder to hold them.

    ``window_rows`` and ``window_inputs`` (None without inputs) are read-only views in the
    layout of :class:`secest.StreamingDecoder`'s, so that :class:`WindowFusion` reads either.
    The ring is stored twice over (row ``t`` at slots ``t mod T`` and ``t mod T + T``), so
    that a push is one write per array, not a shift, and the window one contiguous slice.
    """

    def __init__(self, horizon: int, n_sensors: int, n_inputs: int) -> None:
        self._T = horizon
        self._Y2 = np.full((2 * horizon, n_sensors), np.nan)
        self._U2 = np.zeros((2 * horizon, n_inputs)) if n_inputs else None
        self._h = horizon - 1  # the newest row's slot

    def reset(self) -> None:
        self._Y2[:] = np.nan
        if self._U2 is not None:
            self._U2[:] = 0.0
        self._h = self._T - 1

    def push(self, y: np.ndarray, u_prev: np.ndarray | None) -> None:
        """``y(k)`` enters, the oldest row leaves; ``u_prev`` is ``u(k−1)`` (the input after
        the previous newest row), as in ``StreamingDecoder.update(y, u_prev=…)``."""
        T = self._T
        if u_prev is not None and self._U2 is not None:
            self._U2[self._h :: T] = u_prev  # both copies at once
        h = self._h = self._h + 1 if self._h + 1 < T else 0
        self._Y2[h :: T] = y

    @property
    def window_rows(self) -> np.ndarray:
        h = self._h
        out = self._Y2[h + 1 : h + 1 + self._T]
        out.flags.writeable = False
        return out

    @property
    def window_inputs(self) -> np.ndarray | None:
        if self._U2 is None:
            return None
        h = self._h
        out = self._U2[h + 1 : h + 1 + self._T]
        out.flags.writeable = False
        return out


class WindowFusion:
    """``fusion="window"``: a lagged Kalman filter ``T`` steps behind, and at each exact window a
    copy of it run over the window's rows with that window's flags.

    The rows and inputs are read from ``rows`` (the filter's ``StreamingDecoder`` or its
    :class:`WindowRows`: ``window_rows``, ``window_inputs``), never copied; only what the
    fusion adds is kept here, by slot ``row % T``: the sensors an exact window holding the row
    flagged (the union) and whether one did. The lagged filter takes row ``k−T`` at step
    ``k`` (:meth:`advance`, called before ``y(k)`` enters ``rows``, when row ``k−T`` is still
    their oldest) and predicts on at once with the input after it, so it holds ``x⁻(k−T+1)``:
    the prior of the next window's first state, and no row older than the window is needed.
    It starts at the first exact window (its prior is that window's first row's) and stops
    when a row no exact window held leaves (more than ``T`` steps without one).

    Notes
    -----
    *Fusing an exact window* (``fusion="window"``; "exact": an l0 answer, or with a bound
    ``q`` any answer within it, l1's that flag at most ``q`` sensors per step too; the rows
    need not determine ``x0`` alone: the lagged filter's prediction covers what they do not
    see, a sensor attacked for good). An exact answer says which rows of the
    whole window are clean, and a later window may revise what an earlier one said of a row.
    A second, *lagged* Kalman filter therefore runs ``T`` steps behind: a row enters it when it
    leaves the window, with the sensors left out that the newest exact window holding it
    flagged — every one that did: an entry any of them called attacked stays out. The lagged
    filter starts at the first exact window (its prior ``x0, P0`` is that window's first row's)
    and stops when a row no exact window held leaves (more than ``T`` steps without one: it
    would predict without data, and diverge with an unstable ``A``); the next exact window
    starts it again from the prior. At a window ``s … k`` an exact method answers, the
    estimate is a copy of the lagged filter carried on over the window's rows ``s … k`` with
    that window's flags (``T`` Kalman steps, inputs and process noise as in any Kalman
    filter): the conditional mean and covariance of ``x(k)`` given the prior and every entry
    the exact windows left in (``tests/test_filters_fusion.py`` checks it against the dense
    Gaussian conditional of the whole record, ``Q ≠ 0``); the inner filter restarts from it.
    Once the filter has started, a window is not fused when its clean rows disagree with the
    lagged filter's prediction ``(x⁻, P⁻)`` of ``x(s)``: ``νᵀ S⁻¹ ν`` beyond the
    ``FUSION_CONSISTENCY`` χ² quantile (n degrees of freedom), with ``ν`` the generalized
    least-squares fit of ``x(s)`` on those rows (noise ``R`` per step plus the process noise
    inside the window) minus ``x⁻``, and ``S`` the sum of the two covariances.
    Every row enters once (no window is counted twice, as fusing overlapping windows'
    estimates would), and the result is at least as informed as the window fit alone (SE) and
    as the inner filter's clean rows. Measured on the MITM draws: ``docs/reproduction.md``.

    *Persistent sensors* (``persistence``). Where a direction of ``x0`` is weakly seen by the
    other sensors, an exact answer can call a stretch of a persistently attacked sensor clean:
    the attacked signal crosses the window fit's prediction of it there (within the noise
    tolerance), and a sparsest explanation takes those entries as clean. Kept in, they pull
    the weak direction by their attack divided by its singular value. So a sensor the exact
    window flags in ``persistence · T`` steps in a row is left out of the fusion over the whole
    window (and, through the union, of the lagged filter and of a start or restart from the
    window). This is an assumption about the attacker — that it stays on its sensors — and an
    attacker within ``q`` can turn it against the filter: noise that rotates over the other
    sensors every ``persistence · T`` steps would widen them all (more than ``q`` per step, no
    row left to see ``x0``), and an attack that hops between sensors, run together with noise
    on another, would throw away rows the window called clean. So a sensor is widened only
    within the answer's own bound, ``q`` = the most sensors it flags at one step: at most ``q``
    sensors, longest runs first, and each only if the steps it adds where ``q`` sensors are
    already out (where an attacker within ``q`` cannot be on it) are fewer than the steps it
    was flagged (:func:`secest.filters.fusion.persistent`). Measured against both attacks:
    ``python -m bench.bench_kfse_correction --adaptive``. The default ``PERSISTENCE`` was tuned
    on the MITM scenario's draws; how the figures move with it, on a held-out seed and under an
    attacker who bursts a clean sensor for ``persistence · T`` steps to get it left out:
    ``python -m bench.bench_kfse_correction --persistence``; both in
    ``docs/reproduction.md``.
    """

    def __init__(self, fit: WindowFit, Q: np.ndarray, R: np.ndarray, x0: np.ndarray,
                 P0: np.ndarray, persistence: float | None, rows: object) -> None:
        system = fit.system
        self.fit, self.system, self.horizon = fit, system, fit.horizon
        self._rows = rows
        self._lag = KalmanFilter(system, Q, R, x0=x0, P0=P0)
        self._run = KalmanFilter(system, Q, R, x0=x0, P0=P0)
        self._chi2 = (None if FUSION_CONSISTENCY is None
                      else float(chi2.ppf(FUSION_CONSISTENCY, system.n_states)))
        #: ``persistence`` as a run length in steps (None: off)
        self._run_length = (None if persistence is None
                            else max(2, math.ceil(persistence * self.horizon - 1e-9)))
        self._eye = np.eye(system.n_states)
        self.reset()

    def reset(self) -> None:
        T, p = self.horizon, self.system.n_sensors
        self._lag.reset()
        #: first row of the lagged filter (its prior x0, P0 is that row's), None while it is
        #: stopped: it starts at an exact window and stops T steps after the last one
        self._lag_from: int | None = None
        self._last_exact = -1
        self._Fr = np.ones((T, p), dtype=bool)
        self._Kr = np.zeros(T, dtype=bool)
        #: the last window's result and its widened flags (:meth:`flags` computes them once)
        self._flags_of: tuple[DecodeResult, np.ndarray] | None = None
        #: the last fused run: (k, the entries it left out per row, its (x, P) after each row),
        #: to carry it one row on when the next window agrees (:meth:`fuse`)
        self._last_run: tuple | None = None
        #: the lagged filter's (x, P) after its last row, before it predicted on
        self._lag_post: tuple | None = None

    def flags(self, res: DecodeResult) -> np.ndarray:
        """The window's flags with its persistent sensors widened (:func:`persistent`, within
        the most sensors the answer flags at one step), computed once per window: the fusion,
        the union and a start or restart from the window all use them."""
        if self._flags_of is None or self._flags_of[0] is not res:
            q = max(1, int(res.attacked.sum(axis=1).max()))
            self._flags_of = (res, persistent(res.attacked, self._run_length, q))
        return self._flags_of[1]

    def advance(self, k: int, u_prev: np.ndarray | None = None) -> None:
        """Step ``k`` arrives (call before ``y(k)`` enters the rows): row ``k − T``, the rows'
        oldest, leaves the window and enters the lagged filter (with the sensors an exact
        window holding it flagged left out; the whole row if none held it), which predicts on
        to ``x⁻(k−T+1)`` with the input after it; row ``k`` takes its slot. ``u_prev`` is
        ``u(k−1)``: with ``T = 1`` the input after the leaving row is not in the rows yet."""
        T, lag = self.horizon, self._lag
        j = k - T  # the row leaving the window
        if self._lag_from is not None and j > self._last_exact:
            # no exact window holds row j (none for more than T steps): the lag stops rather
            # than predict on without data (an unstable A overflows), until the next one
            self._lag_from = None
        slot = k % T  # row j's, and row k's once it has left
        if self._lag_from is not None and j >= self._lag_from:
            if self._Kr[slot]:  # no record: x, P only
                lag._correct(self._rows.window_rows[0], self._Fr[slot])
            self._lag_post = (lag._x, lag._P)  # x(j), for fuse's carry of the last run
            if T == 1:  # u(j) = u(k−1): the rows take it with y(k), after this call
                u_j = u_prev
            else:
                U = self._rows.window_inputs
                u_j = None if U is None else U[0]
            lag._predict(u_j)  # x(j) → x⁻(j+1) with u(j)
            lag.k += 1
        self._Kr[slot] = False

    def fuse(self, res: DecodeResult, k: int, test: bool) -> tuple[np.ndarray, np.ndarray] | None:
        """The exact window ``k−T+1 … k``: its flags (persistent sensors widened) join the
        union of its rows, and the estimate of ``x(k)`` is the lagged filter's prediction of
        ``x(k−T+1)`` carried on over the window's rows without those entries; None if fewer than
        n rows are left or, with ``test``, they fail the χ² consistency test (rows that do not
        determine ``x0`` alone are fused: the prediction covers the rest)."""
        T, s = self.horizon, k - self.horizon + 1  # s: the window's first row
        attacked = self.flags(res)
        # an entry any exact answer flagged stays out of the lagged filter
        slots = np.arange(s, k + 1) % T
        self._Fr[slots] = (self._Fr[slots] & self._Kr[slots, None]) | attacked | res.missing
        self._Kr[slots] = True
        self._last_exact = k
        lag, run = self._lag, self._run
        if self._lag_from is None:  # (re)start the lagged filter at the window's first row
            lag.reset()
            self._lag_from = s
        # the window's rows need not determine x0 alone: the lagged filter's prior covers the
        # directions they do not see (a sensor lost for good: p_x under GPS spoofing)
        info = self.fit.info(res, attacked, process_noise=True, full_rank=False)
        if info is None:
            return None
        H, z = info
        # the lagged filter holds x⁻(s): the prior where it starts here, else its prediction
        x, P = lag._x, lag._P
        # the window as a measurement z = H x0 + v, v ~ N(0, I): one Kalman update
        n = self.system.n_states
        S = H @ P @ H.T + self._eye  # S = H P Hᵀ + I
        nu = z - H @ x  # ν = z − H x⁻
        # one Cholesky solve S [Kᵀ | a] = [H P | ν]: the gain and S⁻¹ ν of the χ² test
        _, sol, info = _dposv(S, np.column_stack((H @ P, nu)))
        if info != 0:  # S not positive definite to rounding: solve it the general way
            sol = np.linalg.solve(S, np.column_stack((H @ P, nu)))
        if test and self._chi2 is not None and nu @ sol[:, n] > self._chi2:
            return None  # νᵀ S⁻¹ ν beyond the quantile: the window or the lag is wrong
        # the estimate: a copy of the lagged filter run over rows s … k with this window's
        # flags (the process noise inside the window enters as it does in any Kalman filter)
        out = attacked | res.missing  # what the run leaves out, per row
        last, post = self._last_run, self._lag_post
        Y, U = self._rows.window_rows, self._rows.window_inputs
        if (T > 1 and last is not None and last[0] == k - 1 and s > self._lag_from
                and np.array_equal(last[1][1:], out[:-1])
                and np.array_equal(last[2][0][0], post[0])
                and np.array_equal(last[2][0][1], post[1])):
            # the lagged filter took row s − 1 as the last window's run had it after that row,
            # and rows s … k − 1 are taken as that run took them: this run is that one from
            # its row s on (the same floats), carried one row on
            run._set_state(*last[2][-1])
            run._predict(None if U is None else U[T - 2])  # x(k−1) → x(k) with u(k−1)
            run._correct(Y[T - 1], attacked[-1])
            states = last[2][1:] + [(run._x, run._P)]
        else:
            run._set_state(x, P)
            states = []
            for i in range(T):  # rows s … k
                if i:  # x(s+i−1) → x(s+i) with u(s+i−1)
                    run._predict(None if U is None else U[i - 1])
                run._correct(Y[i], attacked[i])  # NaN entries are missing
                states.append((run._x, run._P))
        self._last_run = (k, out, states)
        return run._x, run._P


def within_attack_model(attacked: np.ndarray, q: int) -> bool:
    """Whether a window's answer explains it within the attack model: at most ``q`` sensors
    flagged at every step of ``attacked`` (T, p). An answer that needs more (an l1 optimum
    that spreads the attack, or a window the model does not fit: the GPS closed-loop model
    under a wrong estimate) is no explanation the model allows, and the filter does not act on
    it (:class:`~secest.filters.SecureKalmanFilter`)."""
    return bool(np.count_nonzero(attacked, axis=1).max(initial=0) <= q)


def persistent(attacked: np.ndarray, run_length: int | None, q: int | None = None) -> np.ndarray:
    """``attacked`` (T, p) with the sensors flagged in ``run_length`` steps in a row flagged at
    every step (``persistence``; the array itself when none is, or ``run_length`` is None).

    With ``q`` (the attack model's bound: at most ``q`` sensors attacked per step), at most
    ``q`` sensors are widened, taken in order of their longest run (ties: the lower index), and
    a sensor only if the widening keeps the model at most of the steps it adds: the steps where
    it was not flagged and ``q`` sensors already are (counting those widened before it) must be
    fewer than the steps it was flagged. Without ``q``, every such sensor is widened.
    """
    if run_length is None:
        return attacked
    T, p = attacked.shape
    # runs of True per sensor: a column of the padded (p, T + 2) array rises at a run's first
    # step and falls after its last; rises and falls alternate, so they pair in order
    padded = np.zeros((p, T + 2), dtype=np.int8)
    padded[:, 1:-1] = attacked.T
    edges = np.diff(padded, axis=1).ravel()
    starts, ends = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
    keep = ends - starts >= run_length
    long = starts[keep] // (T + 1)
    if long.size == 0:
        return attacked
    if q is not None:
        longest = np.zeros(p, dtype=np.int64)
        np.maximum.at(longest, long, (ends - starts)[keep])
        candidates = np.flatnonzero(longest)
        count = attacked.sum(axis=1)  # sensors out per step, as widening proceeds
        chosen = []
        for i in candidates[np.lexsort((candidates, -longest[candidates]))]:
            if len(chosen) == q:
                break
            added = ~attacked[:, i]
            # an attacker within q per step cannot be on sensor i at a step where q others
            # already are: such steps are evidence against i being attacked throughout
            against = int(np.count_nonzero(added & (count >= q)))
            if against < T - int(added.sum()):
                chosen.append(i)
                count = count + added
        long = np.array([i for i in chosen if not attacked[:, i].all()], dtype=np.int64)
        if long.size == 0:
            return attacked
    out = attacked.copy()
    out[:, long] = True
    return out
