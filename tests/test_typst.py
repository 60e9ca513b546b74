"""Typst output: the math printer, compiling every report, escaping, figures, PDF/PNG export."""

from __future__ import annotations

import glob
import io
import os

import pypdf
import pytest
import sympy as sp
import typst

import lyapkit as lk
from lyapkit.control import CONTROLLERS, close_loop
from lyapkit.lyapunov import analyze
from lyapkit.report import (Check, ChecksTable, Code, Document, Equation, Figure, List, Paragraph, Section,
                            Table, render, write_pdf, write_png)
from lyapkit.report.latex import escape_latex, safe_math
from lyapkit.report.typst import escape_typst, text_math, typst_math

HERE = os.path.dirname(os.path.abspath(__file__))

A, B, C, D = (sp.MatrixSymbol(n, 2, 2) for n in "ABCD")
Kd, Lam = sp.MatrixSymbol("K_d", 2, 2), sp.MatrixSymbol("Lambda", 2, 2)
x, r, e, edot = (sp.MatrixSymbol(n, 2, 1) for n in ("x", "r", "e", "edot"))
q1, q2 = sp.symbols("q1 q2")

PRINTED = [
    (sp.Transpose(sp.MatMul(sp.Transpose(sp.MatMul(A, B)), C)), "((A B)^T C)^T"),
    (sp.BlockMatrix([[e], [edot]]), 'mat(delim: "[", e; dot(e))'),
    (sp.Symbol("lambdatilde_1"), "tilde(lambda)_1"),
    (sp.MatrixSymbol("xtilde_d", 2, 1), "tilde(x)_d"),
    (-x.T * (B + Kd) * x, "-x^T (B + K_d) x"),
    (sp.Rational(1, 2) * r.T * D * r, "frac(1, 2) r^T D r"),
    (sp.Inverse(A + Kd), "(A + K_d)^(-1)"),
    (sp.Inverse(A), "A^(-1)"),
    (sp.MatPow(A, 3), "A^3"),
    (sp.MatrixSymbol("K_ex", 2, 2), "K_(e x)"),
    (sp.MatrixSymbol("q_d", 2, 1), "q_d"),
    (Lam * e, "Lambda e"),
    (sp.Symbol("lambda"), "lambda"),
    (sp.Symbol("qdot"), "dot(q)"),
    (sp.Symbol("qddot"), "dot.double(q)"),
    (sp.Symbol("qdot_d"), "dot(q)_d"),
    (sp.MatrixSymbol("Ddot", 2, 2), "dot(D)"),
    (sp.Symbol("xtilde"), "tilde(x)"),
    (sp.Symbol("xtildedot"), "dot(tilde(x))"),
    (sp.Symbol("xtildeddot"), "dot.double(tilde(x))"),
    (sp.Symbol("xbar"), "macron(x)"),
    (sp.Symbol("eddot"), "dot.double(e)"),
    (sp.MatrixSymbol("rdot", 2, 1), "dot(r)"),
    (sp.Symbol("omega_n"), "omega_n"),
    (sp.Symbol("kd1"), 'italic("kd")_1'),
    (sp.Symbol("q1"), "q_1"),
    (sp.MatrixSymbol("Kd", 2, 2)[1, 1], 'italic("Kd")_(1, 1)'),
    (sp.Identity(2) + A, "I + A"),
    (sp.ZeroMatrix(2, 2), "0"),
    (sp.Matrix([[1, sp.Rational(1, 2)], [q1, sp.sin(q2) ** 2]]), 'mat(delim: "[", 1, frac(1, 2); q_1, sin(q_2)^2)'),
    (sp.sqrt(q1), "sqrt(q_1)"),
    (1 / q1, "frac(1, q_1)"),
    (q1 ** 2 + 1, "q_1^2 + 1"),
    ((q1 + q2) ** 2, "(q_1 + q_2)^2"),
    (-q1 / 2 + 3 * q2, "-frac(q_1, 2) + 3 q_2"),
    (2 * sp.cos(q1) * sp.sin(q2), "2 sin(q_2) cos(q_1)"),
    (sp.log(q1), "ln(q_1)"),
    (sp.Piecewise((q1, q1 > 0), (0, True)), 'cases(q_1 & "if" q_1 > 0, 0 & "otherwise")'),
    (sp.Le(q1, q2), "q_1 <= q_2"),
    (sp.Ge(q1, 0), "q_1 >= 0"),
    (sp.Eq(q1, q2, evaluate=False), "q_1 = q_2"),
    (sp.Interval(0, 1, True, False), "lr(( 0, 1 ])"),
    (sp.Float(0.015, 4), "0.015"),
    (sp.Float(-1.5e-7, 4), "-1.5 times 10^(-7)"),
    (A - B - C, "A - B - C"),
    (-(A + B), "-A - B"),
    (sp.Symbol("X(s)"), "X(s)"),
    ("Vdot", "dot(V)"),
    ("D(q)[1,2]", "D(q)[1, 2]"),
    ("Q (planar2)", 'Q ("planar2")'),
]


