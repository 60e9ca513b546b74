"""Render a document as Typst source, and compile it to PDF or PNG.

:class:`TypstPrinter` turns sympy objects into Typst *math-mode* source
(:func:`typst_math`); :class:`TypstRenderer` turns a document into a
complete Typst file; :func:`write_pdf` and :func:`write_png` compile it
with the embedded compiler of the ``typst`` package (no system TeX).

Every piece of text that reaches the output (titles, paragraphs, cells,
names read from a user's file) is escaped by :func:`escape_typst` so it
shows as literal text and cannot run Typst code or add markup; inside
math, names Typst would not know are quoted strings (:func:`typst_string`).
"""

from __future__ import annotations

import os
import re
from typing import Any

import sympy
from sympy.printing.conventions import split_super_sub
from sympy.printing.precedence import PRECEDENCE, precedence
from sympy.printing.printer import Printer

from lyapkit.errors import InputError
from lyapkit.report.document import Document, Figure, Node, Section, verdict_of
from lyapkit.report.mathfmt import MATH_SPAN, is_math, to_text
from lyapkit.report.render import Renderer

__all__ = ["TypstPrinter", "typst_math", "typst_name", "typst_string", "escape_typst",
           "latex_span_to_typst", "TypstRenderer", "typst_length", "write_pdf", "write_png"]

#: Greek letter names Typst math knows (lower and upper case).
_GREEK = ("alpha beta gamma delta epsilon zeta eta theta iota kappa lambda mu nu xi omicron pi rho "
          "sigma tau upsilon phi chi psi omega").split()
_GREEK_NAMES = {g: g for g in _GREEK} | {g.capitalize(): g.capitalize() for g in _GREEK} | {"lamda": "lambda",
                                                                                       "Lamda": "Lambda"}

#: Name suffixes that become accents, longest first (sympy's LaTeX printer reads the same suffixes).
_ACCENTS = (("dddot", "dot.triple"), ("ddot", "dot.double"), ("dot", "dot"), ("tilde", "tilde"),
            ("bar", "macron"), ("hat", "hat"), ("vec", "arrow"), ("prime", None))

#: Combining characters (as in ``x̄``) and the accent they stand for.
_COMBINING = {"\u0304": "macron", "\u0305": "macron", "\u0307": "dot", "\u0308": "dot.double",
              "\u0303": "tilde", "\u0302": "hat"}

#: Functions Typst math has as operators, by sympy's name.
_FUNCTIONS = {"sin": "sin", "cos": "cos", "tan": "tan", "cot": "cot", "sec": "sec", "csc": "csc",
              "sinh": "sinh", "cosh": "cosh", "tanh": "tanh", "coth": "coth", "exp": "exp", "log": "ln",
              "asin": "arcsin", "acos": "arccos", "atan": "arctan", "Max": "max", "Min": "min",
              "det": "det", "sign": "sgn"}

#: The Typst form of each relation an Equation may carry.
_RELATIONS = {"=": "=", "==": "=", "<=": "<=", "≤": "<=", ">=": ">=", "≥": ">=", "<": "<", ">": ">",
              "!=": "!=", "≠": "!=", "≡": "equiv", "==>": "==>", "=>": "=>", "⇒": "=>", "<=>": "<=>",
              "⇔": "<=>", "≈": "approx", ":=": ":=", "->": "->", "→": "->", "≺": "prec", "≻": "succ",
              "⪯": "prec.eq", "⪰": "succ.eq"}

_REL_CLASSES = {"Equality": "=", "Unequality": "!=", "LessThan": "<=", "GreaterThan": ">=",
                "StrictLessThan": "<", "StrictGreaterThan": ">"}


def typst_string(text: str) -> str:
    """A Typst string literal (quoted, escaped) holding ``text``.

    In math mode a string shows as upright text, so this is how an
    arbitrary name is printed safely.

    Examples
    --------
    >>> print(typst_string('say "hi" \\\\o/'))
    "say \\"hi\\" \\\\o/"
    """
    body = (text.replace("\\", "\\\\").replace('"', '\\"').replace("\n", "\\n")
            .replace("\r", "\\r").replace("\t", "\\t"))
    return f'"{body}"'


# Every ASCII character that has a meaning in Typst markup is escaped with a
# backslash (Typst accepts ``\`` before any character).
_MARKUP = set("\\#$*_`<>@[]{}~/=-+.:\"'^&%|!?;,()")


