"""The gain designed for secure estimation: real poles, eigenvectors seen by every sensor.

``design_secure_gain`` places ``n`` distinct, positive, real poles near reference poles (Theorem
1's hypotheses) and chooses the eigenvectors (:class:`~.eigenstructure.Eigenstructure`) by SLSQP
within a cost and a gain budget relative to the LQR design. The gain is ``G`` of ``u = G x``
(python-control's ``K`` is ``−G``).
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np
import scipy.optimize as sopt

from .._validation import InputError, as_int, as_positive_float, as_rng, freeze_arrays
from ..analysis import (
    CorrectabilityReport,
    SensorLossReport,
    analyze,
    max_correctable,
    sensor_loss_conditioning,
    theorem1_horizon,
)
from ..systems import LTISystem, as_system, is_system
from ._conditioning import ConditioningProblem, maximise_conditioning
from ._margin import MarginConstraints
from ._plant import plant
from .classic import LQRResult, closed_loop_cost, lqr
from .eigenstructure import Eigenstructure, start_coefficients
from .poles import check_reference, reference_poles
from .sensor_loss import SensorLoss

__all__ = ["BUDGET_RTOL", "POLISH_MARGIN", "SecureDesign", "design_secure_gain"]

#: Relative tolerance on constraints (cost and gain budgets) when a design is checked.
BUDGET_RTOL = 1e-6
#: The polishing phase of :func:`design_secure_gain` lowers the cost while keeping this
#: fraction of the best margin found.
POLISH_MARGIN = 0.99
_INNER_SLACK = 1e-4
#: Inner tightening of the budgets and the margin floor for ``objective="conditioning"``.
_CONDITIONING_SLACK = 1e-3
#: SLSQP iterations of each screened start of ``objective="conditioning"``.
SCREEN_ITERS = 50
OBJECTIVES = ("conditioning", "margin")


@dataclass(frozen=True, slots=True)
class SecureDesign:
    """A feedback gain designed for secure estimation, with its LQR reference.

    Attributes
    ----------
    G : ndarray, shape (m, n)
        Gain of ``u = G x``.
    A_closed : ndarray, shape (n, n)
        ``A0 + B G``.
    poles : ndarray, shape (n,)
        Its eigenvalues (real, distinct, in ``(0, 1)``), increasing.
    reference_poles : ndarray, shape (n,)
        The poles the design was kept near.
    report : CorrectabilityReport
        :func:`secest.analyze` of ``(A_closed, C)``.
    margin : float
        Smallest support margin, ``min(report.margins)``.
    max_correctable : int or None
        ``report.max_correctable``.
    horizon : int or None
        ``report.horizon`` (Theorem 1's window for ``max_correctable``).
    cost : float
        :func:`quadratic_cost` of ``G``.
    cost_ratio : float
        ``cost / lqr.cost`` (``≥ 1``).
    gain_norm : float
        ``‖G‖₂``.
    gain_ratio : float
        ``gain_norm / lqr.gain_norm``.
    lqr : LQRResult
        The LQR design with the same ``Q``, ``R``.
    lqr_report : CorrectabilityReport
        :func:`secest.analyze` of ``(lqr.A_closed, C)``.
    objective : str
        ``"conditioning"`` or ``"margin"``: what the optimiser maximised.
    sensor_loss : SensorLossReport
        :func:`secest.analysis.sensor_loss_conditioning` of ``(A_closed, C)`` at the design
        horizon (Theorem 1's for full supports) with ``q = ⌈p/2 − 1⌉`` sensors lost all window
        (the worst sensors named as the plant names them).
    lqr_sensor_loss : SensorLossReport
        The same for the LQR design.
    sigma_min, sigma_horizon, sigma_q, lqr_sigma_min
        Properties: ``sensor_loss.sigma_min`` (the worst persistent-loss ``σ_min``),
        ``.horizon``, ``.q`` and ``lqr_sensor_loss.sigma_min``.
    success : bool
        Whether the design meets every requirement: Theorem 1 applies, every support is full
        (``= p``), both budgets hold, and (``"conditioning"``) the margin is at least the
        floor.
    message : str
        What was achieved, or which requirement failed.
    """

    G: np.ndarray
    A_closed: np.ndarray
    poles: np.ndarray
    reference_poles: np.ndarray
    report: CorrectabilityReport
    margin: float
    max_correctable: int | None
    horizon: int | None
    cost: float
    cost_ratio: float
    gain_norm: float
    gain_ratio: float
    lqr: LQRResult
    lqr_report: CorrectabilityReport
    objective: str
    sensor_loss: SensorLossReport
    lqr_sensor_loss: SensorLossReport
    success: bool
    message: str

    def __post_init__(self) -> None:
        freeze_arrays(self, "G", "A_closed", "poles", "reference_poles")

    @property
    def sigma_min(self) -> float:
        """Worst persistent-loss ``σ_min`` of ``(A_closed, C)`` (``sensor_loss.sigma_min``)."""
        return self.sensor_loss.sigma_min

    @property
    def sigma_horizon(self) -> int:
        """The window of ``sigma_min``: the design horizon."""
        return self.sensor_loss.horizon

    @property
    def sigma_q(self) -> int:
        """Sensors lost all window in ``sigma_min``: ``⌈p/2 − 1⌉``."""
        return self.sensor_loss.q

    @property
    def lqr_sigma_min(self) -> float:
        """``sigma_min`` of the LQR design."""
        return self.lqr_sensor_loss.sigma_min

    def to_dict(self) -> dict:
        """Plain JSON-ready summary of the design and its LQR reference."""
        return {
            "success": self.success,
            "message": self.message,
            "objective": self.objective,
            "sigma_horizon": self.sigma_horizon,
            "sigma_q": self.sigma_q,
            "secure": {
                "G": self.G.tolist(),
                "poles": self.poles.tolist(),
                "reference_poles": self.reference_poles.tolist(),
                "margin": self.margin,
                "max_correctable": self.max_correctable,
                "horizon": self.horizon,
                "cost": self.cost,
                "cost_ratio": self.cost_ratio,
                "gain_norm": self.gain_norm,
                "gain_ratio": self.gain_ratio,
                "sigma_min": self.sigma_min,
                "report": self.report.to_dict(),
            },
            "lqr": {
                "G": self.lqr.G.tolist(),
                "poles": [[float(z.real), float(z.imag)] for z in self.lqr.poles],
                "margin": float(np.min(self.lqr_report.margins)),
                "max_correctable": self.lqr_report.max_correctable,
                "horizon": self.lqr_report.horizon,
                "cost": self.lqr.cost,
                "cost_ratio": 1.0,
                "gain_norm": self.lqr.gain_norm,
                "gain_ratio": 1.0,
                "sigma_min": self.lqr_sigma_min,
                "report": self.lqr_report.to_dict(),
            },
        }


def design_secure_gain(
    A0: object,
    B: object = None,
    C: object = None,
    Q: object = None,
    R: object = None,
    *,
    poles: object = None,
    cost_budget: float = 2.0,
    gain_budget: float | None = 2.0,
    max_shift: float = 0.02,
    min_separation: float = 0.003,
    pole_gap: float = 0.01,
    objective: str = "conditioning",
    margin_floor: float = 0.01,
    horizon: int | None = None,
    n_starts: int | None = None,
    maxiter: int = 300,
    polish: bool = True,
    rng: object = 0,
) -> SecureDesign:
    """Feedback gain whose closed loop suits secure estimation, near the LQR design.

    The closed loop ``A0 + B G`` gets ``n`` distinct, positive, real poles within ``max_shift``
    of reference poles (Theorem 1 applies, and the l0 decoder keeps its shortcut), and
    eigenvectors ``v_i`` chosen to maximise

    - ``objective="conditioning"`` (default): the worst persistent-loss ``σ_min`` — the
      smallest singular value of Φ (``horizon`` steps) without the rows of any ``q`` sensors,
      ``q = ⌈p/2 − 1⌉``: with sensor noise ``σ`` an attacker holding those sensors leaves ``x0``
      known to ``σ / σ_min`` at best — with the support margin kept at least ``margin_floor``;
    - ``objective="margin"``: the smallest support margin ``min_{i,j} |(C v_i)_j| / ‖C v_i‖₂``
      (the earlier design: full support, but blind in practice when a coupling is small);

    subject, both, to

    - ``cost_ratio = J(G) / J(G_lqr) ≤ cost_budget``, where ``J`` is :func:`quadratic_cost`
      (``trace X``, ``X = A_clᵀ X A_cl + Q + Gᵀ R G``: the expected LQR cost from
      ``x0 ~ N(0, I)``) and ``G_lqr`` is :func:`lqr` with the same ``Q``, ``R``;
    - ``‖G‖₂ ≤ gain_budget · ‖G_lqr‖₂`` (skipped when ``gain_budget`` is None);
    - neighbouring poles at least ``min_separation`` apart.

    A positive margin means full support, so Theorem 1 gives the most any design can reach,
    ``q = ⌈p/2 − 1⌉``. The budgets are the trade-off: a larger ``cost_budget`` buys a better
    conditioned window (better attack correction under noise) for worse control; the optimiser
    spends the whole budget when it helps.

    Parameters
    ----------
    A0 : array_like, shape (n, n), or LTISystem or python-control StateSpace
        Open-loop state matrix; ``(A0, B)`` must be controllable. A system brings its ``B``
        and ``C`` (e.g. ``quadrotor().open_loop("p_x", …)``); give the rest by keyword.
    B : array_like, shape (n, m)
    C : array_like, shape (p, n)
        The sensors the secure estimator will see.
    Q, R : array_like, optional
        LQR weights for the reference design and the cost; identity when omitted (the
        quadrotor's are ``quadrotor().Q`` and ``.R``).
    poles : array_like, shape (n,), optional
        Reference poles (distinct, real, in ``(0, 1)``); default :func:`reference_poles` of the
        LQR poles with ``gap=pole_gap`` and ``max_pole = 0.999 − max_shift``.
    cost_budget : float
        Largest allowed ``cost_ratio`` (``> 1``).
    gain_budget : float or None
        Largest allowed ``‖G‖₂ / ‖G_lqr‖₂``.
    max_shift : float
        How far each pole may move from its reference pole.
    min_separation : float
        Smallest distance kept between neighbouring poles (must be below the reference gap).
    pole_gap : float
        Spacing of the default reference poles.
    objective : {"conditioning", "margin"}
        What to maximise (above).
    margin_floor : float
        Smallest support margin ``"conditioning"`` accepts.
    horizon : int, optional
        Window length of ``σ_min``; default Theorem 1's horizon for full supports and
        ``q = ⌈p/2 − 1⌉`` (the design's own horizon when it succeeds).
    n_starts : int, optional
        Optimiser starts (SLSQP from the ``place`` eigenvectors, perturbed at random); default
        6 for ``"conditioning"`` (each screened for ``SCREEN_ITERS`` iterations, the best by
        merit then refined for ``maxiter``), 3 for ``"margin"`` (each run for ``maxiter``).
    maxiter : int
        SLSQP iterations per start (``"margin"``) or of the refinement (``"conditioning"``).
    polish : bool
        ``"margin"`` only: after the margin is maximised, lower the cost as far as keeping
        ``POLISH_MARGIN`` (99 %) of that margin allows (a second SLSQP run from the best start).
    rng : Generator, int or None
        Seed of the start perturbations; the result is deterministic for a given seed.

    Returns
    -------
    SecureDesign
        ``success`` is False (and ``message`` says why) when no start met every requirement;
        the best start is returned all the same.

    Raises
    ------
    InputError
        If a shape or weight is wrong, a budget is not sensible, the reference poles are not
        distinct, real and inside ``(0, 1)`` with room for ``max_shift``, or ``(A0, B)`` is not
        controllable at a reference pole.

    Notes
    -----
    ``scipy.signal.place_poles`` alone keeps decoupled axes decoupled (supports stay low). Here
    the eigenvector of pole ``λ_i`` is ``v_i = N_x(λ_i) c_i``, with ``[N_x; N_u]`` a basis of the
    null space of ``[A0 − λ_i I, B]``, and ``G = W V⁻¹`` (``W`` the ``N_u c_i``). SLSQP works on
    the pole shifts and the ``c_i`` with analytic gradients, from the ``place`` design's
    eigenvectors perturbed for each start. ``"margin"`` is an epigraph form (maximise ``t`` with
    every normalised entry ``≥ t``); ``"conditioning"`` maximises a smooth minimum of
    ``log σ_S`` over the sensor sets (:class:`~.sensor_loss.SensorLoss`, gradient through
    ``d(A^k)`` in the eigenbasis) with a smooth minimum of the entries above the floor, and
    keeps the best point that meets every requirement. The cost inside the loop uses the
    eigenbasis (``X = V⁻ᵀ[(VᵀSV) ∘ 1/(1 − λ_iλ_j)]V⁻¹``). The reported numbers are recomputed
    independently (``eig``, ``solve_discrete_lyapunov``, :func:`secest.analyze`,
    :func:`secest.analysis.sensor_loss_conditioning`).

    Examples
    --------
    >>> from secest.design import design_secure_gain
    >>> from secest.models import quadrotor
    >>> quad = quadrotor()
    >>> plant = quad.open_loop("p_x", "p_y", "p_z", "theta_x", "theta_y")
    >>> d = design_secure_gain(plant, Q=quad.Q, R=quad.R)
    >>> d.max_correctable, d.horizon, d.sigma_min > 1e-2, d.cost_ratio <= 2.0
    (2, 46, True, True)
    """
    # the worst sensors of the sensor-loss figures named as the plant names them
    names = as_system(A0).sensor_names if is_system(A0) else None
    A0, B, C = plant(A0, B, C, need_C=True)
    n, m = B.shape
    cost_budget = as_positive_float("cost_budget", cost_budget)
    if cost_budget <= 1.0:
        raise InputError(f"cost_budget must exceed 1 (LQR is the cost optimum); got {cost_budget}")
    if gain_budget is not None:
        gain_budget = as_positive_float("gain_budget", gain_budget)
    max_shift = as_positive_float("max_shift", max_shift)
    min_separation = float(as_positive_float("min_separation", min_separation))
    pole_gap = as_positive_float("pole_gap", pole_gap)
    if objective not in OBJECTIVES:
        raise InputError(f"objective must be one of {OBJECTIVES}; got {objective!r}")
    margin_floor = as_positive_float("margin_floor", margin_floor)
    p = C.shape[0]
    q = max_correctable(p)
    T = (theorem1_horizon([p] * n, p, q) if horizon is None
         else as_int("horizon", horizon, low=1))
    if n_starts is None:
        n_starts = 6 if objective == "conditioning" else 3
    n_starts = as_int("n_starts", n_starts, low=1)
    maxiter = as_int("maxiter", maxiter, low=1)
    gen = as_rng(rng)

    ref_lqr = lqr(A0, B, Q, R)
    Q, R = ref_lqr.Q, ref_lqr.R
    if poles is None:
        ref = reference_poles(ref_lqr.poles, gap=pole_gap, max_pole=0.999 - max_shift,
                              min_pole=max_shift + 1e-3)
    else:
        ref = check_reference(poles, n, max_shift)
    if n > 1 and np.diff(ref).min() <= min_separation:
        raise InputError(
            f"min_separation={min_separation} must be below the smallest reference-pole gap "
            f"{np.diff(ref).min():.4g}"
        )
    big = float(np.abs(B).max())  # B's scale: the same for every reference pole
    for lam in ref:
        rank = np.linalg.matrix_rank(np.hstack([A0 - lam * np.eye(n), B]))
        if rank < n and big > 0 and np.linalg.matrix_rank(
                np.hstack([A0 - lam * np.eye(n), B / big])) == n:  # the scale, not the plant
            raise InputError(
                f"B is scaled too far from A0 for the eigenstructure design (max |B| = "
                f"{big:.3g}: the rank of [A0 - λI, B] at the reference pole {lam:.6g} is lost "
                "in rounding); expected an input matrix scaled nearer 1 (rescale the inputs)"
            )
        if rank < n:
            raise InputError(
                f"(A0, B) is not controllable at the reference pole {lam:.6g}: rank "
                f"[A0 - λI, B] = {rank}; expected n_states={n}"
            )

    c0 = start_coefficients(A0, B, ref, gen)
    es = Eigenstructure(A0, B, C, Q, R, ref, c0)
    # the LQR reference's report and conditioning do not depend on G: computed once here
    # rather than for every candidate _assess judges
    lqr_report = analyze(LTISystem(ref_lqr.A_closed, C))
    lqr_loss = sensor_loss_conditioning(LTISystem(ref_lqr.A_closed, C, sensor_names=names), T, q)
    judge = {"objective": objective, "margin_floor": margin_floor, "horizon": T, "q": q,
             "cost_budget": cost_budget, "gain_budget": gain_budget,
             "lqr_report": lqr_report, "lqr_loss": lqr_loss, "names": names}
    if objective == "conditioning":
        cond = ConditioningProblem(es, SensorLoss(C, T, q), ref_lqr, cost_budget=cost_budget,
                                   gain_budget=gain_budget, min_separation=min_separation,
                                   margin_floor=margin_floor, max_shift=max_shift,
                                   inner=_CONDITIONING_SLACK)
        z = maximise_conditioning(cond, gen, n_starts=n_starts, screen_iters=SCREEN_ITERS,
                                  maxiter=maxiter)
        if z is None:  # no feasible point met: the margin design, judged the same way
            judge["message"] = "no start met every requirement; the margin design instead"
        else:
            return _assess(es.evaluate(z)["G"], A0, B, C, Q, R, ref, ref_lqr, **judge)
    # budgets tightened a little inside the optimiser, so that its small infeasibilities stay
    # within the budgets the result is judged by
    problem = MarginConstraints(es, ref_lqr, cost_budget * (1 - _INNER_SLACK),
                           None if gain_budget is None else gain_budget * (1 - _INNER_SLACK),
                           min_separation)
    # SLSQP works on y = [δ / max_shift, a, t] so that every variable is of order one.
    scale = np.ones(es.n_free + 1)
    scale[:n] = max_shift
    y_bounds = [(-1.0, 1.0)] * n + [(None, None)] * (n * (m - 1))
    constraint = [{"type": "ineq", "fun": lambda y: problem.values(y * scale),
                   "jac": lambda y: problem.jacobian(y * scale) * scale}]
    grad_t = np.zeros(es.n_free + 1)
    grad_t[-1] = -1.0

    def solve(objective, gradient, z0, t_low):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            sol = sopt.minimize(lambda y: objective(y * scale), z0 / scale,
                                jac=lambda y: gradient(y * scale) * scale, method="SLSQP",
                                bounds=y_bounds + [(t_low, 1.0)], constraints=constraint,
                                options={"maxiter": maxiter, "ftol": 1e-10})
        z = sol.x * scale
        try:
            G = es.evaluate(z[:-1])["G"]
        except np.linalg.LinAlgError:
            return None, z
        if not np.isfinite(G).all():
            return None, z
        return _assess(G, A0, B, C, Q, R, ref, ref_lqr, **judge), z

    # Phase 1: maximise t subject to every normalised entry >= t and the budgets.
    candidates = []
    for start in range(n_starts):
        spread = 0.02 if start == 0 else 0.1
        z0 = np.concatenate([np.zeros(n), gen.normal(scale=spread, size=n * (m - 1)), [0.0]])
        design, z = solve(lambda z: -z[-1], lambda z: grad_t, z0, 0.0)
        if design is not None:
            candidates.append((design, z))
    if not candidates:
        raise InputError("design_secure_gain: no start gave an invertible eigenvector matrix")
    # feasible first, then the largest margin, then the lowest cost
    best, z_best = max(candidates, key=lambda c: (c[0].success, c[0].margin, -c[0].cost_ratio))
    if not (polish and best.success):
        return best
    # Phase 2: the lowest cost that keeps POLISH_MARGIN of the margin.
    t_keep = POLISH_MARGIN * min(float(z_best[-1]), best.margin)
    z0 = z_best.copy()
    z0[-1] = max(z0[-1], t_keep)
    polished, _ = solve(problem.cost_ratio, problem.cost_ratio_grad, z0, t_keep)
    if polished is not None and polished.success and polished.cost_ratio < best.cost_ratio:
        return polished
    return best


def _assess(G, A0, B, C, Q, R, ref, ref_lqr, *, objective, margin_floor, horizon, q,
            cost_budget, gain_budget, lqr_report, lqr_loss, names, message=None
            ) -> SecureDesign:
    """Recompute every reported number of ``G`` independently and judge the requirements
    (``lqr_report``, ``lqr_loss``: the LQR reference's, computed once by the caller; ``names``:
    the plant's sensor names or None)."""
    A_cl = A0 + B @ G
    p = C.shape[0]
    report = analyze(LTISystem(A_cl, C))
    loss = sensor_loss_conditioning(LTISystem(A_cl, C, sensor_names=names), horizon, q)
    sigma = loss.sigma_min
    poles = np.sort(np.linalg.eigvals(A_cl).real)
    cost = closed_loop_cost(A_cl, G, Q, R)
    cost_ratio = cost / ref_lqr.cost
    gain_norm = float(np.linalg.norm(G, 2))
    gain_ratio = gain_norm / ref_lqr.gain_norm
    margin = float(np.min(report.margins))
    problems = []
    if not report.theorem_applies:
        problems.append("Theorem 1 does not apply (" + "; ".join(report.reasons[:-1]) + ")")
    if int(report.supports.min()) < p:
        problems.append(f"some support is below p={p} (min {int(report.supports.min())})")
    if cost_ratio > cost_budget * (1 + BUDGET_RTOL):
        problems.append(f"cost_ratio {cost_ratio:.4g} exceeds cost_budget={cost_budget:g}")
    if gain_budget is not None and gain_ratio > gain_budget * (1 + BUDGET_RTOL):
        problems.append(f"gain ratio {gain_ratio:.4g} exceeds gain_budget={gain_budget:g}")
    if objective == "conditioning" and margin < margin_floor * (1 - BUDGET_RTOL):
        problems.append(f"margin {margin:.4g} is below margin_floor={margin_floor:g}")
    if message is not None:
        problems.insert(0, message)
    success = not problems
    if success:
        message = (f"full support on all {p} sensors: q={report.max_correctable}, margin "
                   f"{margin:.4g}, sigma_min {sigma:.3g} (T={horizon}, {q} lost), cost ratio "
                   f"{cost_ratio:.4g}, gain ratio {gain_ratio:.4g}")
    else:
        message = "; ".join(problems)
    return SecureDesign(
        G=G,
        A_closed=A_cl,
        poles=poles,
        reference_poles=ref,
        report=report,
        margin=margin,
        max_correctable=report.max_correctable,
        horizon=report.horizon,
        cost=cost,
        cost_ratio=cost_ratio,
        gain_norm=gain_norm,
        gain_ratio=gain_ratio,
        lqr=ref_lqr,
        lqr_report=lqr_report,
        objective=objective,
        sensor_loss=loss,
        lqr_sensor_loss=lqr_loss,
        success=success,
        message=message,
    )