@pytest.mark.parametrize("expr, expected", PRINTED, ids=[str(i) for i in range(len(PRINTED))])
def test_printer(expr, expected):
    assert typst_math(expr) == expected


def test_printer_output_compiles():
    src = "\n\n".join(f"$ {typst_math(e)} $" for e, _ in PRINTED)
    assert typst.compile(src.encode()).startswith(b"%PDF")


def _pdf_text(data: bytes) -> str:
    return "\n".join(p.extract_text() for p in pypdf.PdfReader(io.BytesIO(data)).pages)


def _compile(doc) -> bytes:
    src = render(doc, "typst")
    pdf = typst.compile(src.encode())
    assert pdf.startswith(b"%PDF")
    return pdf


def _analysis(name):
    try:
        return analyze(close_loop(lk.load_robot("planar2"), name))
    except lk.errors.InputError as err:
        assert "1-joint" in str(err) or "one-dof" in str(err)
        return analyze(close_loop(lk.load_robot("one-dof"), name))


def test_derive_documents_compile():
    from lyapkit.report.derive import derive_document
    docs = [derive_document(_analysis(name)) for name in CONTROLLERS]
    combined = Document("All derivations", tuple(Section(d.title, d.children) for d in docs))
    text = _pdf_text(_compile(combined))
    for name in CONTROLLERS:
        assert f"Derivation: {name} on" in text.replace("\n", " ")


def test_dynamics_documents_compile():
    from lyapkit.report.dynamics import dynamics_document
    secs = []
    for name in lk.BUILTIN_ROBOTS:
        robot = lk.load_robot(name)
        doc = dynamics_document(robot) if name != "puma560" else dynamics_document(robot, digits=4)
        src = render(doc, "typst")
        assert len(src) < 2_000_000, (name, len(src))
        secs.append(Section(doc.title, doc.children))
    text = _pdf_text(_compile(Document("Dynamics", tuple(secs))))
    assert "Dynamics of puma560" in text or "puma560" in text


def test_verify_document_compiles():
    from lyapkit.certify.verify import verify
    from lyapkit.report.verify import verify_document
    v = verify(close_loop(lk.load_robot("planar2"), "li-slotine",
                          {"Kd": "[[100, 30], [30, 50]]", "Lambda": "diag(20, 5)"}))
    text = _pdf_text(_compile(verify_document(v)))
    assert "li-slotine" in text and "✓" in text


def test_check_documents_compile():
    from lyapkit.derivation.written import check_written, load_derivation
    from lyapkit.report.check import check_document
    files = sorted(glob.glob(os.path.join(HERE, "..", "derivations", "*.toml")))
    assert len(files) >= 10
    docs = [check_document(check_written(load_derivation(p))) for p in files]
    combined = Document("Checks", tuple(Section(d.title, d.children) for d in docs))
    text = _pdf_text(_compile(combined))
    assert text.count("Verdict:") == len(files)


HOSTILE = ['#import "x": *', "$ x $", '#eval("1")', r"\input{/etc/passwd}", "= heading?", "- item?",
           "// comment", "<label> @ref", "*bold* _emph_ `raw`", "[x] ] } { ^^5cinput ~ % & #"]


def _hostile_doc():
    rows = tuple((h, h) for h in HOSTILE)
    return Document(HOSTILE[0], (
        *(Section(h, (Paragraph(h.replace("$", r"\$")),)) for h in HOSTILE),
        Table(("text", HOSTILE[2]), rows, caption=HOSTILE[3]),
        ChecksTable((Check(HOSTILE[2], "fails", HOSTILE[3]),)),
        List(tuple(HOSTILE)),
        Equation(f"Q ({HOSTILE[2]})", sp.Symbol("x")),
        Equation(HOSTILE[3], HOSTILE[0]),
    ), meta={"robot": HOSTILE[2]})


def _squash(s):
    return "".join(s.split())


def test_hostile_strings_are_literal_in_typst():
    pdf = _pdf_text(_compile(_hostile_doc()))
    flat = _squash(pdf)
    for h in HOSTILE:  # the PDF shows each one literally (spaces aside)
        assert _squash(h) in flat, h
    src = render(_hostile_doc(), "typst")
    for line in src.splitlines():  # no text line starts code, except the renderer's own
        assert not line.startswith("#import") and "#eval" not in line.replace("\\#eval", "")


