"""Derivations as data: steps with justifications, each machine-checked."""

from .steps import ASSUMPTIONS, Derivation, Step, check_derivation, describe_assumption

__all__ = ["ASSUMPTIONS", "Derivation", "Step", "check_derivation", "describe_assumption"]
