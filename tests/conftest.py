"""Shared test settings: a hypothesis profile that tolerates a loaded 2-core machine, and the
one full reproduction run of a session."""

import os

import matplotlib  # single-threaded BLAS for the pinned results: tests/__init__.py, first
import pytest
from hypothesis import HealthCheck, settings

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
