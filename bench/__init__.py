"""The benchmarks, run as ``python -m bench`` or ``python -m bench.<name>``.

BLAS runs single-threaded in every one of them (set here, before any benchmark imports numpy;
for this process only): the figures are per window on one core, and l0's sparsest explanation
of a knife-edge window can turn on the last bits of a product, which threaded BLAS sums in
another order (the MITM seed's draw: KF+SE 2.3 mm single-threaded, 9.5 mm with OpenBLAS's
threads here) — ``make`` sets the same.
"""

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")
