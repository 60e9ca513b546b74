"""Safe parsing of math text into sympy objects (DESIGN.md decision 5).

Text from files and the command line never reaches ``eval``, ``exec`` or
sympy's string parser: it is parsed with :func:`ast.parse` and built from a
whitelisted tree. Allowed are numbers (decimals read exactly from their
digits), declared names and ``pi``, ``+ - * / ** @``, unary signs, list
literals for vectors and matrices, and calls of sin, cos, tan, exp, log, sqrt,
abs, diag, eye, zeros, ones and transpose. Limits on the text, the tree,
numbers, exponents, calls and matrix work keep every call prompt, and every
refusal is a one-line :class:`~lyapkit.errors.InputError`.

Every number in a parsed value is 0 or of magnitude 1e-15 to 1e15 (the
documented range, :func:`check_range`; literals have at most 400 digits), so
no consumer's float guess overflows or underflows.
"""

import ast
import math
import operator
import re

import sympy as sp
from sympy.matrices import MatrixBase

from .errors import InputError

__all__ = ["parse_expr", "parse_number", "parse_vector", "parse_reals", "parse_matrix", "parse_assignment",
           "check_range", "parse_toml", "TomlFloat", "MAX_MAGNITUDE", "MIN_MAGNITUDE", "RANGE_TEXT", "exact_value",
           "split_top", "spec_items"]

MAX_TEXT, MAX_DEPTH, MAX_NODES, MAX_DIM, MAX_CALLS = 10_000, 60, 5_000, 100, 200
MAX_DIGITS, MAX_BITS, ROOT_BITS = 400, 10_000, 256
MAX_WORK, ENTRY_COST = 1_000_000, 5  # weighted scalar operations in matrix arithmetic
# The documented range of every number a user types (README, "Numbers"): 0, or a magnitude from
# 1e-15 to 1e15. It holds every real robot and gain with orders to spare (masses 1e-3..1e4 kg,
# inertias from 1e-6 kg m^2, gains 1e-3..1e7) and keeps the float guesses made downstream finite:
# a product of twenty such numbers still lies within 1e-300..1e300 (floats: 1e-308..1e308).
MAX_MAGNITUDE = sp.Integer(10) ** 15
MIN_MAGNITUDE = 1 / MAX_MAGNITUDE
RANGE_TEXT = "lyapkit accepts 0 and magnitudes from 1e-15 to 1e15"
_SCALAR_FUNCS = {"sin": sp.sin, "cos": sp.cos, "tan": sp.tan, "exp": sp.exp,
                 "log": sp.log, "sqrt": sp.sqrt, "abs": sp.Abs}
_FUNC_NAMES = (*_SCALAR_FUNCS, "diag", "eye", "zeros", "ones", "transpose")
_FUNCS = ", ".join(sorted(_FUNC_NAMES))
_OPS = {ast.Add: "+", ast.Sub: "-", ast.Mult: "*", ast.Div: "/", ast.Pow: "**", ast.MatMult: "@",
        ast.USub: "-", ast.UAdd: "+", ast.Mod: "%", ast.FloorDiv: "//", ast.LShift: "<<",
        ast.RShift: ">>", ast.BitOr: "|", ast.BitAnd: "&", ast.BitXor: "^", ast.Not: "not",
        ast.Invert: "~"}
_ALLOWED_OPS = (ast.Add, ast.Sub, ast.Mult, ast.Div, ast.Pow, ast.MatMult, ast.USub, ast.UAdd)
_REFUSED = {ast.Attribute: "attribute access is", ast.Subscript: "indexing is",
            ast.Lambda: "lambda is", ast.Compare: "comparisons are",
            ast.ListComp: "comprehensions are", ast.SetComp: "comprehensions are",
            ast.DictComp: "comprehensions are", ast.GeneratorExp: "comprehensions are",
            ast.BoolOp: "boolean operators (and/or) are", ast.IfExp: "conditional expressions are",
            ast.NamedExpr: "assignment expressions (:=) are", ast.Dict: "dict literals are",
            ast.Set: "set literals are", ast.Tuple: "tuples are", ast.JoinedStr: "f-strings are",
            ast.Starred: "starred arguments are", ast.Slice: "slices are"}
_FLOAT = re.compile(r"(\d*)(?:\.(\d*))?(?:[eE]([+-]?\d+))?")
_LONG_DIGITS = re.compile(r"(?<![A-Za-z_\d])\d[\d_]{%d,}" % MAX_DIGITS)  # CPython refuses ints over 4300 digits


def _fail(what, msg):
    return InputError(" ".join(f"{what}: {msg}".split()))  # always one line