def escape_typst(text: str) -> str:
    """Escape text so Typst markup shows it literally.

    Every ASCII punctuation character that could start markup, code,
    math, a comment, a label or a reference is preceded by a backslash;
    a blank line is kept (a paragraph break), other line breaks are
    spaces.

    Examples
    --------
    >>> print(escape_typst('#eval("1") $x$ // c'))
    \\#eval\\(\\"1\\"\\) \\$x\\$ \\/\\/ c
    """
    text = re.sub(r"\n\s*\n", "\x00", text.replace("\r", "")).replace("\n", " ")
    out = "".join("\\" + ch if ch in _MARKUP else ch for ch in text)
    return out.replace("\x00", "\n\n")


def _letters(word: str) -> str:
    """A name Typst math would misread (``kd``, ``ss``) as safe source."""
    if word in _GREEK_NAMES:
        return _GREEK_NAMES[word]
    if len(word) == 1 and (word.isalpha() or word.isdigit()):
        return word
    if word.isdigit():
        return word
    if re.fullmatch(r"[A-Za-z]+", word):
        return "italic(" + typst_string(word) + ")"
    return typst_string(word)


def _accented(base: str) -> str:
    """``qdot`` -> ``dot(q)``, ``xtildedot`` -> ``dot(tilde(x))``, ``x̄`` -> ``macron(x)``."""
    accents = []
    while base:
        if base[-1] in _COMBINING and len(base) > 1:
            accents.append(_COMBINING[base[-1]])
            base = base[:-1]
            continue
        for suffix, acc in _ACCENTS:
            if base.endswith(suffix) and len(base) > len(suffix):
                accents.append(acc or "prime")
                base = base[:-len(suffix)]
                break
        else:
            break
    out = _letters(base)
    for acc in accents[::-1]:  # the innermost accent was stripped last
        out = f"{out}'" if acc == "prime" else f"{acc}({out})"
    return out


def _script(parts: list) -> str:
    """A sub- or superscript: ``d`` or ``(e x)`` for several letters, ``(1, 2)`` for several parts."""
    shown = []
    for part in parts:
        if part in _GREEK_NAMES or len(part) == 1 or part.isdigit():
            shown.append(_letters(part))
        elif re.fullmatch(r"[A-Za-z]+", part):
            shown.append(" ".join(part))
        else:
            shown.append(_accented(part))
    text = ", ".join(shown)
    bare = len(shown) == 1 and (len(text) == 1 or text.isdigit() or text in _GREEK_NAMES.values())
    return text if bare else f"({text})"


def typst_name(name: str) -> str:
    """Typst math source of a symbol name, as sympy's LaTeX printer reads it.

    Subscripts follow ``_`` or trailing digits, ``^`` starts a
    superscript; the suffixes ``dot``, ``ddot``, ``tilde``, ``bar``,
    ``hat`` become accents; Greek names stay names; other words of
    several letters are quoted so Typst does not take them for
    variables.

    Examples
    --------
    >>> [typst_name(n) for n in ("K_d", "qdot_d", "xtildedot", "lambda1", "f_ss", "kd1")]
    ['K_d', 'dot(q)_d', 'dot(tilde(x))', 'lambda_1', 'f_(s s)', 'italic("kd")_1']
    """
    m = re.fullmatch(r"([^()]+)\((.*)\)", name)
    if m:  # a name like X(s): the function and its arguments
        return typst_name(m.group(1)) + "(" + ", ".join(
            typst_name(a.strip()) for a in m.group(2).split(",")) + ")"
    if not name or name.startswith("_"):
        return typst_string(name)
    base, sups, subs = split_super_sub(name)
    if not base:
        return typst_string(name)
    out = _accented(base)
    if subs:
        out += "_" + _script(subs)
    if sups:
        out += "^" + _script(sups)
    return out


def _is_atom(s: str) -> bool:
    """Whether Typst source needs no parentheses as a base or an argument."""
    if re.fullmatch(r"[A-Za-z0-9.]+|\"[^\"]*\"", s):
        return True
    depth = 0
    for i, ch in enumerate(s):  # a single call like dot(q) or mat(...)
        if ch in "([":
            depth += 1
        elif ch in ")]":
            depth -= 1
            if depth == 0 and i != len(s) - 1:
                return False
        elif depth == 0 and not (ch.isalnum() or ch in '._"'):
            return False
    return depth == 0


