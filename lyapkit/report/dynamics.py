"""The dynamics report: D, C, g of a robot and its structural checks."""

from __future__ import annotations

import sympy as sp

from ..verdict import worst
from .document import Check, ChecksTable, Document, Equation, List, Paragraph, Section, Table

__all__ = ["dynamics_document", "dynamics_dict", "bounds_section", "bounds_dict", "bound_text"]

# Robots with more joints than this get D and C printed entry by entry.
_WHOLE_MATRIX_MAX_N = 3

#: In text, Markdown and LaTeX, an entry of D, C or g with more polynomial
#: terms than this is summarised (its size and how to get it) instead of
#: printed. The PUMA 560's largest entry has 171 terms; the Franka Panda's
#: 11,652 (printed in full, its report was 206,491 lines).
ENTRY_TERMS_SHOWN = 200

#: At most this many terms are printed in all; later entries are summarised
#: (the PUMA 560 prints 1,382 terms in all).
REPORT_TERMS_SHOWN = 2_000

_HOW_TO_GET = "full expression: --format json; numbers: --at q=..."

#: By default the printed D, C, g are exact when every rational in them has at
#: most this many digits above and below the line (the built-in robots and
#: hand-written robot files: 981/100, 1/2); otherwise (a URDF's float inertias
#: become 80-digit rationals) they are shown as floats of DEFAULT_DIGITS.
SHORT_RATIONAL_DIGITS = 6

#: Significant digits of the float view: the default for long rationals and for
#: the numbers of ``--at``.
DEFAULT_DIGITS = 4

#: ``digits`` of the most precise float view (a double holds ~16 digits).
MAX_DIGITS = 17

#: The rows of the bounds section (``--bounds``): the key of :func:`lyapkit.certify.norms.robot_bounds`, the
#: claim its value certifies, and whether it is an upper bound (then it is rounded up for display, else down).
BOUND_ROWS = (("d_min", "lambda_min(D(q)) >= d_min", False),
              ("d_max", "lambda_max(D(q)) <= d_max", True),
              ("k_c", "||C(q, qd)|| <= k_c ||qd||", True),
              ("k_g", "||dg/dq|| <= k_g", True))

#: Significant digits of the certified values in text, Markdown and LaTeX (JSON has them exact).
BOUND_DIGITS = 6

#: The proof method of the D(q) bounds is cut to about this many characters in text (JSON has it in full).
METHOD_WIDTH = 100


def _coefficients(robot):
    for _, p in _entries(robot):
        yield from p.coeffs()


def _short(robot) -> bool:
    """Whether every rational coefficient of D, C, g, B, J is short (see SHORT_RATIONAL_DIGITS)."""
    limit = 10 ** SHORT_RATIONAL_DIGITS
    for c in _coefficients(robot):
        if abs(int(c.p)) >= limit or int(c.q) >= limit:
            return False
    for M in (robot.B, robot.J):
        for e in M:
            for r in e.atoms(sp.Rational):
                if abs(r.p) >= limit or r.q >= limit:
                    return False
    return True


def resolve_digits(robot, digits="auto", numeric=False):
    """The significant digits to print (None: exact) for ``--digits``.

    ``digits`` is an int, ``"exact"`` or ``"auto"``: exact for short rationals,
    else :data:`DEFAULT_DIGITS`; with ``numeric`` (the values of ``--at``) auto
    is DEFAULT_DIGITS and exact is a double's full precision.
    """
    if digits == "auto":
        return DEFAULT_DIGITS if numeric or not _short(robot) else None
    if digits == "exact":
        return MAX_DIGITS if numeric else None
    return int(digits)


def round_floats(M, digits):
    """M with every non-integer rational (or float) as a Float of ``digits`` significant digits."""
    if digits is None:
        return M

    def one(e):
        e = sp.sympify(e, strict=True)  # safe: entries of the model's sympy matrices, never text (strict)
        reps = {r: sp.Float(r, digits) for r in e.atoms(sp.Rational, sp.Float) if not r.is_Integer}
        return e.xreplace(reps) if reps else e

    if isinstance(M, sp.MatrixBase):
        return M.applyfunc(one)
    return one(M)