def _show(text, limit=60):
    text = " ".join(str(text).split())
    return text if len(text) <= limit else text[:limit - 3] + "..."


def _compact(v):
    """A short form of a number: its exact text when short, else 3 significant digits."""
    if v.is_Rational and v.p.bit_length() + v.q.bit_length() <= 140 and len(str(v)) <= 20:  # short: exact
        return str(v)
    try:
        return str(sp.N(v, 3))
    except (TypeError, ValueError, ArithmeticError, RecursionError):
        return _show(v, 20)


def _out_of_range(what, shown):
    return _fail(what, f"{shown} is out of range ({RANGE_TEXT})")


def _in_range(v):
    """Whether one number (a sympy scalar with no symbols) lies in the documented range."""
    if v.is_Rational:
        a = abs(v)
        return a == 0 or MIN_MAGNITUDE <= a <= MAX_MAGNITUDE
    try:
        a = abs(sp.N(v, 15))
    except (ValueError, TypeError, ArithmeticError, RecursionError):
        return True  # not evaluable here: the consumer decides (a verdict never rests on a float)
    if not a.is_Number:
        return True
    return a == 0 or MIN_MAGNITUDE / 2 <= a <= 2 * MAX_MAGNITUDE  # rounding of sp.N at the edges


def check_range(value, what="number"):
    """Refuse a value holding a number outside the documented range.

    Every number in ``value`` is checked: each entry of a matrix and, in an
    expression, every numeric part (the coefficient 1e20 of ``1e20*x``, the
    ``exp(1000)`` inside ``sin(exp(1000))``). Allowed are 0 and magnitudes
    from 1e-15 to 1e15 (:data:`MIN_MAGNITUDE`, :data:`MAX_MAGNITUDE`).

    Parameters
    ----------
    value : sympy.Basic or sympy.MatrixBase or int
        The value to check.
    what : str
        The option or file field, the prefix of the message.

    Returns
    -------
    The value, unchanged.

    Raises
    ------
    InputError
        ``"{what}: 1.00e+20 is out of range (lyapkit accepts 0 and ...)"``.

    Examples
    --------
    >>> check_range(sp.Rational(1, 10**20), "--gain Kd")
    Traceback (most recent call last):
    ...
    lyapkit.errors.InputError: --gain Kd: 1.00e-20 is out of range (lyapkit accepts 0 and magnitudes from 1e-15 to 1e15)
    """
    if isinstance(value, int) and not isinstance(value, bool):
        value = sp.Integer(value)
    seen, stack = set(), list(set(_entries(value)))
    while stack:
        node = stack.pop()
        if node in seen or not isinstance(node, sp.Basic):
            continue
        seen.add(node)
        if node.is_number and not (node.is_Rational or node.is_NumberSymbol) and not _in_range(node):
            raise _out_of_range(what, _compact(node))
        if node.is_Rational and not _in_range(node):
            raise _out_of_range(what, _compact(node))
        stack.extend(node.args)
    return value


def _is_mat(v):
    return isinstance(v, MatrixBase)


def _entries(v):
    return v.flat() if _is_mat(v) else [v]  # flat() is fast; iterating a matrix is not


def _bits(v):
    """Bit size of the largest number at the top of ``v`` (or of its entries)."""
    if _is_mat(v):
        return max(map(_bits, set(v.flat())), default=0)
    best = 0
    for a in (v, *(v.args if v.is_Add or v.is_Mul else ())):
        if (a.is_Mul or a.is_Pow) and a.args:
            a = a.args[0]  # a coefficient, or a numeric base
        if a.is_Rational:
            best = max(best, a.p.bit_length(), a.q.bit_length())
    return best


def _weight(v):
    """Cost of one scalar operation on entries like those of ``v``."""
    entries = _entries(v)
    if all(e.is_Rational for e in entries):
        return 1 + _bits(v) // 128
    size, stack = 0, entries[:]  # symbolic entries cost by their (bounded) tree size,
    while stack and size < MAX_WORK // 20:  # since matrix products share subtrees
        size += 1
        stack.extend(stack.pop().args)
    return 50 + 20 * size // len(entries)


def _as_text(text, what):
    if isinstance(text, bool) or not isinstance(text, (str, int, float)):
        raise _fail(what, f"expected text, got {type(text).__name__}")
    if isinstance(text, float) and not math.isfinite(text):
        raise _fail(what, f"expected a finite number, got {text}")
    if isinstance(text, TomlFloat) and text.strip().lower().lstrip("+-") in ("inf", "nan"):
        raise _fail(what, f"expected a finite number, got {text.strip()}")
    return text.strip() if isinstance(text, str) else repr(text)  # float: its shortest text


