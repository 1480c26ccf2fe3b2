"""KF+SE: a Kalman filter behind a secure decoder (Algorithm 1 of the paper, and better uses of it).

``SecureKalmanFilter`` decodes the window of the last ``T`` measurements (with its own
:class:`secest.StreamingDecoder`, or with a result handed in by a caller that decodes once for
several estimators), then runs the predict / update of an inner :class:`KalmanFilter` with what
the decoder found; what it does with the whole window (the start from its fit, the fusion of
exact windows) is :mod:`secest.filters.fusion`.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping

import numpy as np

from .._validation import InputError, as_array, as_int, as_positive_float, readonly
from .._validation import as_float_array as _as_float_array
from ..analysis import max_correctable
from ..decoders import DEFAULT_METHOD, METHODS, DecodeResult, StreamingDecoder
from ..systems import LTISystem
from .batch import run_batch
from .fusion import (
    FUSION_CONSISTENCY,
    PERSISTENCE,
    WindowFit,
    WindowFusion,
    WindowRows,
    within_attack_model,
)
from .gated import DEFAULT_GATE, GatedKalmanFilter
from .kalman import KalmanFilter
from .records import Estimate, FilterTrace, SteadyState

__all__ = ["ATTACK_SIGMAS", "CORRECTIONS", "FUSIONS", "FUSION_CONSISTENCY", "PERSISTENCE",
           "STARTS", "SecureKalmanFilter"]

#: Default threshold of :class:`SecureKalmanFilter`: ``|ê_i(k)| > ATTACK_SIGMAS · sqrt(R_ii)``
#: flags sensor ``i`` as attacked at step ``k``.
ATTACK_SIGMAS = 4.0
#: What :class:`SecureKalmanFilter` does with the decoded attack ``ê(k)`` (see its Notes).
CORRECTIONS = ("drop-flagged", "subtract-flagged", "subtract-all")
#: Where :class:`SecureKalmanFilter` starts from once the first window is decoded (see its Notes).
STARTS = ("window", "consistent", "prior")
#: What :class:`SecureKalmanFilter` does with a window an exact method answered (see
#: :class:`secest.filters.fusion.WindowFusion`).
FUSIONS = ("window", "none")
#: ``start="window"``: after this many steps in a row in which the gate threw out a sensor the
#: decoder judged clean, the filter restarts from the next window whose answer is within the
#: attack model (it had lost the clean data; PX4 EKF2 resets to GPS after a rejection timeout in
#: the same spirit).
RESTART_AFTER = 10
#: Without an attack-model bound (``q=None``), the methods whose answers the filter fuses and
#: restarts from: a verified sparsest explanation (an l1 optimum can put the attack on clean
#: sensors, and restarting from it throws a good filter away: measured on the MITM draws)
EXACT_METHODS = ("l0",)

_OWN = object()  # step(): decode with the filter's own decoder


class SecureKalmanFilter:
    """Kalman filter behind a secure decoder: KF+SE (Algorithm 1 of the paper, and better uses).

    Each :meth:`step` adds ``y(k)`` (and ``u(k−1)``) to the decoder's window of the last
    ``horizon`` steps. Once the window is full it is decoded (by a
    :class:`secest.StreamingDecoder`, which warm-starts each window from the last, or by the
    caller, who passes the result as ``decoded``); the newest row of the attack estimate,
    ``ê(k)``, and the sensors it flags decide what the inner Kalman filter's update sees.

    Parameters
    ----------
    system : LTISystem
        The model ``(A, C, B)`` of both the decoder's window and the Kalman filter: the window is
        ``Y = Φ x(k−T+1) + Γ U + E`` with the known inputs ``U``. For the paper's autonomous
        closed loop pass ``A = A0 + B G`` and no ``B``; for a reference-tracking loop either the
        closed loop ``(A0 + BG, C, B)`` with the input ``−G x_r`` or the open loop
        ``(A0, C, B)`` with the applied inputs (see :func:`secest.simulate.simulate_tracking`).
    Q, R, x0, P0
        As for :class:`KalmanFilter`.
    horizon : int
        Window length ``T`` (e.g. Theorem 1's, from :func:`secest.analyze`).
    method : str or None, optional
        Decoding method of the filter's own decoder; default the decoder's default (the fastest
        exact l1 method). None: the filter has no decoder, and every :meth:`step` is given the
        window's result as ``decoded`` (a caller decoding once for several estimators).
    correction : {"drop-flagged", "subtract-flagged", "subtract-all"}, optional
        What to do with ``ê(k)`` (see Notes). Default ``"drop-flagged"``.
    attack_tol : float or array_like of shape (n_sensors,), optional
        Sensor ``i`` is flagged attacked at ``k`` when ``|ê_i(k)| > attack_tol_i``. Default
        ``ATTACK_SIGMAS · sqrt(R_ii)`` (4 σ of the sensor's noise). One number is also the own
        decoder's ``attack_tol``, so the result's ``attacked[-1]`` *is* the filter's
        ``flagged``; pass the same number to a decoder whose results you hand in.
    gate : float or None, optional
        The inner filter is a :class:`GatedKalmanFilter` with this gate (default
        ``DEFAULT_GATE``, 5 σ), applied to the corrected measurements: it catches what the
        decoder misses. None: a plain Kalman filter, as in the paper.
    start : {"window", "consistent", "prior"}, optional
        ``"window"`` (default): at the first decoded window the filter restarts from the
        weighted least-squares fit of the window's rows judged clean (see Notes).
        ``"consistent"``: the same at the first window whose answer is within the attack model
        (``q``, below), for a model the windows may not fit. ``"prior"``: it carries on from
        ``x0, P0`` through the unprotected first window, as in the paper.
    restart_after : int or None, optional
        Unless ``start="prior"``: after this many steps in a row in which the gate threw out a
        sensor the decoder judged clean, restart from the next window whose answer is within
        the attack model. Default ``RESTART_AFTER`` (10); None: never.
    fusion : {"window", "none"}, optional
        ``"window"`` (default): at every window whose answer is within the attack model, the
        estimate is the fusion of that window's clean rows with a lagged filter over the rows
        that have left the window (:class:`~secest.filters.fusion.WindowFusion`); between such
        windows the filter runs as ``correction``, ``gate`` and ``start`` say. ``"none"``:
        never (the filter of ``correction``, ``gate`` and ``start`` alone).
    q : int, optional
        The attack model's bound on sensors attacked per step. With it, a window's answer that
        flags more than ``q`` sensors at any step is not acted on: its flags are not used (the
        step is the gated filter's), and no start, restart or fusion comes from it; every
        answer within it (l1's too) is. Default None: no bound, every answer's flags are
        used and only l0 answers (``EXACT_METHODS``) are fused and restarted from; with
        ``start="consistent"`` the default is ``max_correctable(n_sensors)``, the most any
        decoder can correct.
    decoder_options : mapping, optional
        Options of the decoding method, passed to :class:`secest.StreamingDecoder` (e.g.
        ``{"tol": 4 * sigma}`` for ``method="l0"`` under noise).
    decoded_by : str, optional
        With ``method=None``: the method whose results the caller will hand in, when it knows
        it (the primary method, when another stands in where it has no answer). Without a
        bound ``q`` only an exact method's windows are fused (``EXACT_METHODS``), so a filter
        fed another method's results holds no window rows. Default None: any method.

    Raises
    ------
    InputError
        For a bad model or covariance, an unknown ``method`` or ``correction``, a bad
        ``attack_tol``, or a ``horizon`` with which Φ has rank < n.

    Notes
    -----
    *Step convention.* Steps count from 0; the decoder runs from ``k = T − 1`` on, the first step
    at which the window ``y(k−T+1) … y(k)`` is full. (The paper writes "``k ≥ T``", counting from
    1; the meaning, "the decoder always has ``T`` measurements", is the same.) Before that
    ``ê(k) = 0``, so the filter is the plain Kalman filter, and an attack already on during
    those first steps reaches it unopposed (with a small ``Q`` the filter is slow to forget it).

    *What is done with ê(k).* With noise the decoded ``ê(k)`` is ``e(k)`` plus noise on the
    attacked sensors and the window fit's residual (noise-sized, not zero) on the others. A
    sensor is *flagged* when ``|ê_i(k)| > attack_tol_i``.

    - ``"drop-flagged"`` (default): leave the flagged sensors out of the update, as if missing;
      the others reach the filter untouched.
    - ``"subtract-flagged"``: ``ỹ_i = y_i − ê_i`` where flagged, ``y_i`` elsewhere. A flagged
      sensor is thereby replaced by the window's fit ``C_i x̂_SE(k)``, which is built from the
      other sensors' data and errs by the secure estimate's error, correlated in time; the filter
      trusts it as a fresh measurement of noise ``R_ii``, which it is not.
    - ``"subtract-all"``: the paper's literal ``ỹ = y − ê``: every sensor replaced by the fit.

    Without noise all three agree on the attacked sensors' information; with no attack and no
    false alarm, the two flagged variants are exactly the Kalman filter.

    *What the decoder knows beyond ê(k).* Before the first window is full the filter has only
    the prior and attacked data; the decoder then knows which rows of the whole window are clean.
    ``start="window"`` uses it: ``x0`` is refitted by weighted least squares on those rows,
    ``δ = argmin ‖W(Φ_S δ − Ê_S)‖`` (``r_S − Φ_S x0 = Ê_S``; an l0 answer is one point of the
    noise-level set, not the least-squares point), with covariance ``(Φ_Sᵀ R_S⁻¹ Φ_S)⁻¹``, and
    both are carried to the window's end: the filter restarts as if it had dropped exactly the
    flagged entries from step 0. From then on the flagged sensors are dropped and the gate
    catches what the flags miss. If the gate keeps rejecting sensors the decoder calls clean, the
    filter has lost the clean data, and it restarts from an exact answer (``restart_after``); a
    start from an l1 window is replaced by the first exact answer (with a bound ``q``: the
    answers within it are the exact ones).

    *Answers outside the attack model* (``q``). An answer that flags more than ``q`` sensors
    at some step is no explanation the attack model allows: an l1 optimum that spreads the
    attack over more sensors than were attacked, or a window the model does not fit (GPS
    spoofing with the paper's closed-loop model: the truth's input is ``G (x̂ − x_r)``, so a
    window is off-model by ``B G (x̂ − x)``, and its l1 answer flags most sensors; measured in
    docs/reproduction.md). Given the bound (``q``; ``start="consistent"`` implies it), the
    filter does not act on such an answer: its flags are not used (dropping most sensors
    leaves the filter blind; the gate alone guards the step), and no restart or
    fusion comes from it; ``start="window"`` still starts from the first window,
    ``start="consistent"`` waits for one within the model. Every answer within it, l1 or l0,
    is acted on. Without the bound (the default but for ``"consistent"``) every answer's flags
    are used and only l0 answers are fused or restarted from: on the MITM scenario's l1 row
    and the PX4 replay (whose l1 answers exceed ``q``) the flags do better than the gate alone.
    The paper's Algorithm 1 is
    ``correction="subtract-all", gate=None, start="prior", fusion="none"`` (with the default l1
    method).
    Measured comparisons: ``bench/bench_kfse_correction.py`` (random systems, and ``--mitm``
    for the MITM scenario) and ``docs/reproduction.md``.

    *Fusing an exact window* (``fusion="window"``) and *persistent sensors*
    (``persistence``): what the fusion does, why, and what it assumes of the attacker are the
    Notes of :class:`secest.filters.fusion.WindowFusion`.

    A window whose decode fails (unobservable after dropping missing entries, solver failure)
    gives ``ê(k) = 0``; the step's ``decode_status`` says why. NaN entries are missing in both
    the window's program and the update.
    """

    def __init__(
        self,
        system: LTISystem,
        Q: object,
        R: object,
        horizon: int,
        *,
        x0: object = None,
        P0: object = None,
        method: str | None = DEFAULT_METHOD,
        correction: str = "drop-flagged",
        attack_tol: object = None,
        gate: float | None = DEFAULT_GATE,
        start: str = "window",
        restart_after: int | None = RESTART_AFTER,
        fusion: str = "window",
        persistence: float | None = PERSISTENCE,
        q: int | None = None,
        decoder_options: Mapping[str, object] | None = None,
        decoded_by: str | None = None,
    ) -> None:
        if gate is None:
            self.kf: KalmanFilter = KalmanFilter(system, Q, R, x0=x0, P0=P0)
        else:
            self.kf = GatedKalmanFilter(system, Q, R, x0=x0, P0=P0, gate=gate)
        self.system = system = self.kf.system  # converted once, by the inner filter
        if correction not in CORRECTIONS:
            raise InputError(f"correction must be one of {list(CORRECTIONS)}; got {correction!r}")
        self.correction = correction
        if start not in STARTS:
            raise InputError(f"start must be one of {list(STARTS)}; got {start!r}")
        self.start = start
        if fusion not in FUSIONS:
            raise InputError(f"fusion must be one of {list(FUSIONS)}; got {fusion!r}")
        self.fusion = fusion
        if persistence is not None:
            persistence = as_positive_float("persistence", persistence)
            if persistence > 1:
                raise InputError(f"persistence must be in (0, 1] or None; got {persistence!r}")
        self.persistence = persistence
        self.restart_after = (None if restart_after is None or start == "prior"
                              else as_int("restart_after", restart_after, low=1))
        self.attack_tol = readonly(np.array(self._tolerance(attack_tol), dtype=float))
        uniform = bool(np.all(self.attack_tol == self.attack_tol[0]))
        #: the one tolerance, when it is one number: the decoder flags, the filter reads them
        self._shared_tol = float(self.attack_tol[0]) if uniform else None
        self.method = method
        if decoded_by is not None and (method is not None or decoded_by not in METHODS):
            raise InputError(f"decoded_by must be one of {sorted(METHODS)} with method=None, or "
                             f"None; got decoded_by={decoded_by!r} with method={method!r}")
        if method is None:
            if decoder_options:
                raise InputError("decoder_options were given with method=None (no decoder)")
            self.decoder: StreamingDecoder | None = None
            self.horizon = as_int("horizon", horizon, low=1)
        else:
            self.decoder = StreamingDecoder(
                system, horizon=horizon, method=method, attack_tol=self._shared_tol,
                **dict(decoder_options or {}),
            )
            self.horizon = self.decoder.horizon
        #: the attack model's bound on sensors attacked per step: an answer flagging more at a
        #: step is not acted on (:func:`~secest.filters.fusion.within_attack_model`)
        p = system.n_sensors
        if q is not None:
            self.q: int | None = as_int("q", q, low=0, high=p)
        else:  # "consistent" needs the bound; otherwise none (l0's answers are the trusted)
            self.q = max_correctable(p) if start == "consistent" else None
        # the method of the results the filter acts on (None: any): without the bound, only an
        # exact method's windows are fused, and a filter that will meet none keeps no rows
        fed = method if method is not None else decoded_by
        self._fuse = fusion == "window" and (self.q is not None or fed is None
                                             or fed in EXACT_METHODS)
        kf = self.kf
        # x̂_SE(k) is the result's x_end (the decoder carries x0 to the window's newest step);
        # a window fit carries its correction of x0 with the same map's A^(T−1): the own
        # decoder's, or (method=None, no decoder here) the one LTISystem.propagator builds
        end = None if self.decoder is None else self.decoder.decoder.window_end.power
        self._fit = (WindowFit(system, kf.Q, kf.R, self.horizon, end)
                     if start != "prior" or self._fuse else None)
        # the window's rows, held once: by the own decoder, or here when results are handed in
        self._rows = (WindowRows(self.horizon, system.n_sensors, system.n_inputs)
                      if self._fuse and self.decoder is None else None)
        self._fusion = (WindowFusion(self._fit, kf.Q, kf.R, kf.x0, kf.P0, persistence,
                                     self.decoder if self.decoder is not None else self._rows)
                        if self._fuse else None)
        self.reset()

    def _tolerance(self, attack_tol: object) -> np.ndarray:
        p = self.system.n_sensors
        if attack_tol is None:
            return ATTACK_SIGMAS * np.sqrt(np.diag(self.kf.R))
        arr = _as_float_array("attack_tol", attack_tol)
        if arr.ndim == 0:
            tol = np.full(p, float(as_array("attack_tol", arr.reshape(1), 1)[0]))
        else:
            tol = as_array("attack_tol", attack_tol, 1, (p,), labels=(f"n_sensors={p}",))
        if np.any(tol < 0):
            raise InputError(f"attack_tol must be >= 0; got {attack_tol!r}")
        return tol

    def __repr__(self) -> str:
        s = self.system
        return (
            f"SecureKalmanFilter(n_states={s.n_states}, n_sensors={s.n_sensors}, "
            f"horizon={self.horizon}, method={self.method!r}, correction={self.correction!r}, "
            f"k={self.k})"
        )

    # -- state --------------------------------------------------------------------------------
    @property
    def k(self) -> int:
        return self.kf.k

    @property
    def x(self) -> np.ndarray:
        return self.kf.x

    @property
    def P(self) -> np.ndarray:
        return self.kf.P

    def reset(self) -> None:
        """Return to the prior and empty the window."""
        self.kf.reset()
        if self.decoder is not None:
            self.decoder.reset()
        self._started = self.start == "prior"  # "window": not yet restarted from a window
        self._lost = 0  # steps in a row with a sensor judged clean gated out
        self._start_exact = False  # the start came from an exact method's window
        if self._fusion is not None:
            self._fusion.reset()
        if self._rows is not None:
            self._rows.reset()

    def steady_state(self) -> SteadyState:
        """The inner Kalman filter's steady state (see :meth:`KalmanFilter.steady_state`)."""
        return self.kf.steady_state()

    def steady_state_gain(self) -> np.ndarray:
        """The inner Kalman filter's steady-state gain."""
        return self.kf.steady_state_gain()

    # -- streaming ------------------------------------------------------------------------------
    def step(self, y: object, u: object = None, *, decoded: object = _OWN) -> Estimate:
        """Advance one step of the filter (see the class Notes for the conventions).

        Parameters
        ----------
        y : array_like, shape (n_sensors,)
            Measurement ``y(k)``; NaN entries are missing.
        u : array_like, shape (n_inputs,), optional
            Input ``u(k−1)`` applied since the previous step; None means zero.
        decoded : DecodeResult or None, optional
            The window ending at ``y(k)``, decoded by the caller (None while the window is not
            full); a :class:`secest.StreamingDecoder` on the same system, horizon, inputs and
            ``attack_tol`` gives exactly what the filter's own decoder would. Default: decode
            with the filter's own decoder (required when it has none, ``method=None``).

        Returns
        -------
        Estimate
            With ``attack_estimate`` = ``ê(k)``, ``flagged``, ``decoded``, ``decode_status`` and
            ``x_secure`` filled in.

        Raises
        ------
        InputError
            If ``y`` or ``u`` has the wrong shape or infinite entries, ``u`` is given for a
            system without ``B``, or ``decoded`` is missing or not a DecodeResult.
        """
        return self._step(self.kf._check_y(y), self.kf._check_u(u), decoded)

    def _step(self, y: np.ndarray, u: np.ndarray | None, decoded: object = _OWN) -> Estimate:
        """:meth:`step` on validated ``y`` and ``u`` (a batch run validates once)."""
        kf = self.kf
        if decoded is _OWN:
            if self.decoder is None:
                raise InputError("this filter has no decoder (method=None); pass decoded=")
        elif decoded is not None:
            if not isinstance(decoded, DecodeResult):
                raise InputError("decoded must be a DecodeResult or None; got "
                                 f"{type(decoded).__name__}")
            self._check_decoded(decoded)
        u_prev = u if kf.k > 0 else None  # u(k−1) belongs to the previous row of the window
        if self._fusion is not None:  # row k−T leaves: read before y(k) enters the rows
            self._fusion.advance(kf.k, u_prev)
            if self._rows is not None:
                self._rows.push(y, u_prev)
        # y and u were checked once, above: the decoder takes them unchecked
        res = self.decoder._update(y, None, u_prev) if decoded is _OWN else decoded
        predict = kf.k > 0  # with u(k−1), in the update's call
        flagged, trusted = kf._none, False  # read-only: no decode, no attack
        ok = res is not None and res.success  # an answer with x̂_SE(k) = res.x_end and ê(k)
        if ok:
            flagged, trusted = self._flags(res, flagged, decoded is _OWN)
        # the Estimate's decoder fields, read from res when the record's are (decoder_fields)
        record = (res, flagged, kf._zeros)
        correction = self.correction
        if correction == "drop-flagged":
            est, n_missing, lost = kf._advance(y, u, flagged, True, record, predict)
        else:  # ỹ = y − ê; "subtract-flagged": ỹ_i = y_i − ê_i where flagged
            e_hat = res.last_attack if ok else kf._zeros
            y = y - (e_hat if correction == "subtract-all" else np.where(flagged, e_hat, 0.0))
            est, n_missing, lost = kf._advance(y, u, flagged, False, record, predict)
        if self._fusion is not None and trusted:
            fused = self._fusion.fuse(res, kf.k - 1, test=self._started)
            if fused is not None:
                kf._set_state(*fused)  # the inner filter continues from the fusion
                self._started = self._start_exact = True
                self._lost = 0
                return dataclasses.replace(est, x=fused[0], P=fused[1])
        if n_missing == kf._layout.p:  # nothing reported: the step keeps the prediction
            return est
        if ((not self._started or (trusted and not self._start_exact)) and ok
                and (self.start == "window" or trusted and self.start != "prior")):
            # the first window (with "consistent", the first within the attack model), or the
            # first such after a start from one outside it: the window holds y(k), so its fit
            # replaces this step's update
            if self._start_from_window(res, trusted):
                self._start_exact = trusted
                est = dataclasses.replace(est, x=kf.x, P=kf.P)
        elif self._started and self.restart_after is not None:
            # the gate threw out a sensor the decoder judged clean: the filter may have lost
            # the clean data; after restart_after such steps in a row, restart it from the
            # next window whose answer is within the attack model
            self._lost = self._lost + 1 if lost else 0  # lost: rejected & ~flagged
            if self._lost >= self.restart_after and trusted:
                fit = self._window_fit(res, trusted)
                if fit is not None:
                    kf.restart(*fit)
                    self._lost = 0
                    est = dataclasses.replace(est, x=kf.x, P=kf.P)
        return est

    def _flags(self, res: DecodeResult, none: np.ndarray, own: bool) -> tuple[np.ndarray, bool]:
        """The sensors flagged at the window's newest step (``none`` when the answer is not acted
        on) and whether it is trusted: with the bound ``q``, whether it is within the attack
        model (judged on the flags the filter acts on: its own at per-sensor tolerances, a
        caller's as given); else whether an exact method gave it (``own``: the filter's)."""
        if self.q is None:  # no bound: every answer's flags, l0's answers trusted
            exact = (self.method if own else res.method) in EXACT_METHODS
            if self._shared_tol is not None:  # the decoder's flags, the newest step's alone
                return res.last_attacked, exact
            return readonly(np.abs(res.last_attack) > self.attack_tol), exact  # per-sensor
        # (per-sensor tolerances: the decoder's flags are one number's; the record's arrays are
        # read-only)
        window = res.attacked if self._shared_tol is not None else readonly(
            np.abs(res.attack) > self.attack_tol)
        trusted = within_attack_model(window if self.decoder is not None else res.attacked,
                                      self.q)
        # an answer outside the attack model is not acted on: no flags (the gate alone), no
        # start, restart or fusion from it
        return (window[-1] if trusted else none), trusted

    def _check_decoded(self, res: DecodeResult) -> None:
        """A handed-in result must cover this filter's window: ``(horizon, n_sensors)``."""
        T, p = self.horizon, self.system.n_sensors
        steps, sensors = res.attack.shape  # a DecodeResult's arrays are ndarrays
        if steps != T:
            raise InputError(f"decoded covers {steps} steps; expected horizon={T}")
        if sensors != p or res.x0.shape != (self.system.n_states,):
            raise InputError(f"decoded has {sensors} sensors and {np.size(res.x0)} states; "
                             f"expected n_sensors={p}, n_states={self.system.n_states}")
        if (attacked := res.attacked).dtype != np.bool_ or attacked.shape != (T, p):  # (flags)
            raise InputError(f"decoded.attacked must be a boolean array of shape ({T}, {p}); "
                             f"got {attacked.dtype} of shape {attacked.shape}")
        if (e := res.attack.dtype).kind not in "biuf" or e.itemsize > 8:  # (y − ê: float64)
            raise InputError(f"decoded.attack must be a real array of at most 64 bits; got {e}")

    def _start_from_window(self, res: DecodeResult, trusted: bool) -> bool:
        fit = self._window_fit(res, trusted)
        if fit is None:
            return False
        self.kf.restart(*fit)
        self._started = True
        return True

    def _window_fit(self, res: DecodeResult, trusted: bool
                    ) -> tuple[np.ndarray, np.ndarray] | None:
        """``start="window"``: restart from the least-squares fit of the window's rows judged
        clean (an l0 answer is one point of the noise-level set, not the least-squares point),
        with its covariance, carried to the window's end (:meth:`WindowFit.at_end`). None when
        those rows do not determine ``x0``: the next window is tried."""
        # with the window fusion, an answer within the attack model's flags with its persistent
        # sensors widened (widening an answer outside it can leave the rows all but singular)
        flags = self._fusion.flags(res) if self._fusion is not None and trusted else None
        return self._fit.at_end(res, flags)

    def filter(self, Ys: object, Us: object = None, *, decoded: object = None) -> FilterTrace:
        """Reset, then run :meth:`step` over a batch (as :meth:`KalmanFilter.filter`).

        ``decoded``, if given, is a sequence of ``N`` window results (None where the window is
        not full), handed to the steps in turn instead of decoding with the filter's own
        decoder: how a caller decodes each window once for several estimators.

        Raises
        ------
        InputError
            As :meth:`step`, and if ``decoded`` does not have one entry per row of ``Ys``.
        """
        if decoded is None:
            return run_batch(self, Ys, Us)
        decoded = list(decoded)  # type: ignore[call-overload]
        n_rows = np.shape(Ys)[0] if np.ndim(Ys) else 0
        if len(decoded) != n_rows:
            raise InputError(
                f"decoded has {len(decoded)} entries; expected one per row of Ys ({n_rows})"
            )
        return run_batch(self, Ys, Us, decoded)