class TypstPrinter(Printer):
    """Print sympy objects as Typst math-mode source.

    Follows sympy's LaTeX printer where the two agree (names, accents,
    the order of terms) and prints matrices with square brackets, the
    transpose as ``^T``, the identity as ``I``.

    Examples
    --------
    >>> import sympy
    >>> A, B = sympy.MatrixSymbol("A", 2, 2), sympy.MatrixSymbol("B", 2, 2)
    >>> TypstPrinter().doprint(sympy.Transpose(A * B))
    '(A B)^T'
    >>> TypstPrinter().doprint(sympy.Inverse(A + B))
    '(A + B)^(-1)'
    """

    printmethod = "_typst"
    _default_settings = {"order": None}

    def emptyPrinter(self, expr):
        """Anything unknown: its text as a quoted string."""
        return typst_string(str(expr))

    def parenthesize(self, expr, level, strict=False):
        """Print ``expr``, in parentheses if it binds looser than ``level``."""
        p = precedence(expr)
        s = self._print(expr)
        if p < level or (strict and p <= level):
            return f"({s})"
        return s

    def _base(self, expr):
        """A base of ``^``: atoms as they are, everything else parenthesized."""
        s = self._print(expr)
        if isinstance(expr, (sympy.Symbol, sympy.MatrixSymbol)) or (
                isinstance(expr, sympy.Integer) and expr >= 0):
            return s
        if isinstance(expr, (sympy.Function, sympy.MatrixBase)) and _is_atom(s):
            return s
        return f"({s})"

    @staticmethod
    def _exponent(s: str) -> str:
        return s if re.fullmatch(r"[A-Za-z0-9]|[0-9]+|T", s) else f"({s})"

    # atoms -----------------------------------------------------------
    def _print_Symbol(self, expr):
        return typst_name(expr.name)

    def _print_MatrixSymbol(self, expr):
        return typst_name(expr.name)

    _print_Dummy = _print_Symbol

    def _print_Str(self, expr):
        return typst_name(expr.name)

    def _print_Integer(self, expr):
        return str(expr.p)

    def _print_Rational(self, expr):
        if expr.q == 1:
            return str(expr.p)
        sign = "-" if expr.p < 0 else ""
        return f"{sign}frac({abs(expr.p)}, {expr.q})"

    def _print_Float(self, expr):
        from lyapkit.report.mathfmt import format_number
        text = format_number(expr)
        m = re.fullmatch(r"(-?[0-9.]+)e([+-]?)0*([0-9]+)", text)
        if m:
            return f"{m.group(1)} times 10^({'-' if m.group(2) == '-' else ''}{m.group(3)})"
        return text

    def _print_Infinity(self, expr):
        return "infinity"

    def _print_NegativeInfinity(self, expr):
        return "-infinity"

    def _print_ImaginaryUnit(self, expr):
        return "i"

    def _print_Exp1(self, expr):
        return "e"

    def _print_Pi(self, expr):
        return "pi"

    def _print_NaN(self, expr):
        return "upright(NaN)"

    def _print_BooleanTrue(self, expr):
        return '"true"'

    def _print_BooleanFalse(self, expr):
        return '"false"'

    # arithmetic --------------------------------------------------------
    def _join_terms(self, terms) -> str:
        parts = []
        for k, term in enumerate(terms):
            neg = term.could_extract_minus_sign()
            body = self._print(-term if neg else term)
            if isinstance(-term if neg else term, (sympy.Add, sympy.MatAdd)):
                body = f"({body})"
            if k == 0:
                parts.append(("-" if neg else "") + body)
            else:
                parts.append((" - " if neg else " + ") + body)
        return "".join(parts)

    def _print_Add(self, expr, order=None):
        return self._join_terms(self._as_ordered_terms(expr, order=order))

    def _print_MatAdd(self, expr):
        terms = list(expr.args)
        terms.sort(key=lambda t: t.could_extract_minus_sign())  # a leading minus only if all are
        return self._join_terms(terms)

    def _product(self, factors) -> str:
        out = []
        for f in factors:
            s = self.parenthesize(f, PRECEDENCE["Mul"], strict=False)
            if isinstance(f, (sympy.Add, sympy.MatAdd)) and not s.startswith("("):
                s = f"({s})"
            if out and re.match(r"[0-9]", s) and re.search(r"[0-9)]$", out[-1]):
                out.append("dot.op")
            out.append(s)
        return " ".join(out)

    def _print_Mul(self, expr):
        if expr.could_extract_minus_sign():
            inner = self._print(-expr)
            return "-" + (f"({inner})" if isinstance(-expr, sympy.Add) else inner)
        num, den = [], []
        for f in expr.as_ordered_factors():
            if f.is_Rational and f.q != 1:
                if f.p != 1:
                    num.append(sympy.Integer(f.p))
                den.append(sympy.Integer(f.q))
            elif f.is_Pow and f.exp.is_Rational and f.exp.is_negative:
                den.append(f.base ** -f.exp if f.exp != -1 else f.base)
            else:
                num.append(f)
        if not den:
            return self._product(num)
        num_s = self._product(num) if num else "1"
        den_s = self._product(den)
        return f"frac({num_s}, {den_s})"

    def _print_Pow(self, expr):
        b, e = expr.base, expr.exp
        if e == sympy.S.Half:
            return f"sqrt({self._print(b)})"
        if e.is_Rational and e.is_negative:
            return f"frac(1, {self._print(b ** -e if e != -1 else b)})"
        if e.is_Rational and e.q != 1 and e.p == 1:
            return f"root({e.q}, {self._print(b)})"
        if isinstance(b, sympy.Function) and _is_atom(self._print(b)) and \
                type(b).__name__ in _FUNCTIONS:
            return f"{self._print(b)}^{self._exponent(self._print(e))}"
        return f"{self._base(b)}^{self._exponent(self._print(e))}"

    def _print_MatMul(self, expr):
        coeff, factors = expr.as_coeff_mmul()
        factors = list(factors.args) if hasattr(factors, "args") else [factors]
        if coeff.could_extract_minus_sign():
            coeff, sign = -coeff, "-"
        else:
            sign = ""
        parts = [] if coeff == 1 else [self._print(coeff)]
        for f in factors:
            s = self._print(f)
            if isinstance(f, (sympy.MatAdd, sympy.Add, sympy.MatMul, sympy.Mul)) and not _is_atom(s):
                s = f"({s})"
            parts.append(s)
        return sign + " ".join(parts)

    def _print_HadamardProduct(self, expr):
        return " dot.circle ".join(self._base(a) for a in expr.args)

    def _print_Transpose(self, expr):
        return f"{self._base(expr.arg)}^T"

    def _print_Adjoint(self, expr):
        return f"{self._base(expr.arg)}^dagger"

    def _print_Inverse(self, expr):
        return f"{self._base(expr.arg)}^(-1)"

    def _print_MatPow(self, expr):
        return f"{self._base(expr.base)}^{self._exponent(self._print(expr.exp))}"

    def _print_Identity(self, expr):
        return "I"

    def _print_ZeroMatrix(self, expr):
        return "0"

    def _print_OneMatrix(self, expr):
        return "bb(1)"

    def _print_Trace(self, expr):
        return f'op("tr")({self._print(expr.arg)})'

    def _print_Determinant(self, expr):
        return f"det({self._print(expr.arg)})"

    def _print_MatrixElement(self, expr):
        return (f"{self._base(expr.parent)}_({self._print(expr.i)}, {self._print(expr.j)})")

    def _print_MatrixBase(self, expr):
        if expr.rows == 0 or expr.cols == 0:
            return "[ ]"
        rows = ["; ".join(", ".join(self._print(expr[i, j]) for j in range(expr.cols))
                          for i in range(expr.rows))]
        return f'mat(delim: "[", {rows[0]})'

    def _print_BlockMatrix(self, expr):
        B = expr.blocks
        body = "; ".join(", ".join(self._print(B[i, j]) for j in range(B.cols)) for i in range(B.rows))
        return f'mat(delim: "[", {body})'

    # functions ---------------------------------------------------------
    def _print_Function(self, expr):
        name = type(expr).__name__
        args = ", ".join(self._print(a) for a in expr.args)
        if name in _FUNCTIONS:
            return f"{_FUNCTIONS[name]}({args})"
        if name in ("Abs",):
            return f"abs({args})"
        head = typst_name(name)
        if head.startswith('"') or head.startswith("italic("):
            head = f"op({typst_string(name)})"
        return f"{head}({args})"

    def _print_Abs(self, expr):
        return f"abs({self._print(expr.args[0])})"

    def _print_Derivative(self, expr):
        out = self._print(expr.expr)
        if not _is_atom(out):
            out = f"({out})"
        dens, total = [], 0
        for v, k in expr.variable_count:
            total += k
            dens.append(f"dif {self._base(v)}" + (f"^{k}" if k > 1 else ""))
        top = "dif" + (f"^{total}" if total > 1 else "")
        return f"frac({top}, {' '.join(dens)}) {out}"

    def _print_Piecewise(self, expr):
        rows = []
        for e, c in expr.args:
            cond = '"otherwise"' if c == sympy.true else '"if" ' + self._print(c)
            rows.append(f"{self._print(e)} & {cond}")
        return "cases(" + ", ".join(rows) + ")"

    def _print_Relational(self, expr):
        op = _REL_CLASSES.get(type(expr).__name__, typst_string(expr.rel_op))
        return f"{self._print(expr.lhs)} {op} {self._print(expr.rhs)}"

    def _print_And(self, expr):
        return ' "and" '.join(self._print(a) for a in expr.args)

    def _print_Or(self, expr):
        return ' "or" '.join(self._print(a) for a in expr.args)

    def _print_Not(self, expr):
        return f"not {self._base(expr.args[0])}"

    def _print_Interval(self, expr):
        left = "(" if expr.left_open else "["
        right = ")" if expr.right_open else "]"
        return f"lr({left} {self._print(expr.start)}, {self._print(expr.end)} {right})"

    def _print_FiniteSet(self, expr):
        return "{" + ", ".join(self._print(a) for a in expr.args) + "}"

    def _print_Tuple(self, expr):
        return "(" + ", ".join(self._print(a) for a in expr.args) + ")"

    _print_tuple = _print_Tuple
    _print_list = _print_Tuple

    def _print_str(self, expr):
        return typst_string(expr)

    def _print_int(self, expr):
        return str(expr)

    def _print_float(self, expr):
        return self._print_Float(sympy.Float(expr))