def _tree(text, what):
    """Parse text into an AST, refusing long or deeply bracketed text first."""
    if not text:
        raise _fail(what, "empty expression")
    if len(text) > MAX_TEXT:
        raise _fail(what, f"text is too long ({len(text)} characters, at most {MAX_TEXT})")
    long = _LONG_DIGITS.search(text)
    if long:
        start = long.start()
        while start and text[start - 1] in "0123456789._":  # show the literal from its start (0.000...)
            start -= 1
        raise _fail(what, f"number literal '{_show(text[start:long.end()], 20)}' has more than {MAX_DIGITS} digits")
    depth = 0
    for ch in text:  # ast.parse itself can crash on deep nesting
        depth = depth + 1 if ch in "([{" else max(depth - 1, 0) if ch in ")]}" else depth
        if depth > MAX_DEPTH:
            raise _fail(what, f"brackets are nested deeper than {MAX_DEPTH}")
    try:
        return ast.parse(text, mode="eval")
    except (SyntaxError, ValueError):
        raise _fail(what, f"cannot parse '{_show(text)}': invalid syntax") from None
    except (RecursionError, MemoryError):
        raise _fail(what, "expression is too long or too deeply nested to parse") from None


def _decimal(src, what):
    """Exact value of a decimal/scientific literal: at most 400 digits; far exponents are out of range."""
    m = _FLOAT.fullmatch(src)
    if not m or not (m[1] or m[2]):
        raise _fail(what, f"cannot read number literal '{_show(src, 20)}'")
    whole, frac, exp = m[1], m[2] or "", (m[3] or "0").lstrip("+")
    if len(whole + frac) > MAX_DIGITS:
        raise _fail(what, f"number literal '{_show(src, 20)}' has more than {MAX_DIGITS} digits")
    mant = int(whole + frac or "0")
    if mant == 0:
        return sp.Integer(0)
    sign, exp = (-1, exp[1:]) if exp.startswith("-") else (1, exp)
    exp = exp.lstrip("0") or "0"
    if len(exp) > 4:  # |exponent| >= 10000 with at most 400 digits: far outside the range
        raise _out_of_range(what, _show(src, 20))
    shift = sign * int(exp) - len(frac)
    order = len(str(mant)) - 1 + shift  # mant * 10**shift lies in [10**order, 10**(order + 1))
    if not -20 <= order <= 20:
        raise _out_of_range(what, _show(src, 20))
    if shift >= 0:
        return sp.Integer(mant * 10**shift)  # safe: validated digits and exponent
    return sp.Rational(mant, 10**-shift)  # safe: validated digits and exponent


