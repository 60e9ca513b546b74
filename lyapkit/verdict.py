"""Three verdicts, never two (DESIGN.md decision 2).

A check answers *holds* (with its evidence), *fails* (with a counterexample)
or *inconclusive* (with the reason). :class:`CheckResult` carries all three
and serialises to the ``{name, verdict, detail}`` records of the JSON output.
"""

from __future__ import annotations

from dataclasses import dataclass, field

__all__ = ["HOLDS", "FAILS", "INCONCLUSIVE", "CheckResult", "worst", "EXIT_CODES"]

HOLDS = "holds"
FAILS = "fails"
INCONCLUSIVE = "inconclusive"

#: process exit code of a command whose overall verdict is the key
EXIT_CODES = {HOLDS: 0, FAILS: 1, INCONCLUSIVE: 3}


@dataclass(frozen=True)
class CheckResult:
    """The outcome of one structural or stability check.

    Parameters
    ----------
    name : str
        What was checked, e.g. ``"Ddot - 2C skew-symmetric"``.
    verdict : {"holds", "fails", "inconclusive"}
        The answer.
    detail : str
        One line: the evidence (holds), the counterexample (fails) or the
        reason (inconclusive).
    method : str
        How it was decided (``"exact identity"``, ``"exact LDL^T"``, ...).
    counterexample : dict or None
        The numbers at which the claim fails.
    data : dict
        Further machine-readable evidence.
    """

    name: str
    verdict: str
    detail: str
    method: str = ""
    counterexample: dict | None = None
    data: dict = field(default_factory=dict)

    def __post_init__(self):
        if self.verdict not in (HOLDS, FAILS, INCONCLUSIVE):
            raise ValueError(f"verdict must be holds, fails or inconclusive, not {self.verdict!r}")

    @property
    def holds(self) -> bool:
        """True only for the verdict *holds*."""
        return self.verdict == HOLDS

    def to_dict(self) -> dict:
        """JSON-ready record."""
        out = {"name": self.name, "verdict": self.verdict, "detail": self.detail, "method": self.method}
        if self.counterexample is not None:
            out["counterexample"] = self.counterexample
        return out


def worst(verdicts) -> str:
    """Overall verdict: fails beats inconclusive beats holds; anything else counts as inconclusive."""
    verdicts = list(verdicts)
    if FAILS in verdicts:
        return FAILS
    if any(v != HOLDS for v in verdicts):
        return INCONCLUSIVE
    return HOLDS
