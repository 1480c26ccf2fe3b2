"""The rank test l0 groups explanations and polishes answers with (``l0_tree.full_rank``): a
stack of rows is "rank n" when it has at least n rows and ``σ_min / σ_max > RANK_RTOL``.

Matrices are built from chosen singular values (random orthogonal factors), so the expected
verdict is known without calling any rank routine; scaling the matrix changes nothing.
"""

import numpy as np
import pytest

from secest.decoders.l0 import RANK_RTOL
from secest.decoders.l0_tree import full_rank


def _with_singular_values(rows, sv, seed=0):
    rng = np.random.default_rng(seed)
    n = len(sv)
    U = np.linalg.qr(rng.normal(size=(rows, rows)))[0][:, :n]
    V = np.linalg.qr(rng.normal(size=(n, n)))[0]
    return U @ np.diag(sv) @ V.T


@pytest.mark.parametrize(("rows", "sv", "full"), [
    (3, [2.0, 1.0, 0.5], True),  # exactly n rows are enough
    (5, [2.0, 1.0, 0.5], True),
    (5, [1.0, 1.0, 1e-12], False),  # σ_min / σ_max = 1e-12 (the middle one is large)
    (5, [1e3, 1.0, 1e-8], False),  # 1e-11 against σ_max, 1e-8 against the middle one
    (5, [1.0, 1.0, 1e-8], True),  # 1e-8 > RANK_RTOL
])
@pytest.mark.parametrize("scale", [1e-6, 1.0, 1e6])
def test_full_rank_is_the_singular_value_ratio(rows, sv, full, scale):
    M = scale * _with_singular_values(rows, sv)
    assert full_rank(M, 3) is full


def test_fewer_rows_than_states_is_never_full_rank():
    assert full_rank(np.eye(3)[:2], 3) is False
    assert RANK_RTOL == 1e-9  # the ratios above are chosen around it