class _Builder:
    """Check a parsed tree against the whitelist, then build sympy objects."""

    def __init__(self, text, what, names, matrices):
        self.what, self.names, self.matrices = what, {"pi": sp.pi, **(names or {})}, matrices
        self.lines = [ln.encode() for ln in re.split(r"\r\n|\r|\n", text)]
        self.work, self.calls = MAX_WORK, MAX_CALLS

    def fail(self, msg):
        return _fail(self.what, msg)

    def check(self, root):
        """Refuse anything outside the grammar, before building anything."""
        stack, count = [(root, 1)], 0
        while stack:
            node, depth = stack.pop()
            count += 1
            if count > MAX_NODES:
                raise self.fail(f"expression is too large (more than {MAX_NODES} nodes)")
            if depth > MAX_DEPTH:
                raise self.fail(f"expression is nested deeper than {MAX_DEPTH}")
            kids = []
            if isinstance(node, (ast.BinOp, ast.UnaryOp)) and not isinstance(node.op, _ALLOWED_OPS):
                hint = " (use ** for powers)" if isinstance(node.op, ast.BitXor) else ""
                raise self.fail(f"operator '{_OPS.get(type(node.op), '?')}' is not allowed{hint}")
            if isinstance(node, ast.BinOp):
                stack.append((node.left, depth))  # left chains are built without recursion
                kids = [node.right]
            elif isinstance(node, (ast.UnaryOp, ast.List)):
                kids = node.elts if isinstance(node, ast.List) else [node.operand]
            elif isinstance(node, ast.Name):
                self.lookup(node.id)
            elif isinstance(node, ast.Constant):
                v = node.value
                if isinstance(v, bool) or not isinstance(v, (int, float)):
                    kind = {str: "strings are", bytes: "bytes are", complex: "imaginary numbers are"}
                    raise self.fail(f"{kind.get(type(v), repr(v) + ' is')} not allowed")
            elif isinstance(node, ast.Call):
                f = node.func
                if node.keywords:
                    raise self.fail("keyword arguments are not allowed")
                if isinstance(f, ast.Name) and f.id not in _FUNC_NAMES:
                    raise self.fail(f"unknown function '{_show(f.id, 40)}' (allowed: {_FUNCS})")
                if not isinstance(f, ast.Name) and type(f) not in _REFUSED:
                    raise self.fail(f"only the functions {_FUNCS} can be called")
                kids = node.args if isinstance(f, ast.Name) else [f]
            else:
                raise self.fail(f"{_REFUSED.get(type(node), type(node).__name__ + ' is')} not allowed")
            stack.extend((k, depth + 1) for k in reversed(kids))

    def lookup(self, name):
        if name.startswith("__"):
            raise self.fail(f"name '{_show(name, 40)}' is not allowed")
        if name not in self.names:
            allowed = sorted(self.names)
            shown = ", ".join(allowed[:10]) + (", ..." if len(allowed) > 10 else "")
            raise self.fail(f"unknown name '{_show(name, 40)}' (allowed: {shown})")
        v = self.names[name]
        if not isinstance(v, (sp.Basic, MatrixBase)):
            raise TypeError(f"names[{name!r}] must be a sympy object, not {type(v).__name__}")
        if _is_mat(v) and not self.matrices:
            raise self.fail("matrices are not allowed here")
        return sp.ImmutableMatrix(v) if _is_mat(v) else v

    def charge(self, units):
        self.work -= units
        if self.work < 0:
            raise self.fail("matrix arithmetic is too large to evaluate")

    def count_call(self):  # each function call or root costs sympy milliseconds
        self.calls -= 1
        if self.calls < 0:
            raise self.fail(f"more than {MAX_CALLS} function calls and roots")

    def checked(self, v):
        if _bits(v) > MAX_BITS:
            raise self.fail(f"a number in the result is too large (more than {MAX_BITS} bits)")
        return v

    def build(self, node):
        if isinstance(node, ast.Constant):
            return self.number(node)
        if isinstance(node, ast.Name):
            return self.lookup(node.id)
        if isinstance(node, ast.UnaryOp):
            v = self.build(node.operand)
            return -v if isinstance(node.op, ast.USub) else v
        if isinstance(node, ast.BinOp):
            return self.binop(node)
        if isinstance(node, ast.Call):
            return self.call(node.func.id, [self.build(a) for a in node.args])
        return self.literal(node)

    def number(self, node):
        """Exact value of a number literal, read from its source digits, in the documented range."""
        line = self.lines[node.lineno - 1]
        src = line[node.col_offset:node.end_col_offset].decode().replace("_", "")
        if isinstance(node.value, int):
            if len(src) > MAX_DIGITS:
                raise self.fail(f"number literal '{_show(src, 20)}' has more than {MAX_DIGITS} digits")
            value = sp.Integer(node.value)
        else:
            value = _decimal(src, self.what)
        if not _in_range(value):
            raise _out_of_range(self.what, _show(src, 20))
        return value

    def binop(self, node):
        """Build a left-leaning chain, grouping runs of scalar + - and * /."""
        spine = []
        while isinstance(node, ast.BinOp):
            spine.append(node)
            node = node.left
        group, kind = [self.build(node)], None
        for n in reversed(spine):
            right = self.build(n.right)
            k = {ast.Add: "+", ast.Sub: "+", ast.Mult: "*", ast.Div: "*"}.get(type(n.op))
            if k and not _is_mat(right) and not _is_mat(group[0]):
                if kind not in (None, k):
                    group = [self.flush(kind, group)]
                if isinstance(n.op, ast.Div):
                    if right == 0:
                        raise self.fail("division by zero")
                    right = sp.Pow(right, -1)
                kind = k
                group.append(-right if isinstance(n.op, ast.Sub) else right)
            else:
                group, kind = [self.apply(n.op, self.flush(kind, group), right)], None
        return self.flush(kind, group)

    def flush(self, kind, group):
        """One sympy Add or Mul for a run: sequential sums are quadratic."""
        if len(group) == 1:
            return group[0]
        if kind == "*" and sum(map(_bits, group)) > MAX_BITS:  # bounds the product's numbers
            raise self.fail(f"a number in the result is too large (more than {MAX_BITS} bits)")
        return self.checked(sp.Add(*group) if kind == "+" else sp.Mul(*group))

    def apply(self, op, a, b):
        sym, ma, mb = _OPS[type(op)], _is_mat(a), _is_mat(b)
        if isinstance(op, ast.Pow):
            return self.power(a, b)
        if isinstance(op, ast.MatMult) or (sym == "*" and ma and mb):
            if not (ma and mb):
                raise self.fail("'@' needs a matrix on both sides")
            return self.matmul(a, b)
        if sym in ("+", "-") and not (ma and mb and a.shape == b.shape):
            shapes = "a matrix and a scalar" if not (ma and mb) else \
                f"{a.rows}x{a.cols} and {b.rows}x{b.cols} matrices"
            raise self.fail(f"cannot apply '{sym}' to {shapes}")
        if sym == "/" and (mb or b == 0):
            raise self.fail("division by a matrix is not allowed" if mb else "division by zero")
        m = a if ma else b
        self.charge(ENTRY_COST * m.rows * m.cols * max(_weight(a), _weight(b)))
        fn = {"+": operator.add, "-": operator.sub, "*": operator.mul, "/": operator.truediv}[sym]
        return self.checked(fn(a, b))

    def matmul(self, a, b):
        if a.cols != b.rows:
            raise self.fail(f"cannot multiply {a.rows}x{a.cols} and {b.rows}x{b.cols} matrices")
        self.charge(a.rows * a.cols * b.cols * max(_weight(a), _weight(b)))
        return self.checked(a * b)

    def power(self, a, b):
        if _is_mat(b) or not b.is_Rational:
            raise self.fail(f"exponent must be a rational number, got '{_show(b, 30)}'")
        p, q = b.p, b.q
        if _is_mat(a):
            if q != 1 or not 0 <= p <= 64 or a.rows != a.cols:
                raise self.fail("matrix powers need a square matrix and an integer exponent "
                                f"from 0 to 64, got {a.rows}x{a.cols} ** {_show(b, 30)}")
            result = sp.ImmutableMatrix.eye(a.rows) if p == 0 else a
            for bit in bin(p)[3:]:  # square and multiply, each product charged
                result = self.matmul(result, result)
                result = self.matmul(result, a) if bit == "1" else result
            return result
        limit = 64 if a.free_symbols else 1000
        if abs(p) > limit or q > 64:
            raise self.fail(f"exponent {_show(b, 30)} is too large (at most {limit}, "
                            "with a denominator of at most 64)")
        if _bits(a) * abs(p) > MAX_BITS or (q > 1 and _bits(a) > ROOT_BITS):
            raise self.fail(f"the power ({_show(a, 20)})**{_show(b, 20)} is too large to evaluate")
        if q > 1:
            self.count_call()
        return self.checked(a**b)

    def call(self, name, args):
        k, x = len(args), args[0] if args else None
        self.count_call()
        if name in _SCALAR_FUNCS:
            if k != 1 or _is_mat(x):
                raise self.fail(f"{name}() takes one scalar argument")
            if name == "sqrt" and _bits(x) > ROOT_BITS:
                raise self.fail(f"sqrt() of a number over {ROOT_BITS} bits is not allowed")
            evaluate = True
            if name in ("sin", "cos", "tan") and not x.free_symbols:
                c = x / sp.pi  # sympy rewrites trig of k*pi/q in radicals, slowly for large q
                evaluate = not (c.is_Rational and c.q > 12)
            return self.checked(_SCALAR_FUNCS[name](x, evaluate=evaluate))
        if not self.matrices:
            raise self.fail("matrices are not allowed here")
        if name == "transpose":
            if k != 1 or not _is_mat(x):
                raise self.fail("transpose() takes one matrix argument")
            return x.T
        if name == "diag":
            if not 1 <= k <= MAX_DIM or any(map(_is_mat, args)):
                raise self.fail(f"diag() takes 1 to {MAX_DIM} scalar arguments")
            return sp.ImmutableMatrix(sp.diag(*args))
        if not (k == 1 or (k == 2 and name != "eye")):
            raise self.fail(f"{name}() takes {'one size' if name == 'eye' else 'one or two sizes'}")
        if any(_is_mat(a) or not a.is_Integer or not 1 <= a <= MAX_DIM for a in args):
            raise self.fail(f"{name}(): sizes must be integers from 1 to {MAX_DIM}, "
                            f"got {', '.join(_show(a, 20) for a in args)}")
        self.charge(ENTRY_COST * int(args[0]) * int(args[-1]))
        return getattr(sp.ImmutableMatrix, name)(int(args[0]), int(args[-1]))

    def literal(self, node):
        rows = [isinstance(e, ast.List) for e in node.elts]
        cells = [r.elts for r in node.elts] if rows and all(rows) else [[e] for e in node.elts]
        if not cells or any(not row or any(isinstance(e, ast.List) for e in row) for row in cells):
            raise self.fail("a list must hold numbers, or rows that are lists of numbers")
        if len({len(row) for row in cells}) > 1:
            raise self.fail(f"matrix rows have different lengths {sorted({len(r) for r in cells})}")
        if not self.matrices:
            raise self.fail("matrices are not allowed here")
        if len(cells) > MAX_DIM or len(cells[0]) > MAX_DIM:
            raise self.fail(f"matrix is too large (at most {MAX_DIM}x{MAX_DIM})")
        values = [[self.build(e) for e in row] for row in cells]
        if any(_is_mat(v) for row in values for v in row):
            raise self.fail("matrix entries must be scalars")
        return sp.ImmutableMatrix(values)


