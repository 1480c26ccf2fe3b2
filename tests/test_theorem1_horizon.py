"""Theorem 1's horizon against a brute force over every subset of the supports.

The theorem (paper, Section III): for every ``m = 2..n`` and every ``m``-subset ``S`` of the
supports ``s_i = |supp(C v_i)|``, ``T_S = ((m − 2)·p + min S) / (max S − 2q)``; ``T_m`` is the
smallest integer strictly above every ``T_S`` and ``T = max(n, T_2, …, T_n)`` (Proposition 1's
``max{n, T*}``). The brute force below enumerates the subsets in exact rational arithmetic; the
implementation uses the shortcut that the worst subsets are runs of sorted values. Supports below
``p`` are where ``p`` and ``max S`` differ, so they are drawn on purpose.
"""

import itertools
import math
from fractions import Fraction

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from secest import LTISystem, analyze, max_correctable
from secest.analysis import theorem1_horizon


def brute_force_horizon(supports, p, q):
    n = len(supports)
    T = n
    for m in range(2, n + 1):
        worst = max(
            Fraction((m - 2) * p + min(S), max(S) - 2 * q)
            for S in itertools.combinations(supports, m)
        )
        T = max(T, math.floor(worst) + 1)  # the smallest integer strictly above every T_S
    return T


def test_supports_below_p_use_p_not_the_largest_support():
    # m = 3: (1·5 + 3) / (4 − 2) = 4 → T_3 = 5 (with max S = 4 in place of p: 3.5 → 4)
    assert brute_force_horizon([3, 4, 4], 5, 1) == 5
    assert theorem1_horizon([3, 4, 4], 5, 1) == 5
    assert theorem1_horizon([4, 3, 4], 5, 1) == 5  # order does not matter


@given(
    data=st.data(),
    p=st.integers(3, 8),
    n=st.integers(2, 6),
)
def test_horizon_equals_the_brute_force_over_subsets(data, p, n):
    q = data.draw(st.integers(0, max_correctable(p)))
    supports = data.draw(st.lists(st.integers(2 * q + 1, p), min_size=n, max_size=n))
    assert theorem1_horizon(supports, p, q) == brute_force_horizon(supports, p, q)


def test_analyze_gives_the_brute_force_horizon_of_a_system_with_supports_3_4_4():
    """A system built to have supports (3, 4, 4) with p = 5: A diagonal (eigenvectors e_i), so
    column i of C is C v_i; two zeros in column 0, one in columns 1 and 2."""
    A = np.diag([0.5, 0.7, 0.9])
    C = np.array([
        [1.0, 0.0, 1.0],
        [0.0, 1.0, 2.0],
        [2.0, 1.0, 0.0],
        [0.0, 3.0, 1.0],
        [1.5, 1.0, 1.0],
    ])
    rep = analyze(LTISystem(A, C), q=1)
    assert rep.theorem_applies, rep.reasons
    np.testing.assert_array_equal(np.sort(rep.supports), [3, 4, 4])
    assert rep.max_correctable == 1
    assert rep.horizon == brute_force_horizon([3, 4, 4], 5, 1) == 5