def typst_math(expr: Any, **settings) -> str:
    """Return Typst math-mode source (without the ``$``) for a sympy object.

    Parameters
    ----------
    expr : sympy object, number or str
        A string is taken as a name or a short formula in the engine's
        names (``"Vdot"``, ``"D(q)[1,2]"``) and made safe (see
        :func:`text_math`).
    **settings
        Passed to :class:`TypstPrinter` (``order``).

    Returns
    -------
    str
        Source for inside ``$ ... $``.

    Examples
    --------
    >>> import sympy
    >>> r, D = sympy.MatrixSymbol("r", 2, 1), sympy.MatrixSymbol("D", 2, 2)
    >>> typst_math(sympy.Rational(1, 2) * r.T * D * r)
    'frac(1, 2) r^T D r'
    >>> typst_math("Vdot")
    'dot(V)'
    """
    if isinstance(expr, str):
        return text_math(expr)
    return TypstPrinter(settings).doprint(expr)


_TOKEN = re.compile(r"(?P<name>[^\W\d_][\w\u0300-\u036f]*)|(?P<num>\d+(\.\d+)?)|(?P<space>\s+)|(?P<other>.)",
                    re.S)
_SAFE_PUNCT = set("()[],;=+-<>|")


def text_math(text: str) -> str:
    r"""Typst math source for a name or short formula given as text.

    Words are printed like symbol names (:func:`typst_name`), numbers and
    the punctuation ``()[],;=+-<>|`` as they are, anything else as a
    quoted string: the text cannot run code or break the equation.

    Examples
    --------
    >>> text_math("D(q)[1,2]"), text_math("Q (planar2)"), text_math('#eval("1")')
    ('D(q)[1, 2]', 'Q ("planar2")', '"#""eval"("\\""1"\\"")')
    """
    out = []
    for m in _TOKEN.finditer(text):
        kind, tok = m.lastgroup, m.group(0)
        if kind == "name":
            base = split_super_sub(tok)[0]
            plain = re.fullmatch(r"[A-Za-z]{3,}[0-9]*", tok) and base not in _GREEK_NAMES and \
                typst_name(tok).startswith("italic(")
            out.append(typst_string(tok) if plain else typst_name(tok))
        elif kind == "num":
            out.append(tok)
        elif kind == "space":
            out.append(" ")
        elif tok == ",":
            out.append(", ")
        elif tok in _SAFE_PUNCT:
            out.append(tok)
        elif tok in "λΛεμτθωξζ":
            out.append(tok)
        else:
            out.append(typst_string(tok))
    s = "".join(out).strip()
    s = re.sub(r" *, *", ", ", s)
    if s.count("(") != s.count(")") or s.count("[") != s.count("]"):
        s = s.replace("(", '"("').replace(")", '")"').replace("[", '"["').replace("]", '"]"')
    return s or '""'