def _matrix_nodes(name, M, symmetric=False, digits=None):
    """One equation for a small matrix, entry by entry for a wide one (upper triangle if symmetric)."""
    M = round_floats(M, digits)
    widest = max((len(str(e)) for e in M), default=0)
    if M.shape[0] <= _WHOLE_MATRIX_MAX_N and M.shape[1] <= _WHOLE_MATRIX_MAX_N and widest * M.shape[1] <= 80:
        return [Equation(name, M)]
    out = []
    for i in range(M.shape[0]):
        for j in range(M.shape[1]):
            if symmetric and j < i:
                continue
            if M[i, j] != 0:
                label = f"{name}[{i + 1},{j + 1}]" if M.shape[1] > 1 else f"{name}[{i + 1}]"
                out.append(Equation(label, M[i, j]))
    return out or [Equation(name, sp.Integer(0))]


def _entries(robot):
    """(label, polynomial) of every entry printed, in order; D as upper triangle."""
    n = robot.n
    for name, polys, symmetric in (("D(q)", robot.D_poly, True), ("C(q, qd)", robot.C_poly, False)):
        for i in range(n):
            for j in range(i if symmetric else 0, n):
                yield f"{name}[{i + 1},{j + 1}]", polys[i][j]
    for i, p in enumerate(robot.g_poly):
        yield f"g(q)[{i + 1}]", p


def _compact_entries(robot):
    """(label, terms, build) of every entry printed, in order: the compact form (angle sums where shorter,
    :meth:`lyapkit.algebra.TrigRing.compact_form`), its size and ``build(number)`` making it."""
    R, n = robot.ring, robot.n
    for name, polys, forms, symmetric in (("D(q)", robot.D_poly, robot.D_compact_forms, True),
                                          ("C(q, qd)", robot.C_poly, robot.C_compact_forms, False)):
        for i in range(n):
            for j in range(i if symmetric else 0, n):
                yield (f"{name}[{i + 1},{j + 1}]", *R.compact_form(polys[i][j], forms[i][j]))
    for i, (p, L) in enumerate(zip(robot.g_poly, robot.g_angle_sums)):
        yield (f"g(q)[{i + 1}]", *R.compact_form(p, L))


def _fits(entries) -> bool:
    """Whether every entry is printed in full (then the output is as it always was)."""
    sizes = [terms for _, terms, _ in entries]
    return max(sizes, default=0) <= ENTRY_TERMS_SHOWN and sum(sizes) <= REPORT_TERMS_SHOWN


def _number(digits):
    """The coefficient map of the printed entries: exact, or Floats of ``digits`` (as :func:`round_floats`)."""
    if digits is None:
        return None
    return lambda c: sp.Integer(int(c.p)) if c.q == 1 else sp.Float(sp.Rational(int(c.p), int(c.q)), digits)


def _bounded_nodes(entries, digits=None):
    """Entry-by-entry D, C, g with large entries summarised (bounded output)."""
    out, hidden, shown = [], [], 0
    number = _number(digits)
    for label, terms, build in entries:
        if terms == 0:
            continue
        if terms > ENTRY_TERMS_SHOWN or shown + terms > REPORT_TERMS_SHOWN:
            hidden.append((label, f"{terms:,}"))
            continue
        shown += terms
        out.append(Equation(label, build(number)))
    out.append(Paragraph(
        f"Not shown: {len(hidden)} entries with more than {ENTRY_TERMS_SHOWN} terms each or past "
        f"the report's {REPORT_TERMS_SHOWN:,} terms ({_HOW_TO_GET}):"))
    out.append(Table(("entry", "terms"), tuple(hidden)))
    return out