def _parse(text, names, what, matrices, vector=False):
    text = _as_text(text, what)
    src = f"[{text}]" if vector and not text.startswith("[") else text
    body = _tree(src, what).body
    if vector and (not isinstance(body, ast.List) or not body.elts
                   or any(isinstance(e, ast.List) for e in body.elts)):
        raise _fail(what, f"expected comma-separated numbers, got '{_show(text)}'")
    builder = _Builder(src, what, names, matrices)
    builder.check(body)
    try:
        value = builder.build(body)
    except (RecursionError, MemoryError, OverflowError):
        raise _fail(what, "expression is too large to evaluate") from None
    except sp.ShapeError as exc:
        raise _fail(what, f"shape mismatch: {exc}") from None
    bad = (sp.zoo, sp.nan, sp.oo, -sp.oo)
    if any(e in bad or (not e.is_Number and e.has(*bad)) for e in set(_entries(value))):
        raise _fail(what, f"'{_show(text)}' is undefined or infinite")
    return check_range(value, what)


def parse_expr(text, names=None, *, what="expression", matrices=True):
    """Parse one math expression into a sympy object.

    Parameters
    ----------
    text : str
        The expression, e.g. ``"2*m1 + m2"`` or ``"diag(100, 50)"``; an int or
        float is read from its shortest text (``0.1`` is 1/10).
    names : dict, optional
        Identifiers that may appear, mapped to sympy objects (symbols,
        expressions or matrices); ``pi`` is always available.
    what : str
        What is parsed, the prefix of error messages (``"--gain Kd"``).
    matrices : bool
        Whether list literals, matrix names and matrix functions may appear.

    Returns
    -------
    sympy.Basic
        An exact expression, or an ``ImmutableMatrix``; never a ``Float``.

    Raises
    ------
    InputError
        Text outside the grammar or the limits, an unknown name, a shape
        mismatch, or an undefined result (division by zero).

    Examples
    --------
    >>> import sympy as sp
    >>> m1, m2 = sp.symbols("m1 m2")
    >>> parse_expr("2*m1 + m2/10", {"m1": m1, "m2": m2})
    2*m1 + m2/10
    >>> parse_expr("[[1, 0.5], [0.5, 1]] @ [2, 2]").T
    Matrix([[3, 3]])
    >>> parse_expr("x.real", what="--gain Kd")
    Traceback (most recent call last):
    ...
    lyapkit.errors.InputError: --gain Kd: attribute access is not allowed
    """
    return _parse(text, names, what, matrices)


