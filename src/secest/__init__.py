"""secest — secure state estimation for LTI systems and UAVs under sparse sensor attacks.

The public API: ``LTISystem``, ``SecureDecoder`` (with ``DecodeResult``), ``analyze`` (with
``CorrectabilityReport``), ``robustness`` (with ``RobustnessReport``) and ``max_correctable``.
Subpackages hold the rest.
"""

from . import attacks, design, filters, models, simulate  # noqa: F401  (subpackages)
from ._validation import InputError, SecestWarning
from .analysis import CorrectabilityReport, analyze, max_correctable
from .conditioning import RobustnessReport, robustness
from .decoders import BatchDecodeResult, DecodeResult, DecodeStatus, SecureDecoder, StreamingDecoder
from .filters import GatedKalmanFilter, KalmanFilter, SecureKalmanFilter
from .systems import LTISystem

__version__ = "0.1.0"

__all__ = [
    "BatchDecodeResult",
    "CorrectabilityReport",
    "DecodeResult",
    "DecodeStatus",
    "GatedKalmanFilter",
    "InputError",
    "KalmanFilter",
    "LTISystem",
    "RobustnessReport",
    "SecestWarning",
    "SecureDecoder",
    "StreamingDecoder",
    "SecureKalmanFilter",
    "analyze",
    "max_correctable",
    "robustness",
]