def test_hostile_math_span_is_text():
    doc = Document("t", (Paragraph(r"see $\input{/etc/passwd}$ and $#eval(1)$ and $\dot{V} \le 0$"),))
    text = _squash(_pdf_text(_compile(doc)))
    assert _squash(r"$\input{/etc/passwd}$") in text and "$#eval(1)$" in text


def test_hostile_strings_in_latex():
    tex = render(_hostile_doc(), "latex")
    assert r"\input{" not in tex and "^^5c" not in tex
    assert r"\textbackslash{}input\{/etc/passwd\}" in tex
    assert r"\#import" in tex and r"\#eval" in tex
    para = render(Document("t", (Paragraph(r"$\input{/etc/passwd}$ $^^5cinput{x}$ $\dot{V} \le 0$"),)), "latex")
    assert r"\input" not in para and "^^" not in para and r"$\dot{V} \le 0$" in para
    assert escape_latex("~^%&#_{}") == (r"\textasciitilde{}\textasciicircum{}\%\&\#\_\{\}")
    assert safe_math(r"\def\x{1}").startswith(r"\text{")
    eq = render(Document("t", (Equation(r"\input{/etc/passwd}", sp.Symbol("x")),)), "latex")
    assert r"\input" not in eq


def test_escape_typst_every_special():
    for ch in "#$*_`<>@[]\\/=-+~":
        assert escape_typst(ch) == "\\" + ch
    assert text_math('#eval("1")').count("#") == 1 and '"#"' in text_math('#eval("1")')


def _figure(tmp_path):
    from PIL import Image  # matplotlib's dependency
    p = tmp_path / "fig" / "plot.png"
    p.parent.mkdir()
    Image.new("RGB", (40, 20), (200, 30, 30)).save(p)
    return p


def test_figure_in_every_renderer(tmp_path):
    p = _figure(tmp_path)
    fig = Figure(str(p), caption="Tracking error #1", width="50%")
    doc = Document("F", (fig,))
    assert f"[figure: Tracking error #1 ({p})]" in render(doc, "text", width=300)
    assert f"![Tracking error #1]({p})" in render(doc, "markdown")
    tex = render(doc, "latex")
    assert r"\usepackage{graphicx}" in tex and rf"\includegraphics[width=0.5\linewidth]{{{p}}}" in tex
    assert r"\caption{Tracking error \#1}" in tex
    src = render(doc, "typst")
    assert f'#figure(image("{p}", width: 50%), caption: [Tracking error \\#1])' in src
    with pytest.raises(lk.errors.InputError, match="Figure width"):
        Figure("a.png", width="50% ); #eval(1)")


def test_write_pdf_and_png_with_figure(tmp_path):
    p = _figure(tmp_path)
    doc = Document("Report", (Paragraph("A figure:"), Figure(str(p), caption="red box"),
                              Code('print("#x")', "python")))
    out = tmp_path / "out" / "r.pdf"
    out.parent.mkdir()
    write_pdf(doc, out)
    text = _pdf_text(out.read_bytes())
    assert "red box" in text and 'print("#x")' in text
    png = tmp_path / "r.png"
    write_png(doc, png, ppi=50)
    data = png.read_bytes()
    assert data.startswith(b"\x89PNG") and len(data) > 100


def test_write_pdf_reports_typst_errors(tmp_path):
    with pytest.raises(lk.errors.InputError, match="Typst could not compile"):
        write_pdf("#let x = (", tmp_path / "bad.pdf")


def test_render_typst_format_listed():
    with pytest.raises(lk.errors.InputError, match="typst"):
        render(Document("x"), "html")


@pytest.mark.slow
@pytest.mark.parametrize("robot", [r for r in lk.BUILTIN_ROBOTS if r != "planar2"])
def test_derive_documents_compile_on_every_robot(robot):
    """Every controller a robot accepts: its derive document renders to Typst and compiles."""
    from lyapkit.report.derive import derive_document

    model = lk.load_robot(robot)
    docs, refused = [], []
    for name in CONTROLLERS:
        try:
            loop = close_loop(model, name)
        except lk.errors.InputError:  # e.g. a 1-DOF controller on a 2-joint arm, a square-J law on a redundant one
            refused.append(name)
            continue
        docs.append(derive_document(analyze(loop)))
    assert docs, refused
    text = _pdf_text(_compile(Document(f"Derivations on {robot}", tuple(Section(d.title, d.children) for d in docs))))
    assert text.count(f"on {robot}") >= len(docs)