# A conservative LaTeX -> Typst translation of the $...$ spans of paragraphs.
_LATEX_COMMANDS = {"le": "<=", "leq": "<=", "ge": ">=", "geq": ">=", "neq": "!=", "ne": "!=",
                   "cdot": "dot.op", "times": "times", "to": "->", "infty": "infinity", "approx": "approx",
                   "equiv": "equiv", "in": "in", "top": "T", "quad": "quad", "dots": "dots",
                   "ldots": "dots", "cdots": "dots.c", "Rightarrow": "=>", "prec": "prec", "succ": "succ",
                   "preceq": "prec.eq", "succeq": "succ.eq", "partial": "diff", "sum": "sum",
                   "min": "min", "max": "max", "sin": "sin", "cos": "cos", "exp": "exp", "log": "log",
                   "ln": "ln", "det": "det", "lVert": "||", "rVert": "||", ",": "thin", " ": " "}
_LATEX_ACCENTS = {"dot": "dot", "ddot": "dot.double", "tilde": "tilde", "bar": "macron", "hat": "hat",
                  "sqrt": "sqrt", "mathrm": "upright", "text": "upright", "mathbf": "bold"}


def latex_span_to_typst(latex: str) -> str | None:
    """Typst math for the simple LaTeX of a paragraph's ``$...$`` span, or None.

    Letters, digits, ``_``, ``^``, braces, the operators ``+-=<>()[],.|``,
    Greek letters and a few commands (``\\le``, ``\\dot{}``, ``\\frac``
    ...) are translated; anything else gives None (the caller shows the
    span as text).

    Examples
    --------
    >>> latex_span_to_typst(r"\\dot{V} \\le -\\lambda_1 V"), latex_span_to_typst(r"\\input{x}") is None
    ('dot( V ) <= - lambda_1 V', True)
    """
    out, i, n = [], 0, len(latex)
    pending = []  # accent functions waiting for their {argument}
    while i < n:
        ch = latex[i]
        if ch == "\\":
            m = re.match(r"\\([A-Za-z]+|[, ])", latex[i:])
            if not m:
                return None
            cmd = m.group(1)
            i += m.end()
            if cmd in _GREEK_NAMES:
                out.append(" " + _GREEK_NAMES[cmd] + " ")
            elif cmd in _LATEX_COMMANDS:
                out.append(" " + _LATEX_COMMANDS[cmd] + " ")
            elif cmd == "frac":
                out.append(" frac")
                pending.append("frac")
            elif cmd in _LATEX_ACCENTS:
                if i >= n or latex[i] != "{":
                    return None
                out.append(" " + _LATEX_ACCENTS[cmd])
            else:
                return None
        elif ch == "{":
            if out and out[-1] == ")" and pending and pending[-1] == "frac2":  # second frac argument
                out[-1] = ", "
                pending.pop()
            else:
                out.append("(")
            i += 1
        elif ch == "}":
            out.append(")")
            if pending and pending[-1] == "frac":
                pending[-1] = "frac2"
            i += 1
        elif ch.isascii() and ch.isalpha():
            out.append(" " + ch + " ")
            i += 1
        elif ch.isdigit() or ch in "+-=<>()[],.|_^' ":
            out.append(ch)
            i += 1
        elif ch in "λΛεμτθωξζ≤≥":
            out.append(" " + ch + " ")
            i += 1
        else:
            return None
    s = "".join(out)
    if s.count("(") != s.count(")") or s.count("[") != s.count("]"):
        return None
    s = re.sub(r"\s+", " ", s).strip()
    s = re.sub(r" ?([_^]) ?", r"\1", s)
    return s or None


