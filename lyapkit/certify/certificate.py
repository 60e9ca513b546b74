"""Certificates: claims with exact, re-checkable evidence.

A :class:`Claim` states one fact about constant rational matrices together
with the exact data that decides it (DESIGN.md decisions 1 and 2). A
:class:`Certificate` bundles claims and serialises to JSON; :func:`recheck`
re-decides every claim from that data alone, in exact rationals, with no
solver. Claim kinds and the exact check that decides them:

``positive_definite``  M > 0: exact LDL^T with every pivot > 0.
``margin``             M - eps I >= 0, rational eps > 0 (the ``margin``).
``rate``               Q - alpha P >= 0, rational alpha > 0, P > 0.
``upper_bound``        alpha I - M >= 0 (alpha >= lambda_max(M)).

A certificate's ``subject`` says what it is about. ``{"kind": "matrices"}``
(the default): the claims are about the stored matrices themselves, and
:func:`recheck` re-decides them from those. ``{"kind": "closed-loop", ...}``
(what :func:`lyapkit.verify` writes): the claims are about a controller on a
robot with given gains, and :func:`recheck` rebuilds that loop and recomputes
every matrix instead of trusting the stored ones
(:func:`lyapkit.certify.verify.recheck_loop`). ``{"kind": "workspace", ...}`` (what
:func:`lyapkit.certify.workspace.certify_workspace` writes): the legs, J(x) and M(x) of a platform on a box
of poses, re-verified on their stored partitions and counterexample poses
(:func:`lyapkit.certify.workspace.recheck_workspace`).

Numbers are converted exactly by :func:`lyapkit.exact.to_fmpq`: ints,
Fractions, fmpq, sympy Rationals and rational strings as they are; floats
and sympy Floats by their exact binary value (``Fraction(0.1) ==
3602879701896397 / 2**55``, not 1/10). The LDL^T that decides every claim is
:mod:`lyapkit.exact`'s.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field

import flint

from ..errors import InputError
from ..exact import PSDResult, is_psd_exact, ldl, ldl_psd, quad, rational_matrix, to_fmpq
from ..verdict import FAILS, HOLDS, INCONCLUSIVE, worst

__all__ = ["Claim", "Certificate", "PSDResult", "ldl_psd", "is_psd_exact", "recheck",
           "rational_matrix", "decide", "short_detail"]

SCHEMA = "lyapkit-certificate/2"
#: claim kind -> (names of the stored matrices, name of the stored value)
KINDS = {"positive_definite": (("matrix",), None), "margin": (("matrix",), "eps"),
         "rate": (("Q", "P"), "alpha"), "upper_bound": (("matrix",), "alpha")}
_0 = flint.fmpq(0)


def strings(A) -> list:
    """Rows of ``fmpq`` as rows of exact rational strings."""
    return [[str(x) for x in r] for r in A]


def shifted(Q, t, P=None) -> list:
    """Exact Q - t P (P = I when omitted)."""
    n = len(Q)
    return [[Q[i][j] - t * (P[i][j] if P is not None else int(i == j)) for j in range(n)]
            for i in range(n)]


def short_detail(detail: str) -> str:
    """A claim's detail for the claims table: the pivot lists stay in the certificate.

    Examples
    --------
    >>> short_detail("exact LDL^T pivots 2, 3/2 all > 0")
    'exact LDL^T pivots 2, 3/2 all > 0'
    >>> short_detail("matrix - eps I >= 0 with eps = 1: exact LDL^T pivots 1, 0")
    'matrix - eps I >= 0 with eps = 1: exact LDL^T, every pivot >= 0'
    """
    head, sep, _ = detail.partition(": exact LDL^T pivots")
    if sep:
        detail = f"{head}: exact LDL^T, every pivot {'>' if 'eps I' not in head and 'alpha' not in head else '>='} 0"
    return detail if len(detail) <= 160 else detail[:157] + "..."


def _refuted(T, what, res, kind="PSD"):
    """Fails record from a failed LDL^T of T (witness recomputed)."""
    v = quad(T, res.witness)
    data = {"witness_of": what, "witness": [str(x) for x in res.witness], "witness_value": str(v)}
    return FAILS, (f"{what} is not {kind}: pivot {res.failing_index + 1} is {res.pivots[-1]},"
                   f" z^T ({what}) z = {v}"), data


def _pd(mats, what):
    """Fails record if mats[what] is not PD, else None."""
    r = ldl(mats[what])
    return None if r.positive_definite else _refuted(mats[what], what, r, "PD")


def decide(kind, mats, value=None):
    """Decide one claim exactly from its rational data.

    Parameters
    ----------
    kind : {"positive_definite", "margin", "rate"}
        The claim kind.
    mats : dict
        Exact matrices (rows of ``fmpq``): ``matrix``, or ``Q`` and ``P``.
    value : fmpq or None
        The claimed eps (margin) or alpha (rate); None when there is none.

    Returns
    -------
    tuple
        ``(verdict, detail, evidence)``, evidence a dict of strings.

    Examples
    --------
    >>> A = rational_matrix([[2, 1], [1, 2]])
    >>> decide("margin", {"matrix": A}, flint.fmpq(1))[:2]
    ('holds', 'matrix - eps I >= 0 with eps = 1: exact LDL^T pivots 1, 0')
    """
    if kind not in KINDS:
        return FAILS, f"unknown claim kind {kind!r}: cannot be verified", {}
    if kind == "upper_bound":
        if value is None:
            return INCONCLUSIVE, "no alpha value was stated", {}
        n = len(mats["matrix"])
        T = [[(value if i == j else 0) - mats["matrix"][i][j] for j in range(n)] for i in range(n)]
        r = ldl_psd(T)
        if not r.psd:
            return _refuted(T, "alpha I - matrix", r)
        return HOLDS, f"alpha I - matrix >= 0 with alpha = {value}: exact LDL^T pivots " \
                      f"{', '.join(str(p) for p in r.pivots)}", {"pivots": [str(p) for p in r.pivots]}
    if kind == "positive_definite":
        r = ldl(mats["matrix"])
        if not r.positive_definite:
            return _refuted(mats["matrix"], "matrix", r, "PD")
        piv = [str(p) for p in r.pivots]
        return HOLDS, f"exact LDL^T pivots {', '.join(piv)} all > 0", {"pivots": piv}
    rate = kind == "rate"
    bad = _pd(mats, "P") if rate else None
    if bad is None and value is None:  # nothing certified; a refutation is still possible
        bad = _pd(mats, "Q" if rate else "matrix")
        if bad is None:
            return INCONCLUSIVE, f"no {KINDS[kind][1]} value was certified", {}
    if bad is not None:
        return bad
    if value <= 0:
        return FAILS, f"{KINDS[kind][1]} = {value} is not > 0", {}
    T = shifted(mats["Q"], value, mats["P"]) if rate else shifted(mats["matrix"], value)
    what = "Q - alpha P" if rate else "matrix - eps I"
    r = ldl_psd(T)
    if not r.psd:
        return _refuted(T, what, r)
    piv = [str(p) for p in r.pivots]
    return HOLDS, f"{what} >= 0 with {KINDS[kind][1]} = {value}: exact LDL^T pivots " \
                  f"{', '.join(piv)}", {"pivots": piv}


@dataclass(frozen=True)
class Claim:
    """One certified (or refuted) statement with its exact data.

    Parameters
    ----------
    name : str
        What is claimed, e.g. ``"Q positive definite"``.
    kind : {"positive_definite", "margin", "rate"}
        Which exact check re-decides it.
    verdict : {"holds", "fails", "inconclusive"}
        The answer; only exact arithmetic sets it.
    method : str
        How it was found (``"exact LDL^T"``, ``"SDP + exact rounding"``).
    margin : str or None
        The certified eps or alpha, an exact rational string.
    data : dict
        Exact data (rational strings) that re-decides the claim.
    solver : dict or None
        Solver statistics; never evidence.
    detail : str
        The evidence, the counterexample or the reason.
    """

    name: str
    kind: str
    verdict: str
    method: str
    margin: str | None = None
    data: dict = field(default_factory=dict)
    solver: dict | None = None
    detail: str = ""

    def __post_init__(self):
        if self.verdict not in (HOLDS, FAILS, INCONCLUSIVE):
            raise InputError(f"claim {self.name!r}: verdict {self.verdict!r} is not holds, "
                             "fails or inconclusive")

    def to_dict(self) -> dict:
        """JSON-ready record (a deep copy)."""
        return json.loads(json.dumps({
            "name": self.name, "kind": self.kind, "verdict": self.verdict, "method": self.method,
            "margin": self.margin, "detail": self.detail, "data": self.data,
            "solver": self.solver}))

    @classmethod
    def from_dict(cls, d: dict) -> "Claim":
        """Inverse of :meth:`to_dict`."""
        try:
            return cls(str(d["name"]), str(d["kind"]), d["verdict"], str(d.get("method", "")),
                       d.get("margin"), dict(d.get("data") or {}), d.get("solver"),
                       str(d.get("detail", "")))
        except (KeyError, TypeError, ValueError, AttributeError) as exc:
            raise InputError(f"certificate claim: missing or malformed field {exc}") from None


@dataclass(frozen=True)
class Certificate:
    """Claims about a subject, serialisable and re-checkable.

    Parameters
    ----------
    claims : tuple of Claim
        The claims.
    subject : dict
        What was certified (controller, robot, gains, ...).

    Examples
    --------
    >>> from lyapkit.certify.sdp import certify_positive_definite
    >>> c = Certificate((certify_positive_definite([[2, 1], [1, 2]]),), {"what": "Q"})
    >>> c.verdict, recheck(c.to_json()).verdict
    ('holds', 'holds')
    """

    claims: tuple = ()
    subject: dict = field(default_factory=lambda: {"kind": "matrices"})

    @property
    def verdict(self) -> str:
        """Worst verdict of the claims; inconclusive when empty."""
        return worst(c.verdict for c in self.claims) if self.claims else INCONCLUSIVE

    def to_dict(self) -> dict:
        """JSON-ready record."""
        return {"schema": SCHEMA, "verdict": self.verdict, "certified": self.verdict == HOLDS,
                "subject": json.loads(json.dumps(self.subject)),
                "claims": [c.to_dict() for c in self.claims]}

    def to_json(self, indent=2) -> str:
        """The certificate as JSON text."""
        return json.dumps(self.to_dict(), indent=indent)

    @classmethod
    def from_dict(cls, d: dict) -> "Certificate":
        """Inverse of :meth:`to_dict` (the verdict is recomputed)."""
        if not isinstance(d, dict) or not isinstance(d.get("claims"), list):
            raise InputError("certificate: expected an object with a 'claims' list")
        if d.get("schema", SCHEMA) != SCHEMA:
            raise InputError(f"certificate: schema {d.get('schema')!r} is not {SCHEMA!r} (re-run lyapkit verify "
                             "to write a current certificate)")
        subject = d.get("subject", {"kind": "matrices"})
        if not isinstance(subject, dict):
            raise InputError("certificate: subject: expected an object")
        return cls(tuple(Claim.from_dict(c) for c in d["claims"]), dict(subject))

    @classmethod
    def from_json(cls, text: str) -> "Certificate":
        """Parse JSON text written by :meth:`to_json`."""
        try:
            return cls.from_dict(json.loads(text))
        except json.JSONDecodeError as exc:
            raise InputError(f"certificate: not valid JSON ({exc})") from None


def _recheck_claim(c: Claim) -> Claim:
    """Re-decide one claim from its stored data."""
    mats_names, vname = KINDS.get(c.kind, ((), None))
    try:
        mats = {k: rational_matrix(c.data[k], f"stored {k}") for k in mats_names}
        if len({len(m) for m in mats.values()}) > 1:
            raise InputError("stored Q and P differ in size")
        value = None if c.margin is None else to_fmpq(str(c.margin))
        if vname and c.data.get(vname) is not None and to_fmpq(str(c.data[vname])) != value:
            raise InputError(f"stored margin {c.margin} differs from the certificate's "
                             f"{vname} = {c.data[vname]}")
        verdict, detail, _ = decide(c.kind, mats, value)
    except (InputError, KeyError, TypeError) as exc:
        verdict, detail = FAILS, f"stored data does not verify: {exc}"
    if verdict != c.verdict:
        detail = f"stored verdict {c.verdict!r} disagrees with the exact recheck: {detail}"
    data = {**c.data, "stored_verdict": c.verdict}
    return Claim(c.name, c.kind, verdict, c.method, c.margin, data, c.solver, f"recheck: {detail}")


def recheck(obj) -> Certificate:
    """Re-verify a certificate from its stored exact data alone.

    No solver is used: every claim is re-decided by :func:`decide` on the
    stored rational matrices and its ``margin``. Data that do not verify
    make the claim *fails* with a detail naming what did not verify; a
    stored verdict that disagrees with the recheck is said so in the detail
    (and kept in ``data["stored_verdict"]``).

    Parameters
    ----------
    obj : Certificate, dict or str
        The certificate, its :meth:`Certificate.to_dict` or its JSON text.

    Returns
    -------
    Certificate
        Same subject; the claims carry the re-checked verdicts.

    Examples
    --------
    >>> from lyapkit.certify.sdp import certify_positive_definite
    >>> d = Certificate((certify_positive_definite([[2, 1], [1, 2]]),)).to_dict()
    >>> d["claims"][0]["data"]["matrix"] = [["2", "3"], ["3", "2"]]
    >>> recheck(d).verdict
    'fails'
    """
    stored = None
    if isinstance(obj, str):
        try:
            obj = json.loads(obj)
        except json.JSONDecodeError as exc:
            raise InputError(f"certificate: not valid JSON ({exc})") from None
    if isinstance(obj, dict):
        stored = {k: obj[k] for k in ("verdict", "certified") if k in obj}
        obj = Certificate.from_dict(obj)
    elif not isinstance(obj, Certificate):
        raise InputError(f"recheck: expected a Certificate, dict or JSON text, "
                         f"got {type(obj).__name__}")
    kind = obj.subject.get("kind", "matrices")
    if kind == "closed-loop":
        from .verify import recheck_loop

        out = recheck_loop(obj)
    elif kind == "workspace":
        from .workspace import recheck_workspace

        out = recheck_workspace(obj)
    elif kind == "matrices":
        named = sorted({"controller", "robot", "gains", "candidate", "trajectory"} & set(obj.subject))
        out = Certificate(tuple(_recheck_claim(c) for c in obj.claims), dict(obj.subject))
        if named:  # a certificate about a loop cannot pass as one about bare matrices
            out = Certificate(out.claims + (Claim("certificate subject", "subject", FAILS, "recheck", None, {}, None,
                                                  f"recheck: the subject names {', '.join(named)} but its kind is "
                                                  "'matrices': a closed-loop certificate must be re-checked "
                                                  "against its loop"),), out.subject)
    else:
        raise InputError(f"certificate: subject.kind {kind!r} is not 'matrices', 'closed-loop' or 'workspace'")
    if stored:  # the stored verdict and flag must be what the re-checked claims give
        expected = {"verdict": out.verdict, "certified": out.verdict == HOLDS}
        wrong = [f"{k} = {v!r}" for k, v in stored.items() if v != expected[k]]
        if wrong:
            out = Certificate(out.claims + (Claim("certificate verdict", "subject", FAILS, "recheck", None, {}, None,
                                                  f"recheck: the stored {', '.join(wrong)} is not what the "
                                                  f"re-checked claims give ({out.verdict})"),), out.subject)
    return out