def parse_matrix(text, names=None, *, what="matrix"):
    """Parse a matrix or scalar expression, such as a gain.

    Parameters
    ----------
    text : str
        E.g. ``"[[20, 1], [1, 10]]"``, ``"5*eye(2)"``, ``"diag(100, 50)"``.
    names : dict, optional
        Identifiers that may appear, as for :func:`parse_expr`.
    what : str
        The prefix of error messages.

    Returns
    -------
    sympy.ImmutableMatrix or sympy.Expr
        A matrix, or a scalar when the text is one.

    Examples
    --------
    >>> parse_matrix("diag(100, 50) + [[0, 1], [1, 0]]")
    Matrix([
    [100,  1],
    [  1, 50]])
    """
    return _parse(text, names, what, True)


def parse_number(text, *, what="number"):
    """Parse an exact number: no names and no matrices.

    Parameters
    ----------
    text : str
        Numbers, ``pi``, arithmetic and scalar functions of numbers, e.g.
        ``"0.1"``, ``"1/3"``, ``"2.5e-3"``, ``"pi/2"``, ``"sqrt(2)"``.
    what : str
        The prefix of error messages.

    Returns
    -------
    sympy.Expr
        An exact number with no free symbols (``Rational``, never ``Float``).

    Examples
    --------
    >>> parse_number("2.5e-3"), parse_number("pi/2 - 1/3")
    (1/400, -1/3 + pi/2)
    """
    return _parse(text, None, what, False)