def typst_length(width: str) -> str:
    """Check a figure width (``80%``, ``8cm``, ``300pt``) and return it.

    Raises
    ------
    InputError
        If the width is not a number with one of the units % pt mm cm in em.
    """
    if not re.fullmatch(r"\d+(\.\d+)?(%|pt|mm|cm|in|em)", width.strip()):
        raise InputError(f"Figure width: expected a length such as '80%' or '8cm', got {width!r}")
    return width.strip()


_VERDICT_FILLS = {"holds": "rgb(\"#1a7f37\")", "fails": "rgb(\"#cf222e\")", "inconclusive": "rgb(\"#9a6700\")"}
_MARKS = {"holds": "✓", "fails": "✗", "inconclusive": "?"}

_PREAMBLE = """#set document(title: {title}, date: none)
#set page(paper: "a4", margin: 2.2cm, numbering: "1")
#set text(size: 10.5pt)
#set par(justify: false)
#set table(stroke: (x, y) => if y == 0 {{ (bottom: 0.7pt) }} else {{ none }}, inset: (x: 5pt, y: 4pt))
#show figure: set block(breakable: true)
"""

# A block equation wider than the text column is scaled down to fit it (a long
# sum is broken over lines first, so scaling is the safety net for wide
# matrices and long products, never the first resort).
_FIT = """#let lk-fit(body) = layout(size => {
  let w = measure(body).width
  if w > size.width { scale(size.width / w * 100%, reflow: true, body) } else { body }
})"""

# A sum wider than this (characters of its one-line text, a proxy for its
# typeset width) is broken over lines of about _LINE.
_LONG = 90
_LINE = 70


