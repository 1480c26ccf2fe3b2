"""Real telemetry: secure estimation over a user's measurement file and replay of PX4 logs.

``estimate_file`` streams a CSV through the secure estimator (``secest estimate``);
``replay_log`` replays a PX4 ULog with injected spoofing (``secest replay``, needs the
optional extra ``secest[ulog]``).
"""

from .csvdata import DataFileError, MeasurementChunk, read_measurements
from .estimate import EstimateSummary, EstimationModel, estimate_file, load_estimation_model

__all__ = [
    "DataFileError",
    "EstimateSummary",
    "EstimationModel",
    "MeasurementChunk",
    "estimate_file",
    "load_estimation_model",
    "read_measurements",
]