def bound_text(x, up, digits=BOUND_DIGITS) -> str:
    """An exact bound as a decimal of ``digits`` significant digits, rounded outward (``up``: upwards).

    The decimal printed is itself a bound as strong as it says: a lower bound is never shown above its
    exact value, an upper bound never below. A value outside the float range is shown exact.

    Examples
    --------
    >>> from flint import fmpq
    >>> bound_text(fmpq(197909829, 100000000), up=True), bound_text(fmpq(197909829, 100000000), up=False)
    ('1.9791', '1.97909')
    >>> bound_text(fmpq(41383, 625000), up=False)
    '0.0662128'
    """
    from fractions import Fraction

    from ..certify.enclosure import round_outward

    exact = Fraction(str(x))
    try:
        text = f"{float(round_outward(x, up, digits)):.{digits + 1}g}"
        shown = Fraction(text)
    except (OverflowError, ValueError):  # beyond the float range: inf or nan
        return str(x)
    return text if (shown >= exact if up else shown <= exact) else str(x)


def _gap_percent(exact, seen, up):
    """How far the certified value lies beyond the one seen, in percent of the seen (None when seen is 0)."""
    if seen == 0:
        return 0.0 if exact == 0 else None
    gap = 100 * ((float(exact) - seen) if up else (seen - float(exact))) / abs(seen)
    return round(gap, 3) or 0.0  # no -0.0


def _short_method(text, width=METHOD_WIDTH):
    """The method's text without its parentheses, cut at a clause boundary near ``width`` characters."""
    import re

    while True:  # innermost parentheses first
        shorter = re.sub(r"\s*\([^()]*\)", "", text)
        if shorter == text:
            break
        text = shorter
    text = " ".join(text.split())
    if len(text) <= width:
        return text
    cut = text[:width]
    at = max(cut.rfind("; "), cut.rfind(", "))
    return (cut[:at] if at > 0 else cut.rstrip()) + " ..."


def _proof_words(partition) -> str:
    """What proves each of d_min and d_max, from the stored partition ``lower|upper`` (as
    :func:`lyapkit.certify.bounds.proof_text`, bound by bound): boxes, the kinetic floor or ceiling, or (an
    empty half) the structural bound (min J and the trace bound, or a row-sum bound)."""
    from ..certify.bounds import half_proof

    halves = (str(partition).split("|") + [""])[:2]
    words = [f"{name} by {half_proof(half)}" for name, half in zip(("d_min", "d_max"), halves)]
    return ", ".join(words)


def bounds_section(bounds, robot=None) -> Section:
    """The section "Certified bounds over q" of :func:`lyapkit.certify.norms.robot_bounds`'s dict.

    Parameters
    ----------
    bounds : dict
        The result of :func:`~lyapkit.certify.norms.robot_bounds`.
    robot : Manipulator, optional
        The model they are of (to say which parameter values they hold at).
    """
    domain = bounds.get("domain") or "all q"
    rows = []
    for key, claim, up in BOUND_ROWS:
        gap = _gap_percent(bounds[key], bounds[f"{key}_seen"], up)
        rows.append((key, claim, bound_text(bounds[key], up), f"{bounds[key + '_seen']:.6g}",
                     "-" if gap is None else f"{gap:.1f} %"))
    where = ", at the parameter values of the Model section" if robot is not None and robot.params else ""
    intro = Paragraph(f"Certified for {domain}{where}. Seen: the extremes at random configurations (k_c's with a "
                      "local search from the best; not evidence); "
                      "gap: how far the certified value lies beyond the one seen. Certified values are rounded "
                      f"outward to {BOUND_DIGITS} significant digits (--format json has them exact).")
    used, budget = bounds.get("boxes", 0), bounds.get("max_boxes")
    of = f" of a budget of {budget:,}" if budget else ""
    end = (f"the search proved its tightest targets within its budget ({used:,} boxes evaluated{of})."
           if bounds.get("complete") else
           f"the search stopped at its budget ({used:,} boxes evaluated{of}) before proving its tightest targets: "
           "the bounds are sound, only looser.")
    norms = " ".join(f"{key} {bounds[key + '_proof']}." for key in ("k_c", "k_g") if bounds.get(key + "_proof"))
    how = Paragraph(f"Proof of the D(q) bounds: {_proof_words(bounds.get('partition', ''))} "
                    f"(method {_short_method(bounds.get('method') or '?')}); {end} Proof of k_c and k_g "
                    "(lyapkit.certify.norms, over the same domain; k_c of the model's C, the Christoffel form of the "
                    f"Dynamics section, also where --coriolis audits another): {norms or 'certified norm searches.'}")
    return Section("Certified bounds over q", (
        intro,
        Table(("bound", "claim", "certified", "seen", "gap"), tuple(rows)),
        how,
    ))