class TypstRenderer(Renderer):
    """Render documents to Typst source.

    Parameters
    ----------
    standalone : bool
        True gives a complete document (page set-up, title block); False
        the body only, for ``#include``.
    figure_root : str, optional
        A directory: figure paths are written relative to it (as Typst
        root-relative paths ``/...``), so the document compiles with
        ``root=figure_root`` from anywhere. None writes them as given.

    Examples
    --------
    >>> from lyapkit.report.document import Document, Paragraph
    >>> src = TypstRenderer().render(Document("PD #1", (Paragraph("$x$ costs 5*"),)))
    >>> "PD \\\\#1" in src and "costs 5\\\\*" in src
    True
    """

    format_name = "typst"

    def __init__(self, standalone: bool = True, figure_root: str | None = None):
        self.standalone = standalone
        self.figure_root = figure_root

    def finish(self, fragment: str) -> str:
        """End the output with exactly one newline."""
        return fragment.rstrip("\n") + "\n"

    # structure -------------------------------------------------------
    def _render_Document(self, node, depth):
        body = self.dispatch_all(node.children, depth + 1)
        head = []
        if self.standalone:
            head.append(_PREAMBLE.format(title=typst_string(node.title)))
        head.append(f"#align(center, text(size: 16pt, weight: \"bold\")[{escape_typst(node.title)}])")
        if node.meta:
            items = [f"_{escape_typst(str(k))}:_ {escape_typst(str(v))}" for k, v in node.meta.items()]
            head.append("#align(center)[" + " #h(1em) ".join(items) + "]")
        head.append(_FIT)
        return "\n\n".join(head + body)

    def _render_Section(self, node, depth):
        level = "=" * min(max(depth, 1), 6)
        return "\n\n".join([f"{level} {escape_typst(node.title)}"] + self.dispatch_all(node.children, depth + 1))

    # blocks ----------------------------------------------------------
    def _render_Paragraph(self, node, depth):
        return self._text(node.text)

    def _render_Equation(self, node, depth):
        body = typst_math(node.lhs)
        if node.rhs is not None:
            rel = _RELATIONS.get(node.relation, typst_string(node.relation))
            if isinstance(node.rhs, sympy.Add) and len(to_text(node.rhs)) > _LONG:
                body += f" &{rel} " + self._broken_sum(node.rhs)
            else:
                body += f" {rel} {typst_math(node.rhs)}"
        if node.label:
            return (f"#lk-fit(math.equation(block: true, numbering: _ => {typst_string('(' + str(node.label) + ')')}, "
                    f"$ {body} $))")
        return f"#lk-fit($ {body} $)"

    @staticmethod
    def _broken_sum(expr) -> str:
        printer = TypstPrinter()
        lines, line, used = [], [], 0
        for term in expr.as_ordered_terms():
            neg = term.could_extract_minus_sign()
            s = printer.doprint(-term if neg else term)
            size = len(to_text(term)) + 3
            if line and used + size > _LINE:
                lines.append(" ".join(line))
                line, used = [], 0
            first = not line and not lines
            line.append(("-" if neg else "") + s if first else ("- " if neg else "+ ") + s)
            used += size
        lines.append(" ".join(line))
        return " \\\n  & quad ".join(lines)

    def _render_Table(self, node, depth):
        rows = [[self._cell(c) for c in row] for row in node.rows]
        return self._table([escape_typst(str(h)) for h in node.headers], rows, None, node.caption)

    def _render_ChecksTable(self, node, depth):
        rows = [[escape_typst(c.name), self._verdict(c.verdict), escape_typst(c.detail)] for c in node.checks]
        return self._table(["Check", "Verdict", "Detail"], rows, "(auto, auto, 1fr)", node.caption)

    def _render_Code(self, node, depth):
        lang = f", lang: {typst_string(node.language)}" if node.language else ""
        return f"#raw({typst_string(node.text.rstrip(chr(10)))}, block: true{lang})"

    def _render_List(self, node, depth):
        func = "enum" if node.ordered else "list"
        items = ",\n  ".join(f"[{self._item(i)}]" for i in node.items)
        return f"#{func}(\n  {items},\n)"

    def _render_Figure(self, node, depth):
        path = node.path
        if self.figure_root is not None:
            rel = os.path.relpath(os.path.abspath(path), os.path.abspath(self.figure_root))
            path = "/" + rel.replace(os.sep, "/")
        width = f", width: {typst_length(node.width)}" if node.width else ""
        caption = f", caption: [{escape_typst(node.caption)}]" if node.caption else ""
        return f"#figure(image({typst_string(path)}{width}){caption})"

    # helpers ---------------------------------------------------------
    def _text(self, text: str) -> str:
        """Escaped text, its ``$...$`` spans as Typst math when they translate."""
        out, pos = [], 0
        for m in MATH_SPAN.finditer(text):
            out.append(escape_typst(text[pos:m.start()].replace(r"\$", "$")))
            math = latex_span_to_typst(m.group(1))
            out.append(f"${math}$" if math is not None else escape_typst(m.group(0)))
            pos = m.end()
        out.append(escape_typst(text[pos:].replace(r"\$", "$")))
        return "".join(out)

    def _item(self, value: Any) -> str:
        if is_math(value):
            return f"${typst_math(value)}$"
        return self._text(str(value))

    @staticmethod
    def _verdict(verdict: str) -> str:
        return f"#text(fill: {_VERDICT_FILLS[verdict]})[{_MARKS[verdict]} {verdict}]"

    def _cell(self, value: Any) -> str:
        verdict = verdict_of(value)
        if verdict is not None:
            return self._verdict(verdict)
        if is_math(value) or (isinstance(value, (int, float)) and not isinstance(value, bool)):
            # safe: value is an int or float here (text is escaped below, never parsed)
            return f"${typst_math(sympy.sympify(value) if not is_math(value) else value)}$"
        return escape_typst(str(value))

    @staticmethod
    def _table(headers, rows, columns, caption) -> str:
        ncol = len(headers)
        cols = columns or str(ncol)
        cells = ["table.header(" + ", ".join(f"[*{h}*]" for h in headers) + ")"]
        cells += [", ".join(f"[{c}]" for c in row) for row in rows]
        table = f"table(\n  columns: {cols},\n  align: left,\n  " + ",\n  ".join(cells) + ",\n)"
        if caption:
            return f"#figure({table}, caption: [{escape_typst(caption)}], kind: table)"
        return "#" + table


