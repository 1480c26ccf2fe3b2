"""The fast exact l1 decoder: predicted basis, a bounded dual simplex on the LAD dual, certificate.

``min_x ‖r − Φ x‖₁`` (the paper's program in LAD form) has the dual ``max rᵀw s.t. Φᵀw = 0,
|w| ≤ 1``: ``n`` equality rows and ``pT`` boxed columns. A basis is ``n`` rows ``B`` of Φ; it fixes
``x = Φ_B⁻¹ r_B`` and, with every other ``w_j`` at the bound ``sign(r_j − φ_jᵀx)``, is always dual
feasible, so the *dual simplex* (Barrodale–Roberts' LAD simplex, with the bound-flipping "long
step" ratio test, priced by dual steepest edge) walks from any basis to the optimum. Each answer
then passes the LP optimality certificate (:mod:`secest.decoders.certificate`) or is re-solved
by HiGHS.

Three paths produce an answer, reported in ``path``:

``"fast-predict"``
    The zero-residual rows were predicted (from the previous window in a stream, or a few IRLS
    steps on a cold window), ``x0`` is fitted on them, and the dual witness is the projection of
    0 onto ``{Φ_Zᵀ w_Z = h} ∩ [−1, 1]^Z`` on those rows (semismooth Newton). Under a sparse true
    attack the optimum is highly degenerate (far more than ``n`` rows fit exactly), and this one
    small solve proves it optimal where a basis-only dual cannot.
``"fast-simplex"``
    The prediction did not certify; the dual simplex pivoted from a start basis: the ``n``
    independent rows nearest the previous window's generic vertex (propagated) when there is
    one, else the exact fit's zero rows that a step along the failed witness's ``λ`` (its proof
    that the fit is not optimal) moves least, else the rows nearest the guess, with the
    previous optimal basis's rows one step on taken first.
``"highs-fallback"``
    Neither certified (iteration limit, numerical trouble): HiGHS on the LAD dual (method ``lad``).

The algorithm is written once in numpy (:mod:`secest.decoders._lad_numpy`, ``engine="numpy"``)
and compiled by numba (:mod:`secest.decoders._fast_numba`, ``engine="numba"``, the default when
installed) as the same steps in loops; the two agree window by window (tested). A batch of
consecutive windows guesses each window's ``x0`` from the last exact fit propagated one step
(``Φ[p:] = Φ[:−p] A``), trying IRLS when that guess fits too few rows; ``threads`` shares a
compiled batch out among cores as they go. Measured speed: ``docs/performance.md`` (``make bench``).
"""

from __future__ import annotations

import os
import threading

import numpy as np

from .._compiled import EntryPointCall
from .._validation import InputError, as_int
from . import _lad_numpy
from ._lad_numpy import (
    BOUND_TOL,
    DEFAULT_IRLS_ITERS,
    DEFAULT_MAX_PIVOTS,
    FAILED,
    NEWTON_ITERS,
    PERTURB_RTOL,
    SIMPLEX,
    ZERO_RTOL,
    FastSolution,
    inverse_row_norms,
    perturbation,
)
from ._numba_layout import (
    INT_HEAD,
    answer_layout,
    float_state_layout,
    int_state_layout,
    prep_layout,
)
from .base import BatchSolution, Guess, Method, Solution, StepAnswer, Window, register_method
from .certificate import CERT_RTOL
from .lad import LAD
from .result import DecodeStatus

__all__ = ["FastLAD", "ZERO_RTOL", "DEFAULT_MAX_PIVOTS", "DEFAULT_IRLS_ITERS", "ENGINES"]

_TINY = np.finfo(float).tiny

#: Message of an answer certified by the fast path (its gap is in ``DecodeResult.gap``).
CERT_MESSAGE = (
    f"certified l1 optimum: duality gap, dual infeasibility and bound violation within "
    f"{CERT_RTOL:.0e}"
)
_PATH = {1: "fast-predict", 2: "fast-simplex"}
#: a compiled step's answer by its code: (path, message), the fields its result takes as they are
_STEP_ANSWERS = {code: (path, CERT_MESSAGE) for code, path in _PATH.items()}
_NO_ROWS = np.empty(0, np.int64)
_empty = np.empty