def bounds_dict(bounds) -> dict:
    """The ``"bounds"`` object of the dynamics JSON (stable keys, see README): exact values as strings."""
    from ..certify.bounds import proof_text

    out = {"domain": bounds.get("domain") or "all q", "method": bounds.get("method"),
           "proof": proof_text(bounds.get("partition", "")), "complete": bool(bounds.get("complete")),
           "boxes": bounds.get("boxes"), "max_boxes": bounds.get("max_boxes")}
    for key, claim, up in BOUND_ROWS:
        seen = float(bounds[f"{key}_seen"])
        out[key] = {"claim": claim, "exact": str(bounds[key]), "seen": seen,
                    "gap_percent": _gap_percent(bounds[key], seen, up)}
        if bounds.get(f"{key}_proof"):
            out[key]["proof"] = bounds[f"{key}_proof"]
    return out


def dynamics_document(robot, checks=(), values=None, state=None, digits="auto", bounds=None) -> Document:
    """Build the dynamics report of a robot.

    Parameters
    ----------
    robot : Manipulator
        The model.
    checks : sequence of CheckResult
        Structural checks to tabulate.
    values : dict, optional
        Numeric D, C, g, Cqd (from :meth:`Manipulator.evaluate`) at ``state``.
    state : dict, optional
        ``{"q": [...], "qd": [...]}`` the values were computed at.
    digits : int, "exact" or "auto"
        Significant digits of the numbers shown (see :func:`resolve_digits`).
    bounds : dict, optional
        Certified bounds (:func:`lyapkit.certify.norms.robot_bounds`), shown last (:func:`bounds_section`).
    """
    n = robot.n
    shown = resolve_digits(robot, digits, numeric=values is not None)
    how = ("; --digits exact for exact rationals" if values is None else "") + "; --format json has full precision"
    note = [] if shown is None else [Paragraph(f"Numbers are shown to {shown} significant digits "
                                               f"(--digits N{how}).")]
    model = Section("Model", (
        Paragraph(f"{robot.name}: {n} joints ({', '.join(b.kind for b in robot.chain.bodies)}); "
                  f"source {robot.chain.source or 'built-in'}. Equations of motion: "
                  "D(q) qdd + C(q, qd) qd + B qd + g(q) = u, with the reflected rotor inertia J "
                  "folded into D = D1 + J; C from the Christoffel symbols of D."),
        Table(("parameter", "value", "in D, C, g"),
              tuple((str(s), str(v), "substituted" if s in robot.substituted else "symbol")
                    for s, v in robot.params.items())) if robot.params else Paragraph("No parameters."),
        *([List(tuple(robot.chain.notes))] if robot.chain.notes else []),
    ))
    sections = [model]
    if robot.chain.platform is not None:
        from .platform import platform_section

        sections.append(platform_section(robot))
    if values is None:
        body = list(note)
        entries = list(_compact_entries(robot))
        if _fits(entries):
            body += _matrix_nodes("D(q)", robot.D, symmetric=True, digits=shown)
            body += _matrix_nodes("C(q, qd)", robot.C, digits=shown)
            body += _matrix_nodes("g(q)", robot.g, digits=shown)
        else:
            body += _bounded_nodes(entries, digits=shown)
        if any(e != 0 for e in robot.B):
            body.append(Equation("B", round_floats(robot.B, shown)))
        if any(e != 0 for e in robot.J):
            body.append(Equation("J", round_floats(robot.J, shown)))
        sections.append(Section("Dynamics", tuple(body)))
    else:
        import numpy as np

        def mat(a):
            a = np.asarray(a, dtype=float)
            return sp.Matrix(a.shape[0], a.shape[1],
                             [sp.Float(float(v), shown) if v != 0 else sp.Float(0, shown) for v in a.ravel()])

        q = ", ".join(f"{v:g}" for v in state["q"])
        qd = ", ".join(f"{v:g}" for v in state["qd"])
        sections.append(Section(f"Dynamics at q = ({q}), qd = ({qd})", (
            *note,
            Equation("D", mat(values["D"])),
            Equation("C", mat(values["C"])),
            Equation("g", mat(np.asarray(values["g"])[:, None])),
            Equation("C qd", mat(np.asarray(values["Cqd"])[:, None])),
        )))
    if checks:
        sections.append(Section("Structural checks", (
            ChecksTable(tuple(Check(c.name, c.verdict, c.detail) for c in checks)),
            Paragraph(f"Overall: {worst(c.verdict for c in checks)}."),
        )))
    if bounds is not None:
        sections.append(bounds_section(bounds, robot))
    return Document(f"Dynamics of {robot.name}", tuple(sections))


