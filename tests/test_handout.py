"""lyapkit report (issue 14): the handout's content, PDF text, figures, the gallery's reproducibility."""

from __future__ import annotations

from pathlib import Path

import pytest

import lyapkit as lk
from lyapkit.control import close_loop
from lyapkit.report import render
from lyapkit.report.handout import GALLERY, build_gallery, handout

from conftest import run_inprocess  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="module")
def li_slotine(tmp_path_factory):
    out = tmp_path_factory.mktemp("handout")
    loop = close_loop(lk.load_robot("planar2"), "li-slotine", {"Kd": 100, "Lambda": 20})
    doc, figures = handout(loop, out, stem="ls", duration=2.0)
    return out, doc, figures


def test_the_handout_has_every_part(li_slotine):
    out, doc, figures = li_slotine
    titles = [s.title for s in doc.children]
    for want in ("Summary", "The robot", "Dynamics", "Controller", "Certificate", "Simulation", "Pitfalls",
                 "Appendix: exercises"):
        assert any(t.startswith(want) for t in titles), (want, titles)
    md = render(doc, "markdown")
    assert "Verdict: ✓ certified" in md.split("\n## ")[1]  # the summary comes first
    for f in figures:
        assert Path(f).exists() and Path(f).stat().st_size > 1000
        assert Path(f).name in md  # referenced from the document


def test_the_pdf_text_has_the_key_results(li_slotine):
    pypdf = pytest.importorskip("pypdf")
    from lyapkit.report.typst import write_pdf

    out, doc, _ = li_slotine
    pdf = out / "ls.pdf"
    write_pdf(doc, str(pdf), root=str(out))
    reader = pypdf.PdfReader(str(pdf))
    first = reader.pages[0].extract_text()
    text = " ".join(p.extract_text() for p in reader.pages)
    assert "Verdict: ✓ certified" in first and "alpha = 14.561" in first  # the verdict and the rate, page 1
    assert "Q > 0" in text and "pivots 40000, 40000, 100, 100" in text  # Q on the robot, decided exactly
    assert "Λ(" in text and "Vdot = -z^T Q z" in text  # the Q blocks of the derivation


def test_a_failing_report_says_so_on_its_first_page(tmp_path):
    pypdf = pytest.importorskip("pypdf")
    r = run_inprocess(["report", "pd", "--robot", "planar2", "--gain", "Kp=100", "--gain", "Kd=20", "--no-simulate",
                       "-o", str(tmp_path / "pd.pdf")])
    assert r.code == 1, r.stderr
    first = pypdf.PdfReader(str(tmp_path / "pd.pdf")).pages[0].extract_text()
    assert "refuted" in first


def test_report_formats_and_bad_output(tmp_path):
    for ext in ("md", "tex", "typ"):
        r = run_inprocess(["report", "derivations/pd-gravity.corrected.toml", "-o", str(tmp_path / f"d.{ext}")])
        assert r.code == 0, r.stderr
        assert (tmp_path / f"d.{ext}").stat().st_size > 500
    r = run_inprocess(["report", "li-slotine", "--robot", "planar2", "-o", str(tmp_path / "x.docx")])
    assert r.code == 2 and ".pdf" in r.stderr
    r = run_inprocess(["report", "li-slotine", "--robot", "planar2", "-o", str(tmp_path / "x.md")])
    assert r.code == 2 and "numeric" in r.stderr


def test_a_hostile_robot_name_cannot_inject_markup(tmp_path):
    """A name from a user file reaches the report as text: it compiles and shows literally."""
    pypdf = pytest.importorskip("pypdf")
    from lyapkit.report.document import Document, Paragraph, Section
    from lyapkit.report.typst import write_pdf

    hostile = '#import "x": * #eval("1") \\input{/etc/passwd}'
    doc = Document(hostile, (Section(hostile, (Paragraph(hostile),)),))
    write_pdf(doc, str(tmp_path / "h.pdf"))
    text = pypdf.PdfReader(str(tmp_path / "h.pdf")).pages[0].extract_text()
    assert '#eval("1")' in text and "input{/etc/passwd}" in text
    tex = render(doc, "latex", standalone=True)
    assert "\\input{/etc" not in tex


@pytest.mark.slow
def test_the_gallery_is_reproducible(tmp_path):
    """Rebuilding the gallery's Markdown gives the committed files byte for byte."""
    committed = ROOT / "reports"
    built = build_gallery(tmp_path, pdf=False, derivations=ROOT / "derivations")
    names = [p.name for p in built if p.suffix == ".md"]
    assert "README.md" in names and len(names) >= len(GALLERY) + 8
    for name in names:
        assert (committed / name).exists(), f"reports/{name} is not committed: run lyapkit report --gallery reports/"
        assert (tmp_path / name).read_text() == (committed / name).read_text(), f"reports/{name} is stale"


def test_results_display_in_notebooks(tmp_path, monkeypatch):
    """Analyses, certificates, trajectories and checked derivations show as Markdown in Jupyter, from the
    same documents as the terminal reports."""
    from lyapkit.certify.verify import verify
    from lyapkit.derivation.written import check_written, load_derivation
    from lyapkit.lyapunov import analyze
    from lyapkit.report.check import check_document
    from lyapkit.report.derive import derive_document
    from lyapkit.report.verify import verify_document
    from lyapkit.simulate.api import simulate

    monkeypatch.setenv("LYAPKIT_CACHE_DIR", str(tmp_path))
    loop = close_loop(lk.load_robot("planar2"), "li-slotine", {"Kd": 100, "Lambda": 20})
    a, v = analyze(loop), verify(loop)
    md = a._repr_markdown_()
    assert md == render(derive_document(a), "markdown") and "li-slotine" in md and "$$" in md
    md = v._repr_markdown_()
    assert md == render(verify_document(v.to_dict()), "markdown") and "holds" in md
    run = simulate(loop, duration=0.5)
    md = run._repr_markdown_()
    assert "li-slotine" in md and "|" in md  # the summary table
    wd = check_written(load_derivation(ROOT / "derivations" / "stiffness-1dof.as-written.toml"))
    md = wd._repr_markdown_()
    assert md == render(check_document(wd), "markdown") and "fails" in md