def _shift_matrix(window: Window) -> np.ndarray | None:
    """``A`` with ``Φ[p:] = Φ[:−p] A`` for a complete window of an LTI system, else None.

    It propagates a window's ``x0`` to the next window of the same trajectory (the batch's
    guess for consecutive windows); None when the window has missing rows or ``Φ[:−p]`` does
    not have rank n.
    """
    Phi, p = window.Phi, window.n_sensors
    rows, n = Phi.shape
    if rows != window.horizon * p or rows - p < n:
        return None
    A, _, rank, _ = np.linalg.lstsq(Phi[:-p], Phi[p:], rcond=None)
    atol = 1e-10 * np.abs(Phi).max()
    if rank < n or not np.allclose(Phi[:-p] @ A, Phi[p:], rtol=1e-8, atol=atol):
        return None
    return np.ascontiguousarray(A)


def _numba_threads() -> int:
    import numba

    return int(numba.config.NUMBA_NUM_THREADS)


#: OpenMP's wait policy for numba's thread pool unless the caller chose one: ``PASSIVE`` puts a
#: pool thread to sleep when a parallel batch ends; libgomp's default spins it for milliseconds,
#: which took a core from whatever ran next (two decoders on two Python threads ran at 0.58–0.73×
#: right after a ``threads=2`` batch: docs/performance.md, "Two cores"). libgomp reads it once,
#: when it loads (numba's first parallel launch), so it is set around that first launch only and
#: the environment restored after it (child processes and later libraries see the caller's); an
#: OpenMP runtime that another library loaded earlier keeps its own.
OMP_WAIT_POLICY = "PASSIVE"
_POOL_LOCK = threading.Lock()
_POOL_STARTED = False


def _parallel(kernel, *args) -> None:
    """``kernel(*args)`` (a parallel batch kernel); the first in the process with
    ``OMP_WAIT_POLICY`` set to :data:`OMP_WAIT_POLICY` when the caller has not set it."""
    global _POOL_STARTED
    if _POOL_STARTED:
        kernel(*args)
        return
    with _POOL_LOCK:
        ours = not _POOL_STARTED and "OMP_WAIT_POLICY" not in os.environ
        if ours:
            os.environ["OMP_WAIT_POLICY"] = OMP_WAIT_POLICY
        try:
            kernel(*args)
        finally:
            _POOL_STARTED = True
            if ours:
                os.environ.pop("OMP_WAIT_POLICY", None)


def _load_numba():
    """The compiled kernels, or None when numba is not installed (the numpy path then runs)."""
    try:
        from . import _fast_numba, _numba_stream  # noqa: F401  (the streaming step too)
    except ImportError:
        return None
    return _fast_numba


#: The window kernel's workspaces by (rows, n): the single-window and streaming kernels run
#: holding the GIL, so one workspace serves every decoder of a shape in a process, and it stays
#: in cache across many streams (the batch kernels carve their own, one per run, and release the
#: GIL: ``decode_many`` on several Python threads runs in parallel)
_WORKSPACES: dict[tuple[int, int], tuple[np.ndarray, np.ndarray]] = {}


def _workspace(kernels, rows: int, n: int) -> tuple[np.ndarray, np.ndarray]:
    ws = _WORKSPACES.get((rows, n))
    if ws is None:
        nf, ni = kernels.work_sizes(rows, n)
        ws = _WORKSPACES[(rows, n)] = (np.empty(nf), np.empty(ni, np.int64))
    return ws


#: ``engine=`` values: ``"auto"`` uses numba when it is installed, else numpy.
ENGINES = ("auto", "numpy", "numba")


