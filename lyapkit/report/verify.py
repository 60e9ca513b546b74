"""The verification report: a short verdict, the claims table, the numbers; and the recheck report."""

from __future__ import annotations

from .document import Check, ChecksTable, Document, List, Paragraph, Section, Table

__all__ = ["verify_document", "recheck_document"]

_MARK = {"holds": "✓ certified", "fails": "✗ refuted", "inconclusive": "? inconclusive"}


def _counterexample(cx) -> str:
    try:
        from ..verdict import format_counterexample
    except ImportError:  # pragma: no cover - older verdict module
        return str(cx)
    return format_counterexample(cx)


def verify_document(result) -> Document:
    """Build the terminal report of :func:`lyapkit.certify.verify.verify`."""
    r = result
    head = [Paragraph(f"{_MARK[r['verdict']]}: {r['controller']} on {r['robot']} "
                      f"({r['theorem']['name']}).")]
    if r["rate"] is not None:
        head.append(Paragraph(f"Guaranteed exponential rate alpha = {r['rate']:.6g}: "
                              f"|z(t)| <= {r['envelope']:.4g} exp(-{r['rate'] / 2:.6g} t) |z(0)|, z = (e, edot)"
                              + ("." if r.get("domain", "all q") == "all q" else
                                 f", while q(t) stays in {r['domain'].removeprefix('q in ')}.")))
    elif r["verdict"] != "holds":
        head.append(Paragraph("No guaranteed rate: the loop is not certified."))
    if r["counterexample"]:
        head.append(Paragraph(f"Counterexample: {_counterexample(r['counterexample'])}"))
    claims = ChecksTable(tuple(Check(c["name"], c["verdict"], c["detail"] or "") for c in r["claims"]))
    nodes = [Section("Verdict", tuple(head)), Section("Claims", (claims,))]
    b = r["bounds"] or {}
    if "k_g" in b:
        nodes.append(Section(f"Gravity-gradient bound (certified for {b.get('k_g_domain', b.get('domain')) or 'all q'})", (
            Paragraph(f"||dg/dq|| <= k_g = {b['k_g']:.9g} (exact {b['k_g_exact']}), "
                      f"{b.get('k_g_method') or 'certified'}."),)))
    if "d_min" in b:
        rows = tuple((k, f"{b[k]:.9g}", f"{b[k + '_seen']:.6g}" if k + "_seen" in b else "") for k in ("d_min", "d_max"))
        proof = b.get("proof") or "?"
        how = ("from the cache, re-verified" if b.get("cached") else
               "computed now (cached for the next run, re-verified when used)")
        nodes.append(Section(f"Inertia bounds (certified for {b.get('domain') or 'all q'})", (
            Table(("bound", "certified", "seen on samples"), rows),
            Paragraph(f"{proof[:1].upper()}{proof[1:]}, {how}."),
        )))
    if r.get("hypotheses"):
        nodes.append(Section("Hypotheses", (List(tuple(r["hypotheses"])),)))
    nodes.append(Section("Assumptions", (List(tuple(r["assumptions"])),)))
    return Document(f"Verification: {r['controller']} on {r['robot']}", tuple(nodes))


def recheck_document(cert, path) -> Document:
    """Build the terminal report of :func:`lyapkit.certify.recheck`."""
    s = cert.subject
    if s.get("kind") == "closed-loop":
        gains = ", ".join(f"{k} = [" + ", ".join("[" + ", ".join(map(str, row)) + "]" for row in v) + "]"
                          for k, v in (s.get("gains") or {}).items())
        rob = s.get("robot") or {}
        what = (f"{s.get('controller')} ({s.get('candidate')}, {s.get('trajectory')}) on {rob.get('name')} "
                f"({rob.get('format')}: {rob.get('source')}), gains {gains}")
    elif s.get("kind") == "workspace":
        rob = s.get("robot") or {}
        box = ", ".join(f"{k} in [{v[0]}, {v[1]}]" for k, v in (s.get("box") or {}).items()
                        if isinstance(v, list) and len(v) == 2)
        what = f"the certified workspace of {rob.get('name')} ({rob.get('format')}: {rob.get('source')}) on {box}"
    else:
        what = "the stored constant matrices (no robot or controller named)"
    mark = {"holds": "✓ re-verified", "fails": "✗ does not verify", "inconclusive": "? inconclusive"}[cert.verdict]
    head = (Paragraph(f"{mark}: {path}"), Paragraph(f"Subject: {what}."))
    from ..certify.certificate import short_detail

    claims = ChecksTable(tuple(Check(c.name, c.verdict, short_detail(c.detail)) for c in cert.claims))
    return Document(f"Recheck: {path}", (Section("Verdict", head), Section("Claims", (claims,))))