def parse_vector(text, n=None, *, what="vector"):
    """Parse comma-separated numbers into a list of exact numbers.

    Parameters
    ----------
    text : str or list
        ``"0.3,0.7"`` or ``"[0.3, 0.7]"``; a list (e.g. from TOML) is read
        item by item with :func:`parse_number`.
    n : int, optional
        The required number of values.
    what : str
        The prefix of error messages.

    Returns
    -------
    list of sympy.Expr

    Examples
    --------
    >>> parse_vector("0.3, 0.7", 2)
    [3/10, 7/10]
    >>> parse_vector("[1, 2, 3]", 2, what="--q0")
    Traceback (most recent call last):
    ...
    lyapkit.errors.InputError: --q0: expected 2 values, got 3
    """
    if isinstance(text, (list, tuple)):
        values = [parse_number(t, what=f"{what}[{i}]") for i, t in enumerate(text)]
    else:
        values = _parse(text, None, what, True, vector=True).flat()
    if n is not None and len(values) != n:
        raise _fail(what, f"expected {n} values, got {len(values)}")
    return values


def parse_reals(text, n=None, *, what="vector"):
    """:func:`parse_vector`, then each value as a float that must be a finite real number.

    Examples
    --------
    >>> parse_reals("pi/2, 1")
    [1.5707963267948966, 1.0]
    """
    vals = []
    for v in parse_vector(text, n, what=what):
        x = complex(v.evalf()) if v.is_number else None
        if x is None or x.imag != 0 or not math.isfinite(x.real):
            raise _fail(what, f"{_compact(v) if v.is_number else _show(v, 40)} is not a finite real number")
        vals.append(x.real)
    return vals


def parse_assignment(text, *, what="assignment"):
    """Split ``NAME=VALUE`` text into its name and its value text.

    Parameters
    ----------
    text : str
        E.g. ``"Kd=diag(10, 5)"``; NAME must be a Python identifier.
    what : str
        The prefix of error messages.

    Returns
    -------
    tuple of str
        ``(name, value)``, both stripped; the value is not parsed.

    Examples
    --------
    >>> parse_assignment("Kd = diag(10, 5)")
    ('Kd', 'diag(10, 5)')
    """
    name, sep, value = _as_text(text, what).partition("=")
    name, value = name.strip(), value.strip()
    if not sep or not name.isidentifier() or not value or value.startswith("="):
        raise _fail(what, f"expected NAME=VALUE, got '{_show(text)}'")
    return name, value


_DECIMAL = None


def decimal_fraction(text, *, what="number"):
    """Exact Fraction of a plain decimal/scientific literal with bounded size.

    For numbers read from files (TOML floats, URDF attributes): at most 400
    digits and an exponent of at most 400 in magnitude, so a literal such as
    ``1e999999999`` is refused instead of building a huge integer.

    Examples
    --------
    >>> decimal_fraction("0.1")
    Fraction(1, 10)
    """
    import re
    from fractions import Fraction

    global _DECIMAL
    if _DECIMAL is None:
        _DECIMAL = re.compile(r"[+-]?(\d+\.?\d*|\.\d+)([eE]([+-]?\d+))?")
    t = str(text).strip()
    m = _DECIMAL.fullmatch(t)
    if m is None:
        raise InputError(f"{what}: '{t[:60]}' is not a number")
    digits = sum(ch.isdigit() for ch in m.group(1))
    if digits > 400 or (m.group(3) and abs(int(m.group(3))) > 400):
        raise InputError(f"{what}: '{t[:60]}' is out of range (at most 400 digits and |exponent| <= 400)")
    return Fraction(t)


class TomlFloat(str):
    """A TOML float kept as its text, so that the safe parser reads it exactly (0.1 is 1/10)."""


