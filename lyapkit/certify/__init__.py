"""Certificates: exact positive-definiteness, SDP margins and rates; robot bounds in `bounds`."""

from .certificate import Certificate, Claim, PSDResult, is_psd_exact, ldl_psd, recheck
from .exact import LDLResult, ldl
from .sdp import certify_positive_definite, max_margin, max_rate

__all__ = ["LDLResult", "ldl", "Certificate", "Claim", "PSDResult", "is_psd_exact", "ldl_psd",
           "recheck", "certify_positive_definite", "max_margin", "max_rate"]