@register_method
class FastLAD(Method):
    """``method="fast"``: exact LAD by predicted basis + dual simplex, certified, HiGHS fallback.

    Parameters
    ----------
    window : Window
    max_pivots : int, optional
        Dual simplex pivot limit per window before HiGHS takes over (default 100).
    irls_iters : int, optional
        IRLS steps that predict a cold window's zero-residual rows (default 4).
    engine : {"auto", "numpy", "numba"}, optional
        ``"numba"`` runs the compiled kernels (the optional extra ``secest[fast]``); ``"numpy"``
        the same algorithm in numpy; ``"auto"`` (default) numba when installed. Both certify
        every answer the same way.
    threads : int, optional
        Threads for :meth:`solve_batch` with numba (default 1: one core). More start on that
        many contiguous runs of windows (capped at numba's thread count); a thread whose run is
        done takes the back half of the longest run left, so a slower core or costlier windows
        hold the batch up less. A run's first window starts cold, and where the runs split
        depends on timing, so a window's path can change from run to run: the objective is the
        same (every answer certified), ``x0`` may differ in its last bits (or be another optimal
        point where the optimum is not unique). ``threads=1`` gives the same bits every time.
        The compiled batch releases the GIL either way: decoders called from separate Python
        threads (one per vehicle, say) decode at once.

    Raises
    ------
    InputError
        For a negative option, an unknown engine, or ``engine="numba"`` without numba.
    """

    name = "fast"
    exact_l1 = True
    warm_start = True
    batch = True
    options = ("max_pivots", "irls_iters", "engine", "threads")

    def __init__(
        self,
        window: Window,
        max_pivots: int = DEFAULT_MAX_PIVOTS,
        irls_iters: int = DEFAULT_IRLS_ITERS,
        engine: str = "auto",
        threads: int = 1,
    ) -> None:
        super().__init__(window)
        self.max_pivots = as_int("max_pivots", max_pivots, low=0)
        self.irls_iters = as_int("irls_iters", irls_iters, low=0)
        self.threads = as_int("threads", threads, low=1)
        if engine not in ENGINES:
            raise InputError(f"engine must be one of {list(ENGINES)}; got {engine!r}")
        kernels = _load_numba() if engine != "numpy" else None
        if engine == "numba" and kernels is None:
            raise InputError("engine='numba' needs numba: pip install 'secest[fast]'")
        self._k = kernels
        self.engine = "numba" if kernels is not None else "numpy"
        #: a thread's run of windows is split while this many are left in it (a batch on more
        #: than one thread; ``bench.static_halves`` sets more than a batch holds: static halves)
        self._min_steal = kernels.MIN_STEAL if kernels is not None else 0
        self._fallback: LAD | None = None
        rows, n = window.Phi.shape
        # Φ, Φᵀ, the perturbation, fopt, the column scale and the rows' inverse norms in one
        # buffer (``prep``: one argument of the compiled streaming step), the arrays the
        # kernels take as its views
        o_phit, o_pert, o_fopt, o_cs, o_rinv, size = prep_layout(rows, n)
        prep = np.empty(size)
        self._prep = prep
        self._Phi = prep[:o_phit].reshape(rows, n)
        self._Phi[:] = window.Phi
        self._PhiT = prep[o_phit:o_pert].reshape(n, rows)
        self._PhiT[:] = window.Phi.T
        self._pert = prep[o_pert:o_fopt]
        self._pert[:] = PERTURB_RTOL * perturbation(rows)
        self._fopt = prep[o_fopt:o_cs]
        self._fopt[:] = (ZERO_RTOL, BOUND_TOL, CERT_RTOL)
        self._col_scale = max(float(np.abs(window.Phi).sum(axis=0).max(initial=0.0)), _TINY)
        prep[o_cs] = self._col_scale
        self._rinv = prep[o_rinv:]
        self._rinv[:] = inverse_row_norms(window.Phi)
        self._iopt = np.array([self.max_pivots, self.irls_iters, NEWTON_ITERS,
                               window.n_sensors], np.int64)
        self._shift = _shift_matrix(window)

    @property
    def prepared_bytes(self) -> int:
        """Memory of the matrices prepared for this window (Φ, Φᵀ, perturbation, shift)."""
        arrays = (self._prep, self._shift)
        return int(sum(a.nbytes for a in arrays if a is not None))

    # -- one window -----------------------------------------------------------------------------
    def _numpy_one(self, r, x_guess, x_alt, pref) -> FastSolution | None:
        return _lad_numpy.solve_window(
            self._Phi, r, self._pert, self._col_scale, x_guess=x_guess, x_alt=x_alt, pref=pref,
            max_pivots=self.max_pivots, irls_iters=self.irls_iters)

    def _numba_one(self, r, x_guess, x_alt, pref) -> FastSolution | None:
        k = self._k
        rows, n = self._Phi.shape
        x = np.empty(n)
        w = np.empty(rows)
        attack = np.empty(rows)
        basis = np.empty(n, np.int64)
        figs = np.empty(6)
        use = x_guess is not None
        use_alt = x_alt is not None
        wf, wi = _workspace(k, rows, n)
        code, pivots, zeros = k.window_kernel(
            self._Phi, self._PhiT, self._pert, r, x_guess if use else x, use,
            x_alt if use_alt else x, use_alt, _NO_ROWS if pref is None else pref, self._iopt,
            self._fopt, self._col_scale,
            x, w, attack, basis, figs, wf, wi, self._rinv,
        )
        # the kernel certified its answer; re-check its figures here (they are the certificate)
        if code == FAILED or not max(figs[1], figs[2], figs[3]) <= CERT_RTOL:
            return None
        return FastSolution(x, attack, w, basis if code == SIMPLEX else None, int(code),
                            int(pivots), int(zeros), figs)

    def solve_fast(self, r: np.ndarray, x_guess=None, x_alt=None,
                   pref=None) -> FastSolution | None:
        """The fast path alone on the chosen engine: a certified answer or None. ``pref``: rows
        a start basis takes first (:func:`secest.decoders.base.next_rows`)."""
        if pref is not None:
            pref = np.ascontiguousarray(pref, dtype=np.int64)
        if self._k is not None:
            return self._numba_one(r, x_guess, x_alt, pref)
        return self._numpy_one(r, x_guess, x_alt, pref)

    def stepper(self, A: np.ndarray, decoder) -> CompiledStep | None:
        """The compiled streaming update (numba engine only; see :class:`CompiledStep`)."""
        if self._k is None:
            return None
        return CompiledStep(self, A, decoder)

    def _highs(self, r: np.ndarray) -> Solution:
        if self._fallback is None:
            self._fallback = LAD(self.window)
        sol = self._fallback.solve(r)
        return Solution(sol.x0, sol.status, sol.message, "highs-fallback", sol.attack, sol.gap)

    def solve(self, r: np.ndarray, guess: Guess | None = None) -> Solution:
        """Decode ``r``; ``guess.x0`` predicts an exact fit, ``guess.x_alt`` (a generic vertex)
        seeds the dual simplex's basis, ``guess.basis`` (the previous optimal basis one step on)
        are the rows that basis takes first. They only steer the search: the answer is
        certified."""
        if guess is None:
            fs = self.solve_fast(r)
        else:
            fs = self.solve_fast(r, guess.x0, guess.x_alt, guess.basis)
        if fs is None:
            return self._highs(r)
        objective = float(fs.figures[4]) if fs.figures.size > 4 else float(np.abs(fs.attack).sum())
        return Solution(fs.x0, DecodeStatus.OPTIMAL, CERT_MESSAGE, _PATH[fs.code], fs.attack,
                        fs.gap, fs.basis, fs.zeros, objective)

    # -- many windows at once -------------------------------------------------------------------
    def solve_batch(self, R: np.ndarray) -> BatchSolution:
        """Decode rows of ``R`` (N, rows) at once, in order.

        When the window is complete each window is first guessed from the previous exact fit in
        the batch propagated one step (right when the batch holds consecutive windows of one
        trajectory; otherwise the guess fits too few rows and IRLS runs). With numba one compiled
        loop runs the whole fast path and the certificate window after window, and
        ``threads > 1`` decodes runs of windows in parallel, shared out as the threads go. What
        does not certify goes to HiGHS.
        """
        R = np.ascontiguousarray(R, dtype=float)
        N, rows = R.shape
        n = self._Phi.shape[1]
        X = np.empty((N, n))
        E = np.empty((N, rows))
        gap = np.full(N, np.nan)
        ok = np.zeros(N, dtype=bool)
        codes = np.zeros(N, np.int64)
        objective = None
        if self._k is not None:
            objective = self._numba_batch(R, X, E, codes, gap)
            ok = codes != FAILED
        else:
            sols = _lad_numpy.solve_consecutive(
                self._Phi, R, self._pert, self._col_scale, self._shift, self.window.n_sensors,
                max_pivots=self.max_pivots, irls_iters=self.irls_iters,
            )
            for i, fs in enumerate(sols):
                if fs is not None:
                    X[i], E[i], gap[i], codes[i], ok[i] = fs.x0, fs.attack, fs.gap, fs.code, True
        status = [DecodeStatus.OPTIMAL] * N
        path = list(map(_PATH.get, codes.tolist(), [""] * N))
        message = [CERT_MESSAGE] * N
        for i in np.flatnonzero(~ok):
            sol = self._highs(R[i])
            X[i] = sol.x0
            E[i] = sol.attack if sol.attack is not None else R[i] - self._Phi @ sol.x0
            status[i], path[i], message[i], gap[i] = sol.status, sol.path, sol.message, sol.gap
            if objective is not None:
                objective[i] = np.abs(E[i]).sum()
        return BatchSolution(X, E, tuple(status), tuple(path), tuple(message), gap, objective)

    def _numba_batch(self, R, X, E, codes, gap) -> np.ndarray:
        """The compiled batch into X, E, codes (FAILED: not certified) and gap; returns each
        window's ``‖Ê‖₁`` (the kernel's, as ``solve``'s objective)."""
        k = self._k
        N, rows = R.shape
        n = self._Phi.shape[1]
        W = np.empty((N, rows))
        bases = np.empty((N, n), np.int64)
        pivots = np.empty(N, np.int64)
        zeros = np.empty(N, np.int64)
        fig = np.full((N, 6), np.inf)
        use_shift = self._shift is not None
        A_shift = self._shift if use_shift else np.eye(n)
        outs = (X, W, E, bases, codes, pivots, zeros, fig)
        for lo in range(0, N, k.MAX_WINDOWS):  # (a run's indices are 32-bit; each call cold)
            part = slice(lo, lo + k.MAX_WINDOWS)
            args = (self._Phi, self._PhiT, self._pert, R[part], X[part], False, A_shift,
                    use_shift, self._iopt, self._fopt, self._col_scale,
                    *(a[part] for a in outs), self._rinv)
            chunks = min(self.threads, _numba_threads(), min(N - lo, k.MAX_WINDOWS))
            if chunks > 1:
                _parallel(k.batch_kernel_parallel, *args, chunks, self._min_steal)
            else:
                k.batch_kernel(*args)
        gap[:] = fig[:, 3]  # (the batch loop re-checked each certificate: FAILED if not met)
        return fig[:, 4]


