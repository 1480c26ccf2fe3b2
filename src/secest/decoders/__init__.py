"""Secure decoders: one ``Method`` interface, one ``DecodeResult``, the public ``SecureDecoder``.

Importing this package registers every method in ``METHODS``.
"""

from . import fast, group, irl1, l0, lad, qr_lp  # noqa: F401  (importing registers each method)
from .base import METHODS, BatchSolution, Guess, Method, Solution, Window, register_method
from .certificate import CERT_RTOL, Certificate, certify_l1
from .result import BatchDecodeResult, DecodeResult, DecodeStatus
from .secure import ATTACK_RTOL, DEFAULT_METHOD, SecureDecoder
from .streaming import StreamingDecoder

__all__ = [
    "ATTACK_RTOL",
    "CERT_RTOL",
    "DEFAULT_METHOD",
    "METHODS",
    "BatchDecodeResult",
    "BatchSolution",
    "Certificate",
    "DecodeResult",
    "DecodeStatus",
    "Guess",
    "Method",
    "SecureDecoder",
    "Solution",
    "StreamingDecoder",
    "Window",
    "certify_l1",
    "register_method",
]
