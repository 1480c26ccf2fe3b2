"""Classical state feedback: discrete LQR, pole placement and the closed-loop quadratic cost.

Every gain here is ``G`` of ``u = G x`` (closed loop ``A + B G``). python-control's ``lqr`` and
``place`` return ``K`` of ``u = −K x``: ``G = −K``. Each function takes the plant as arrays
``(A, B)`` or as a system (an :class:`~secest.LTISystem` with ``B``, or a python-control
``StateSpace``) in place of ``A``, the other arguments then by keyword.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla
import scipy.signal as ssig

from .._validation import InputError, SecestWarning, as_array, freeze_arrays
from ._plant import plant, pole_array, sorted_poles, weight

__all__ = ["DARE_RTOL", "LQRResult", "PlacementResult", "lqr", "place", "quadratic_cost"]

#: Relative residual ``‖DARE(P)‖ / max(‖P‖, 1)`` above which :func:`lqr` warns.
DARE_RTOL = 1e-8


def quadratic_cost(A: object, B: object = None, G: object = None, Q: object = None,
                   R: object = None) -> float:
    """Closed-loop quadratic cost ``J(G) = trace(X)`` of ``u = G x``.

    ``X`` solves the discrete Lyapunov equation ``X = (A + BG)ᵀ X (A + BG) + Q + Gᵀ R G``, so
    ``x0ᵀ X x0 = Σ_k x(k)ᵀ Q x(k) + u(k)ᵀ R u(k)`` and ``J`` is that sum's expectation for
    ``x0 ~ N(0, I)``. For the LQR gain ``X`` is the DARE solution ``P``, and ``J(G) ≥ trace(P)``
    for every stabilising ``G``.

    Parameters
    ----------
    A : array_like, shape (n, n), or LTISystem or python-control StateSpace
        The open-loop plant (a system brings its ``B``; give ``G``, ``Q``, ``R`` by keyword).
    B : array_like, shape (n, m)
    G : array_like, shape (m, n)
        Gain of ``u = G x``.
    Q, R : array_like, optional
        State and input weights; identity when omitted.

    Returns
    -------
    float
        ``J(G)``; ``inf`` when ``A + BG`` is not Schur stable or ``J(G)`` exceeds the float
        range (a gain near it, e.g. for an input matrix near 1e-300).

    Raises
    ------
    InputError
        If a matrix has the wrong shape or is not finite, or ``Q``/``R`` is not symmetric
        positive (semi)definite.
    """
    A, B, _ = plant(A, B, after="G, Q, R")
    n, m = B.shape
    if G is None:
        raise InputError("G is required (the gain of u = G x, shape (n_inputs, n_states))")
    G = as_array("G", G, 2, (m, n), labels=(f"n_inputs={m}", f"n_states={n}"))
    Q = weight("Q", Q, n, f"n_states={n}", definite=False)
    R = weight("R", R, m, f"n_inputs={m}", definite=True)
    return closed_loop_cost(A + B @ G, G, Q, R)


def closed_loop_cost(A_cl: np.ndarray, G: np.ndarray, Q: np.ndarray, R: np.ndarray) -> float:
    """:func:`quadratic_cost` of checked arrays, given the closed loop ``A_cl = A + B G`` (the
    design optimiser's inner loop)."""
    if not np.isfinite(A_cl).all() or np.abs(np.linalg.eigvals(A_cl)).max() >= 1.0:
        return math.inf
    with np.errstate(over="ignore", invalid="ignore"):
        W = Q + G.T @ R @ G  # a gain near the float range: Gᵀ R G may overflow
        if not np.isfinite(W).all():
            return math.inf  # J(G) >= trace(Gᵀ R G) is beyond the float range
        # X = A_clᵀ X A_cl + Q + Gᵀ R G
        X = sla.solve_discrete_lyapunov(A_cl.T, W)
        cost = float(np.trace(X))
    return cost if np.isfinite(cost) else math.inf


# -------------------------------------------------------------------------------------------- LQR
@dataclass(frozen=True, slots=True)
class LQRResult:
    """Discrete-time LQR design.

    Attributes
    ----------
    G : ndarray, shape (m, n)
        Gain of ``u = G x`` (``G = -(R + BᵀPB)⁻¹ BᵀPA``).
    A_closed : ndarray, shape (n, n)
        ``A + B G``.
    poles : ndarray, shape (n,), complex
        Eigenvalues of ``A_closed``, sorted by real then imaginary part.
    P : ndarray, shape (n, n)
        Stabilising solution of the DARE ``P = AᵀPA − AᵀPB (R + BᵀPB)⁻¹ BᵀPA + Q``.
    cost : float
        ``trace(P)``, the :func:`quadratic_cost` of ``G``.
    gain_norm : float
        Spectral norm ``‖G‖₂``.
    dare_residual : float
        ``‖DARE(P)‖_F / max(‖P‖_F, 1)``, checked against ``DARE_RTOL``.
    Q, R : ndarray
        The weights used.
    """

    G: np.ndarray
    A_closed: np.ndarray
    poles: np.ndarray
    P: np.ndarray
    cost: float
    gain_norm: float
    dare_residual: float
    Q: np.ndarray
    R: np.ndarray

    def __post_init__(self) -> None:
        freeze_arrays(self, "G", "A_closed", "poles", "P", "Q", "R")


def lqr(A: object, B: object = None, Q: object = None, R: object = None) -> LQRResult:
    """Infinite-horizon discrete LQR: minimise ``Σ x(k)ᵀ Q x(k) + u(k)ᵀ R u(k)``.

    Parameters
    ----------
    A : array_like, shape (n, n), or LTISystem or python-control StateSpace
        The open-loop plant (a system brings its ``B``; give ``Q``, ``R`` by keyword).
    B : array_like, shape (n, m)
    Q : array_like, shape (n, n), optional
        Symmetric positive semi-definite state weight; identity when omitted.
    R : array_like, shape (m, m), optional
        Symmetric positive definite input weight; identity when omitted.

    Returns
    -------
    LQRResult
        With the gain ``G`` of ``u = G x``: ``G = −K`` for the ``K`` of python-control's
        ``dlqr`` (``u = −K x``).

    Raises
    ------
    InputError
        If a matrix has the wrong shape, ``Q``/``R`` are not symmetric semi-definite/definite, or
        the DARE has no stabilising solution (``(A, B)`` not stabilisable, or ``(A, Q)`` with an
        unobservable mode on the unit circle).

    Warns
    -----
    SecestWarning
        If the DARE residual exceeds ``DARE_RTOL``.

    Examples
    --------
    >>> import numpy as np
    >>> from secest.design import lqr
    >>> res = lqr(np.array([[1.0, 0.1], [0.0, 1.0]]), np.array([[0.0], [0.1]]))
    >>> bool(np.all(np.abs(res.poles) < 1))
    True
    """
    A, B, _ = plant(A, B)
    n, m = B.shape
    Q = weight("Q", Q, n, f"n_states={n}", definite=False)
    R = weight("R", R, m, f"n_inputs={m}", definite=True)
    no_solution = ("the DARE for (A, B, Q, R) has no stabilising solution; expected (A, B) "
                   "stabilisable and no unobservable mode of (A, Q) on the unit circle")
    big = float(np.abs(B).max())
    if not 2.0**-BALANCE_EXP <= big <= 2.0**BALANCE_EXP:
        no_solution += f", and an input matrix scaled nearer 1 (max |B| = {big:.3g})"
    # scipy's solver leaks RuntimeWarnings on badly scaled data (B near 1e-300 or 1e300): its
    # answer is checked here instead (finite, stabilising, DARE residual)
    with warnings.catch_warnings(), np.errstate(all="ignore"):
        warnings.simplefilter("ignore", RuntimeWarning)
        warnings.simplefilter("ignore", sla.LinAlgWarning)
        try:
            Bs, Rs = _balanced_input(B, R)  # the same P, from better-scaled data
            P = sla.solve_discrete_are(A, Bs, Q, Rs)
        except (np.linalg.LinAlgError, ValueError) as err:
            raise InputError(f"{no_solution} ({err})") from err
        P = (P + P.T) / 2
        BtP = B.T @ P
        # K = (R + BᵀPB)⁻¹ BᵀPA, solved with Cholesky since R + BᵀPB is positive definite
        try:
            K = sla.solve(R + BtP @ B, BtP @ A, assume_a="pos")
        except (np.linalg.LinAlgError, ValueError) as err:
            raise InputError(f"{no_solution} ({err})") from err
        G = -K
        A_cl = A + B @ G
        # DARE(P) = AᵀPA − P − AᵀPB K + Q
        residual = A.T @ P @ A - P - A.T @ P @ B @ K + Q
        rel = float(np.linalg.norm(residual) / max(np.linalg.norm(P), 1.0))
    if not (np.isfinite(P).all() and np.isfinite(A_cl).all() and np.isfinite(rel)):
        raise InputError(f"{no_solution} (the solver's answer is not finite)")
    radius = float(np.abs(np.linalg.eigvals(A_cl)).max())
    if radius >= 1.0:
        raise InputError(f"{no_solution} (the solver's gain leaves a closed-loop pole of "
                         f"modulus {radius:.6g} >= 1)")
    if rel > DARE_RTOL:
        warnings.warn(
            f"lqr: DARE residual {rel:.2e} exceeds DARE_RTOL={DARE_RTOL:g}; the gain may be "
            "inaccurate",
            SecestWarning,
            stacklevel=2,
        )
    return LQRResult(
        G=G,
        A_closed=A_cl,
        poles=sorted_poles(np.linalg.eigvals(A_cl)),
        P=P,
        cost=float(np.trace(P)),
        gain_norm=float(np.linalg.norm(G, 2)),
        dare_residual=rel,
        Q=Q,
        R=R,
    )


#: :func:`lqr` rescales ``B`` by a power of two when its largest entry lies outside
#: ``2^±BALANCE_EXP`` (inside it the data are used as given, bit for bit).
BALANCE_EXP = 16


def _balanced_input(B: np.ndarray, R: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(B / s, R / s²)`` for a power of two ``s`` near ``max |B|``: the input ``û = s u``
    has the same cost and leaves the DARE's ``P`` unchanged, while the solver sees ``B`` near 1.
    Left as given inside ``2^±BALANCE_EXP`` or where ``R / s²`` would leave the float range."""
    big = float(np.abs(B).max())
    e = 0 if big == 0 else math.frexp(big)[1]
    if abs(e) <= BALANCE_EXP:
        return B, R
    s = math.ldexp(1.0, e)
    with np.errstate(over="ignore", under="ignore"):
        Rs = R / s / s
    if not np.isfinite(Rs).all() or np.abs(Rs).max() < np.finfo(float).tiny:
        return B, R
    return B / s, Rs


# ---------------------------------------------------------------------------------- pole placement
@dataclass(frozen=True, slots=True)
class PlacementResult:
    """Pole placement by ``scipy.signal.place_poles``.

    Attributes
    ----------
    G : ndarray, shape (m, n)
        Gain of ``u = G x`` with ``eig(A + B G)`` the requested poles.
    A_closed : ndarray, shape (n, n)
    poles : ndarray, shape (n,), complex
        Eigenvalues of ``A_closed`` (computed afresh), sorted by real then imaginary part.
    requested_poles : ndarray, shape (n,), complex
        The requested poles, sorted the same way.
    pole_error : float
        ``max |poles − requested_poles|`` after sorting.
    gain_norm : float
        ``‖G‖₂``.
    """

    G: np.ndarray
    A_closed: np.ndarray
    poles: np.ndarray
    requested_poles: np.ndarray
    pole_error: float
    gain_norm: float

    def __post_init__(self) -> None:
        freeze_arrays(self, "G", "A_closed", "poles", "requested_poles")


#: ``place_poles``'s stopping rule in :func:`place` (relative change of the eigenvector
#: determinant) and its sweep limit.
PLACE_RTOL = 1e-10
PLACE_MAXITER = 200


def place(A: object, B: object = None, poles: object = None, *,
          method: str = "YT") -> PlacementResult:
    """Gain ``G`` of ``u = G x`` that places the eigenvalues of ``A + B G`` at ``poles``.

    A thin, checked front end to :func:`scipy.signal.place_poles` (which returns ``K`` for
    ``A − B K``; here ``G = −K``). It picks eigenvectors for robustness, not for secure
    estimation: with decoupled axes it keeps them decoupled (see :func:`design_secure_gain`).

    Parameters
    ----------
    A : array_like, shape (n, n), or LTISystem or python-control StateSpace
        The open-loop plant (a system brings its ``B``; give ``poles`` by keyword).
    B : array_like, shape (n, m)
    poles : array_like, shape (n,)
        Real or complex poles (complex ones in conjugate pairs), none repeated more than
        ``rank(B)`` times.
    method : {"YT", "KNV0"}
        ``place_poles``'s algorithm, iterated to ``PLACE_RTOL`` (at most ``PLACE_MAXITER``
        sweeps) rather than scipy's looser default.

    Returns
    -------
    PlacementResult

    Raises
    ------
    InputError
        If the shapes are wrong, ``poles`` has the wrong length, is not closed under
        conjugation, repeats a pole more than ``rank(B)`` times, or ``(A, B)`` cannot place them.

    Warns
    -----
    SecestWarning
        If the placed eigenvalues differ from the requested ones by more than ``1e-6`` relative.
    """
    A, B, _ = plant(A, B, after="poles")
    n = A.shape[0]
    if poles is None:
        raise InputError(f"poles is required (n_states={n} closed-loop poles); got None")
    poles_arr = pole_array(poles, n)
    if not np.isfinite(poles_arr).all():
        raise InputError("poles contains non-finite entries; expected finite values")
    if method not in ("YT", "KNV0"):
        raise InputError(f"method must be 'YT' or 'KNV0'; got {method!r}")
    requested = sorted_poles(poles_arr)
    conj = sorted_poles(np.conj(poles_arr))
    scale = max(1.0, float(np.abs(poles_arr).max()))
    if np.abs(requested - conj).max() > 1e-10 * scale:
        raise InputError("poles must come in complex-conjugate pairs; got an unpaired complex pole")
    if np.all(np.abs(poles_arr.imag) <= 1e-12 * scale):
        poles_arr = poles_arr.real
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)  # convergence notes; checked below
            # scipy's default stop (rtol 1e-3 on the eigenvector determinant, 30 sweeps) can
            # leave YT's eigenvectors so ill-conditioned that the placed poles are off by 2e-6
            # (tests/test_design.py's seed 415443); iterating on costs microseconds.
            fsf = ssig.place_poles(A, B, poles_arr, method=method, rtol=PLACE_RTOL,
                                   maxiter=PLACE_MAXITER)
    except (ValueError, np.linalg.LinAlgError) as err:
        raise InputError(f"place_poles cannot place these poles for (A, B): {err}") from err
    G = -np.asarray(fsf.gain_matrix, dtype=float)
    A_cl = A + B @ G
    placed = sorted_poles(np.linalg.eigvals(A_cl))
    error = float(np.abs(placed - requested).max())
    if error > 1e-6 * scale:
        warnings.warn(
            f"place: placed poles differ from the requested ones by {error:.2e}",
            SecestWarning,
            stacklevel=2,
        )
    return PlacementResult(
        G=G,
        A_closed=A_cl,
        poles=placed,
        requested_poles=requested,
        pole_error=error,
        gain_norm=float(np.linalg.norm(G, 2)),
    )