#: one gain set per controller (scalars stand for multiples of the identity at every size)
VERIFY_GAINS = {
    "pd": {"Kp": "100", "Kd": "20"}, "pd-gravity": {"Kp": "100", "Kd": "20"},
    "computed-torque": {"Kp": "100", "Kv": "20"}, "li-slotine": {"Kd": "100", "Lambda": "20"},
    "pd-plus": {"Kp": "100", "Kd": "20"}, "stiffness": {"Kp": "500", "Kv": "50"}, "stiffness-jd": {"Kp": "500", "Kv": "50"},
    "stiffness-1dof": {"Kp": "400", "Kv": "40"}, "joint-stiffness": {"Kx": "500", "Kv": "50"},
    "joint-stiffness-frozen": {"Kx": "500", "Kv": "50"}, "impedance": {"Md": "1", "Bd": "40", "Kd": "400"},
    "impedance-nofs": {"Kd": "400", "Bd": "40"},
    "hybrid": {"S": "diag(1, 0)", "Kp": "diag(400, 0)", "Kv": "diag(40, 40)", "Kf": "diag(0, 1/100)",
               "Ki": "diag(0, 1/2)"},
}
#: contact cases on planar2, so the contact claims (modes, steady force, peak force, sample rate) render too
VERIFY_CONTACT = [
    ("stiffness", {"environment": "wall:normal=0,1,offset=0.4,k=5e3..2e4", "target": "1.2,0.38"}),
    ("impedance", {"environment": "wall:normal=0,1,offset=0.4,k=5e3..2e4", "target": "0.5,0.395",
                   "options": {"approach_speed": "0.1", "rate": "200"}}),
    ("hybrid", {"environment": "wall:normal=0,1,offset=0.4,k=5e3..2e4,b=20", "force": "0,10"}),
]


@pytest.mark.slow
@pytest.mark.parametrize("robot", lk.BUILTIN_ROBOTS)
def test_verify_documents_compile_on_every_robot(robot, tmp_path, monkeypatch):
    """Every controller a robot accepts: its verify document (whatever the verdict) renders and compiles."""
    from lyapkit.certify.verify import verify
    from lyapkit.report.verify import verify_document

    monkeypatch.setenv("LYAPKIT_CACHE_DIR", str(tmp_path))
    assert set(VERIFY_GAINS) == set(CONTROLLERS)
    cases = [(name, {}) for name in CONTROLLERS] + (VERIFY_CONTACT if robot == "planar2" else [])
    docs, verdicts = [], set()
    for name, extra in cases:
        try:
            loop = close_loop(lk.load_robot(robot), name, VERIFY_GAINS[name], **extra)
        except lk.errors.InputError:  # a 1-DOF law on an arm, a square-J law on a redundant one, S of the wrong size
            continue
        v = verify(loop)
        verdicts.add(v.verdict)
        docs.append(verify_document(v))
    assert len(docs) >= 9, robot
    assert {"holds", "fails"} <= verdicts, verdicts  # the failing documents render as well as the holding ones
    text = _pdf_text(_compile(Document(f"Verify on {robot}", tuple(Section(d.title, d.children) for d in docs))))
    assert text.count(robot) >= len(docs)


def _rightmost_text(pdf: bytes) -> float:
    """The largest x (pt) at which a run of text starts, over every page."""
    xs = []
    for page in pypdf.PdfReader(io.BytesIO(pdf)).pages:
        page.extract_text(visitor_text=lambda text, cm, tm, *_: xs.append(cm[4] + tm[4] * cm[0]) if text.strip() else None)
    return max(xs)


def test_wide_equations_are_scaled_to_the_page():
    """A matrix wider than the text column is scaled into it; unscaled, the same source runs off the page."""
    row = [sum((k + 1) * sp.Symbol(f"q{k + 1}") * sp.cos(sp.Symbol(f"q{j + 1}")) for k in range(7)) for j in range(4)]
    doc = Document("Wide", (Equation("D", sp.Matrix([row, row])), Equation("W", sp.Matrix([row]), label="7"),
                            Paragraph("after")))
    src = render(doc, "typst")
    assert src.count("#lk-fit(") == 2
    a4_width = 595.0
    assert _rightmost_text(typst.compile(src.encode())) < a4_width - 40
    unscaled = src.replace("#let lk-fit(body) = layout", "#let lk-fit(body) = body\n#let unused(body) = layout")
    assert _rightmost_text(typst.compile(unscaled.encode())) > a4_width


def test_pdf_output_is_reproducible(tmp_path):
    """No creation date in the PDF: the same document gives the same bytes (the gallery's PDFs do not churn)."""
    import time

    doc = Document("Same", (Paragraph("bytes"), Equation("x", sp.Symbol("y"))))
    write_pdf(doc, tmp_path / "a.pdf")
    time.sleep(1.1)
    write_pdf(doc, tmp_path / "b.pdf")
    a = (tmp_path / "a.pdf").read_bytes()
    assert a == (tmp_path / "b.pdf").read_bytes() and b"CreationDate" not in a
