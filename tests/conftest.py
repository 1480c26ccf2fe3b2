"""Shared test settings: a hypothesis profile that tolerates a loaded 2-core machine, and the
one full reproduction run of a session."""

import os

# The pinned results (tests/golden) are those of single-threaded BLAS, as `make` runs them: with
# threaded BLAS the secure design's optimiser lands on another local optimum (docs/uav.md). Set
# before numpy is first imported, so a plain `pytest` gives what `make test` gives.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import matplotlib  # noqa: E402
import pytest  # noqa: E402
from hypothesis import HealthCheck, settings  # noqa: E402

matplotlib.use("Agg")

settings.register_profile(
    "default",
    deadline=None,
    max_examples=int(os.environ.get("SECEST_HYPOTHESIS_EXAMPLES", "25")),
    suppress_health_check=[HealthCheck.too_slow],
)
settings.load_profile("default")


@pytest.fixture(scope="session")
def reproduce_full(tmp_path_factory):
    """One full ``secest reproduce`` (shipped seeds) per session: ``(out_dir, results)``, shared
    by the reproduction's claims (test_reproduce.py) and the golden results (test_golden.py)."""
    from secest.experiments.reproduce import reproduce

    out = tmp_path_factory.mktemp("reproduce_full")
    return out, reproduce(out, draws=1)  # the seed's draw: what the claims and goldens read
