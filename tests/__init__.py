"""secest's test suite (a package, so ``python -m tests.golden`` and ``tests.helpers`` import).

The pinned results (tests/golden) are those of single-threaded BLAS, as ``make`` runs them: with
threaded BLAS the secure design's optimiser lands on another local optimum (docs/uav.md). Set here,
before numpy is first imported, so a plain ``pytest`` and ``python -m tests.golden`` give what
``make test`` and ``make golden`` give.
"""

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")
