"""The report of :func:`lyapkit.certify.workspace.certify_workspace`: box, claims, certified vs seen."""

from __future__ import annotations

from .document import Check, ChecksTable, Document, List, Paragraph, Section, Table

__all__ = ["workspace_document"]

_NAMES = ("x", "y", "z", "psi", "theta", "phi")


def _num(x, digits=6):
    from fractions import Fraction

    return f"{float(Fraction(x) if isinstance(x, str) else x):.{digits}g}"


def workspace_document(result) -> Document:
    """The document of a :class:`~lyapkit.certify.workspace.WorkspaceResult` (any renderer).

    Examples
    --------
    >>> import lyapkit as lk
    >>> from lyapkit.certify.workspace import certify_workspace
    >>> from lyapkit.report import render
    >>> small = {"x": (-0.01, 0.01), "y": (-0.01, 0.01), "psi": (1.5, 1.65), "theta": (-0.02, 0.02)}
    >>> r = certify_workspace(lk.load_robot("stewart"), small, samples=2000)
    >>> "det A changes sign" in render(workspace_document(r), "markdown")
    True
    """
    mark = {"holds": "✓ certified", "fails": "✗ refuted", "inconclusive": "? inconclusive"}[result.verdict]
    box = Table(("coordinate", "lower", "upper"),
                tuple((nm, str(lo), str(hi)) for nm, (lo, hi) in zip(_NAMES, result.box)))
    claims = ChecksTable(tuple(Check(c.name, c.verdict, c.detail) for c in result.certificate.claims))
    geo_limits = [c.data.get("limits") for c in result.certificate.claims if c.kind == "leg_length"]
    seen = result.seen.get("legs") or [[float("nan")] * 2] * 6
    legs = Table(("leg", "limits", "certified l_min", "seen l_min", "seen l_max", "certified l_max"),
                 tuple((str(i + 1), f"[{_num(lim[0])}, {_num(lim[1])}]" if lim else "", _num(lo), _num(s[0]),
                        _num(s[1]), _num(hi))
                       for i, ((lo, hi), s, lim) in enumerate(zip(result.legs, seen, geo_limits))))
    jac = [c for c in result.certificate.claims if c.kind == "jacobian"][0]
    da = result.seen.get("det_A", [float("nan")] * 2)
    jtext = (f"Certified det A(x) in [{_num(jac.data['d_min'])}, {_num(jac.data['d_max'])}] on the box (seen "
             f"[{_num(da[0])}, {_num(da[1])}]).")
    if result.det_J_min is not None:
        jtext += (f" det A keeps one sign, so J(x) = diag(1/l_i) A(x) is non-singular on the whole box, with "
                  f"|det J| >= {_num(result.det_J_min)} (the smallest |det J| at the sampled poses: "
                  f"{_num(result.seen.get('det_J_min', float('nan')))}).")
    m_lo, m_hi = result.inertia
    ms = result.seen.get("M", [float("nan")] * 2)
    mtext = (f"{_num(m_lo, 9)} I <= M(x) <= {_num(m_hi, 9)} I on the box (eigenvalues seen in "
             f"[{_num(ms[0])}, {_num(ms[1])}]).")
    method = List((
        "leg lengths: certified bounds of the polynomial l_i(x)^2 = |p + R p_i - b_i|^2 by branch and bound on "
        "the box (a 1x1 spectrum bound), compared exactly with the squared limits",
        "J(x) = diag(1/l_i) A(x), A_ij = 1/2 d(l_i^2)/dx_j: det A is an exact polynomial; certified bounds of it "
        "of one sign prove det J != 0; |det J| >= c where |det A| - c S^3 > 0 is certified on the box (S the mean "
        "of the l_i^2, prod l_i <= S^3 by AM-GM), else |det J| >= min |det A| / prod l_max,i",
        "M(x): the certified spectrum bounds of D(q) of the platform's PPP-RRR chain on the box",
        "a refutation is exact: a pose with rational position and rational (cos, sin) pairs, inside the box in "
        "ball arithmetic, where a leg leaves its limits, or two such poses where det A has opposite signs "
        "(the box is connected, so J is singular between them)",
        f"{result.boxes} boxes evaluated; the certificate stores every partition and pose, so `lyapkit "
        "recheck` re-verifies it with no search",
    ))
    return Document(f"Certified workspace: {result.robot}", (
        Section("Verdict", (Paragraph(f"{mark}: the workspace of {result.robot} on the box of poses below."),
                            claims)),
        Section("Box of poses", (box,)),
        Section("Leg lengths", (legs,)),
        Section("Jacobian", (Paragraph(jtext),)),
        Section("Inertia", (Paragraph(mtext),)),
        Section("Method", (method,)),
    ))