def _json_text(robot) -> dict:
    """D, C, g and C qd as strings for an arm whose entries the text report does not print in full (:func:`_fits`):
    D, C and g in the same compact forms as the sympy matrices (:meth:`lyapkit.algebra.TrigRing.compact_text`),
    C qd in angle sums only where they help D (as C; the sympy ``Cqd`` tries them entry by entry), written
    term by term from the polynomials. Building and printing the sympy expressions took 55 s for the Panda
    (sympy's ``str`` sorts every sum), this takes a second."""
    R, n = robot.ring, robot.n
    Cqd_forms = None if robot.angle_sums_help else False
    return {
        "D": [[R.compact_text(robot.D_poly[i][j], robot.D_compact_forms[i][j]) for j in range(n)] for i in range(n)],
        "C": [[R.compact_text(robot.C_poly[i][j], robot.C_compact_forms[i][j]) for j in range(n)] for i in range(n)],
        "g": [R.compact_text(p, L) for p, L in zip(robot.g_poly, robot.g_angle_sums)],
        "Cqd": [R.compact_text(p, Cqd_forms) for p in robot.Cqd_poly],
    }


def dynamics_dict(robot, checks=(), values=None, state=None, bounds=None) -> dict:
    """The JSON form of the dynamics report (stable keys, see README); ``"bounds"`` only with ``bounds``."""
    def smat(M):
        return [[str(M[i, j]) for j in range(M.shape[1])] for i in range(M.shape[0])]

    out = {
        "robot": robot.name,
        "n": robot.n,
        "joints": robot.joints,
        "params": {str(s): float(v) for s, v in robot.params.items()},
        "params_exact": {str(s): str(v) for s, v in robot.params.items()},
        "symbolic": robot.symbolic,
        "notes": list(robot.chain.notes),
    }
    if values is None and _fits(list(_compact_entries(robot))):
        out.update({"D": smat(robot.D), "C": smat(robot.C), "g": [str(e) for e in robot.g],
                    "Cqd": [str(e) for e in robot.Cqd], "at": None})
    elif values is None:  # entries past the text report's size: written from the polynomials, not through sympy
        out.update({**_json_text(robot), "at": None})
    else:
        out.update({"D": values["D"].tolist(), "C": values["C"].tolist(), "g": values["g"].tolist(),
                    "Cqd": values["Cqd"].tolist(), "at": state})
    if robot.chain.platform is not None:
        from .platform import platform_dict

        out["platform"] = platform_dict(robot)
    out["checks"] = [c.to_dict() for c in checks]
    out["verdict"] = worst(c.verdict for c in checks) if checks else None
    if bounds is not None:
        out["bounds"] = bounds_dict(bounds)
    return out