def parse_toml(text, *, source, malformed="malformed TOML"):
    """Read TOML text for lyapkit: floats as :class:`TomlFloat`, every failure naming ``source``.

    Parameters
    ----------
    text : str
        The content of a robot or gains file.
    source : str
        The file name, the prefix of messages.
    malformed : str
        What a TOML syntax error is called after ``source:``.

    Returns
    -------
    dict
        As :func:`tomllib.loads`, with floats kept as text (``TomlFloat``).

    Raises
    ------
    InputError
        Malformed TOML, an integer of more than 4300 digits (refused by
        Python) or arrays nested too deeply to read, with the line.

    Examples
    --------
    >>> parse_toml("Kd = 1e-3", source="gains.toml")
    {'Kd': '1e-3'}
    >>> parse_toml("Kd = [[[[1]]]" + "]", source="g.toml")["Kd"]
    [[[[1]]]]
    """
    import tomllib

    try:
        return tomllib.loads(text, parse_float=TomlFloat)
    except tomllib.TOMLDecodeError as exc:
        raise InputError(f"{source}: {malformed}: {_show(str(exc).splitlines()[0], 120)}") from None
    except ValueError:  # CPython's limit on int() of long digit strings
        where = _toml_where(text, lambda line: _LONG_DIGITS.search(line.split("#")[0]))
        raise InputError(f"{source}: {where}an integer has more than {MAX_DIGITS} digits "
                         f"({RANGE_TEXT})") from None
    except (RecursionError, MemoryError):
        depth = [0]

        def deep(line):
            for ch in line.split("#")[0]:
                depth[0] += 1 if ch in "[{" else -1 if ch in "]}" else 0
                if depth[0] > MAX_DEPTH:
                    return True
            return False

        raise InputError(f"{source}: {_toml_where(text, deep)}arrays or tables are nested too deeply "
                         "to read") from None


def _toml_where(text, hit):
    """'line N (key): ' of the first line where ``hit(line)`` is true, or ''."""
    table = ""
    for number, line in enumerate(text.splitlines(), start=1):
        head = re.match(r"\s*\[\[?\s*([\w.\"'-]+)\s*\]", line)
        if head:
            table = head[1] + "."
        if hit(line):
            key = re.match(r"\s*([\w\"'.-]+)\s*=", line)
            return f"line {number} ({table}{key[1]}): " if key else f"line {number}: "
    return ""


def exact_value(x, field):
    """A Python, numpy or sympy number as an exact sympy number; floats by their shortest repr (0.1 -> 1/10).

    The value a user typed as a float is the shortest decimal that round-trips,
    so 0.1 is 1/10 and 100.0 is 100. Other sympy objects pass unchanged (the
    caller decides what it accepts); errors are ``InputError(field=field)``.

    Examples
    --------
    >>> exact_value(0.1, ("gain", "Kd")), exact_value(3, ("tool", None))
    (1/10, 3)
    >>> exact_value(float("nan"), ("tool", None))
    Traceback (most recent call last):
    ...
    lyapkit.errors.InputError: tool: nan is not a finite number
    """
    from fractions import Fraction
    from numbers import Integral, Rational

    if isinstance(x, bool):
        raise InputError(field=field, detail="expected a number, got a bool")
    if isinstance(x, sp.Basic):
        return sp.Rational(str(x)) if isinstance(x, sp.Float) else x
    if isinstance(x, Integral):
        return sp.Integer(int(x))
    if isinstance(x, (Fraction, Rational)):
        return sp.Rational(int(x.numerator), int(x.denominator))
    if isinstance(x, float) or getattr(getattr(x, "dtype", None), "kind", "") == "f":
        f = float(x)
        if not math.isfinite(f):
            raise InputError(field=field, detail=f"{f} is not a finite number")
        fr = Fraction(repr(f))  # the shortest decimal that round-trips: the number the user typed
        return sp.Rational(fr.numerator, fr.denominator)
    raise InputError(field=field, detail="expected text, a number (int, float, Fraction, numpy or sympy) or a "
                     f"matrix of them, got {type(x).__name__}")


def split_top(text):
    """Split at the commas outside parentheses and brackets: ``"a=diag(1,2),b=3"`` -> ``["a=diag(1,2)", "b=3"]``."""
    parts, depth, cur = [], 0, ""
    for ch in text:
        depth += ch in "(["
        depth -= ch in ")]"
        if ch == "," and depth == 0:
            parts.append(cur)
            cur = ""
        else:
            cur += ch
    return parts + [cur]


def spec_items(text, what, error=None):
    """``a=1,2,b=3`` -> {"a": "1,2", "b": "3"}: a comma-separated item without '=' continues the value.

    Errors are ``error(message)`` (default: an InputError), the message starting with ``what``.

    Examples
    --------
    >>> spec_items("normal=0,1,offset=0.4,K=diag(1, 2)", "wall")
    {'normal': '0,1', 'offset': '0.4', 'K': 'diag(1, 2)'}
    """
    error = error or InputError
    out, last = {}, None
    for item in split_top(text):
        name, sep, value = item.partition("=")
        if sep and name.strip().isidentifier():
            last = name.strip()
            if last in out:
                raise error(f"{what}: {last} given twice")
            out[last] = value.strip()
        elif last is None:
            raise error(f"{what}: expected NAME=VALUE items, got '{item.strip()}'")
        else:
            out[last] += "," + item.strip()
    return out
