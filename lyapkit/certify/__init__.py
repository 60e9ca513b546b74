"""Certificates: exact positive-definiteness (and, later, SDP margins and bounds)."""

from .exact import LDLResult, ldl

__all__ = ["LDLResult", "ldl"]
