"""The verification report: a short verdict, the claims table, the numbers."""

from __future__ import annotations

from .document import Check, ChecksTable, Document, List, Paragraph, Section, Table

__all__ = ["verify_document"]

_MARK = {"holds": "✓ certified", "fails": "✗ refuted", "inconclusive": "? inconclusive"}


def verify_document(result) -> Document:
    """Build the terminal report of :func:`lyapkit.certify.verify.verify`."""
    r = result
    head = [Paragraph(f"{_MARK[r['verdict']]}: {r['controller']} on {r['robot']} "
                      f"({r['theorem']['name']}).")]
    if r["rate"] is not None:
        head.append(Paragraph(f"Guaranteed exponential rate alpha = {r['rate']:.6g}: "
                              f"|z(t)| <= {r['envelope']:.4g} exp(-{r['rate'] / 2:.6g} t) |z(0)|, z = (e, edot)."))
    if r["counterexample"]:
        head.append(Paragraph(f"Counterexample: {r['counterexample']}"))
    claims = ChecksTable(tuple(Check(c["name"], c["verdict"], c["detail"] or "") for c in r["claims"]))
    nodes = [Section("Verdict", tuple(head)), Section("Claims", (claims,))]
    if r["bounds"]:
        b = r["bounds"]
        rows = tuple((k, f"{b[k]:.6g}", f"{b.get(k + '_seen', float('nan')):.6g}" if k + "_seen" in b else "")
                     for k in ("d_min", "d_max", "k_c", "k_g") if k in b)
        nodes.append(Section("Robot bounds (certified over all q)", (
            Table(("bound", "certified", "seen on samples"), rows),
            Paragraph("cached" if b.get("cached") else "computed now (cached for the next run)"),
        )))
    nodes.append(Section("Assumptions", (List(tuple(r["assumptions"])),)))
    return Document(f"Verification: {r['controller']} on {r['robot']}", tuple(nodes))