class CompiledStep(EntryPointCall):
    """One ``StreamingDecoder.update`` of a system without known inputs in one compiled call.

    Owns the stream's state (``state``: views ``(Y, ws, xs, bs)`` the ``StreamingDecoder``
    uses as its ring buffer and warm state) packed with the system's ``A`` and the decoder's
    threshold into two flat buffers, so that the compiled
    :func:`secest.decoders._numba_stream.stream_step` takes nine arguments. ``step(y)`` shifts
    the finite row ``y`` into the ring buffer and, when the window is complete, nonzero and
    within ``2**±RESCALE_EXP``, runs what the front end would: the guess from the warm state
    (as ``StreamingDecoder._guess``), the window kernel with its certificate, the warm state's
    update (as ``StreamingDecoder._remember``) and the ``attacked`` flags with the decoder's
    threshold. Returns None when ``y`` has an infinite entry (nothing changed: the caller's
    validation reports it), the kernel's certified answer as a
    :data:`~secest.decoders.base.StepAnswer` (its buffer's views become the result's arrays in
    :meth:`SecureDecoder.result <secest.decoders.secure.SecureDecoder.result>`: no
    ``Solution`` between), else a :class:`StepOutcome`: ``code`` ``GENERAL`` when the caller
    must decode the shifted window through the front end, or HiGHS's answer where the kernel
    did not certify (as in :meth:`FastLAD.solve`). The answers are the front end's: tested
    equal.
    """

    __slots__ = ("GENERAL", "state", "_m", "_run", "_kernel", "_args", "_NOT_FINITE", "_size")

    def __init__(self, method: FastLAD, A: np.ndarray, decoder) -> None:
        from . import _numba_stream as ks
        from .secure import ATTACK_RTOL, RESCALE_EXP

        win = method.window
        T, p = win.horizon, win.n_sensors
        rows, n = method._Phi.shape
        o_xs, o_a, o_pw, o_tol, _, nf = float_state_layout(rows, n)
        o_ws, o_bs, o_basis, _, ni = int_state_layout(n)
        sf, si = np.zeros(nf), np.zeros(ni, np.int64)
        sf[:rows] = np.nan  # the ring buffer starts all NaN
        sf[o_a:o_pw] = np.asarray(A, dtype=float).ravel()
        sf[o_pw:o_tol] = decoder.window_end.power.ravel()
        sf[o_tol] = -1.0 if decoder.attack_tol is None else float(decoder.attack_tol)
        sf[o_tol + 1] = ATTACK_RTOL
        si[:INT_HEAD] = (T, p, RESCALE_EXP, n)
        #: the stream's ring buffer and warm state (views into the packed buffers)
        self.state = (sf[:rows].reshape(T, p), si[o_ws:o_bs], sf[o_xs:o_a].reshape(2, n),
                      si[o_bs:o_basis])
        wf, wi = _workspace(method._k, rows, n)
        self._m = method
        #: the compiled call: numba's dispatcher the first time, its entry point after
        #: (:class:`secest._compiled.EntryPointCall`): every call's arguments have the first's
        #: types (the step's buffers; a C-contiguous writeable float64 row of the stream's
        #: length: ``StreamingDecoder`` passes no other)
        self._kernel = ks.stream_step
        self._run = self._first_call
        self._args = (method._prep, method._iopt, sf, si, wf, wi)
        #: the answer's buffer (x0, x_end, the attack, the figures, the flags): the result's
        self._size = answer_layout(rows, n)[-1]
        self.GENERAL, self._NOT_FINITE = ks.GENERAL, ks.NOT_FINITE

    def __call__(self, y: np.ndarray) -> StepAnswer | StepOutcome | None:
        out = _empty(self._size)
        code = self._run(*self._args, y, out)
        if code > 0:  # certified: read-only before any view of the buffer is taken, so the
            # result's arrays are born frozen (no basis: the step keeps the warm state itself)
            out.setflags(False)  # (write=False: positional, half the keyword's cost)
            return out, _STEP_ANSWERS[code]
        if code < 0:
            return None if code == self._NOT_FINITE else StepOutcome(code, None, False)
        # FAILED: as solve() with this guess, HiGHS answers
        return StepOutcome(code, self._m._highs(self.state[0].reshape(-1)), True)


class StepOutcome:
    """What a compiled step returns where it did not answer itself: the kernel's code, the
    answer (None for ``GENERAL``), and whether it is HiGHS's fallback (the warm state is then
    still to be updated)."""

    __slots__ = ("code", "solution", "fallback")

    def __init__(self, code: int, solution: Solution | None, fallback: bool) -> None:
        self.code = code
        self.solution = solution
        self.fallback = fallback