def _figures(node) -> list:
    if isinstance(node, Figure):
        return [node.path]
    if isinstance(node, (Document, Section)):
        return [p for c in node.children for p in _figures(c)]
    return []


def _anchored(node, base):
    """The tree with every relative figure path made absolute against ``base`` (the output's directory:
    a document's figures are written next to it and referenced by their names)."""
    from dataclasses import replace

    if isinstance(node, Figure):
        return node if os.path.isabs(node.path) else replace(node, path=os.path.join(base, node.path))
    if isinstance(node, (Document, Section)):
        return replace(node, children=tuple(_anchored(c, base) for c in node.children))
    return node


def _compile(source, path, fmt, root, ppi):
    import typst

    path = os.fspath(path)
    out_dir = os.path.dirname(os.path.abspath(path))
    if isinstance(source, Node):
        source = _anchored(source, out_dir)
        figs = [os.path.abspath(p) for p in _figures(source)]
        if root is None:
            root = os.path.commonpath([out_dir] + [os.path.dirname(f) for f in figs])
        source = TypstRenderer(figure_root=root).render(source)
    elif root is None:
        root = out_dir
    kwargs = {"format": fmt, "root": os.fspath(root)}
    if ppi is not None:
        kwargs["ppi"] = float(ppi)
    try:
        typst.compile(source.encode("utf-8"), output=path, **kwargs)
    except typst.TypstError as err:
        raise InputError(f"{path}: Typst could not compile the report: {err}") from None
    return path


def write_pdf(doc_or_source: Node | str, path, *, root=None, ppi=None) -> str:
    """Compile a document (or Typst source) to a PDF file.

    Parameters
    ----------
    doc_or_source : Node or str
        A document, rendered with :class:`TypstRenderer`, or Typst source.
    path : str or path-like
        The PDF to write.
    root : str, optional
        The Typst project root: files the source reads (figures) must lie
        under it. Default: for a document, the common parent of the output's
        directory and every figure; for source, the output's directory.
    ppi : float, optional
        Unused for PDF (accepted for symmetry with :func:`write_png`).

    Returns
    -------
    str
        ``path``.

    Raises
    ------
    InputError
        If Typst reports an error (e.g. a figure outside ``root``).
    """
    return _compile(doc_or_source, path, "pdf", root, None)


def write_png(doc_or_source: Node | str, path, *, root=None, ppi=None) -> str:
    """Compile a document (or Typst source) to PNG.

    Like :func:`write_pdf`. A one-page document writes ``path``; for more
    pages, give a path with ``{p}`` (``report-{p}.png``), which Typst
    replaces by the page number. ``ppi`` sets the resolution (default 144).
    """
    return _compile(doc_or_source, path, "png", root, ppi)
