"""secest — secure state estimation for LTI systems and UAVs under sparse sensor attacks.

The public API: ``LTISystem``, ``SecureDecoder`` (with ``DecodeResult``), ``analyze`` (with
``CorrectabilityReport``) and ``max_correctable``. Subpackages hold the rest.
"""

from ._validation import InputError, SecestWarning
from .analysis import CorrectabilityReport, analyze, max_correctable
from .decoders import BatchDecodeResult, DecodeResult, DecodeStatus, SecureDecoder
from .decoders import StreamingDecoder
from .systems import LTISystem
from . import design, models  # noqa: E402,F401,I001  (subpackages: secest.design, secest.models)
from .filters import GatedKalmanFilter, KalmanFilter, SecureKalmanFilter  # noqa: E402,I001
from . import attacks, filters, simulate  # noqa: E402,F401,I001  (subpackages)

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
    "SecestWarning",
    "SecureDecoder",
    "StreamingDecoder",
    "SecureKalmanFilter",
    "analyze",
    "max_correctable",
]
