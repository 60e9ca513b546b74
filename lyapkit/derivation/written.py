"""Derivations that people write, read from a file and checked step by step (``lyapkit check``).

A derivation file (TOML, ``derivations/FORMAT.md``) declares its symbols and what is known about them,
definitions, the plant and the law (or a closed-loop relation), the assumptions, a chain of steps and
claims. :func:`load_derivation` reads it (math through the safe reader :mod:`lyapkit.derivation.mathtext`)
into the matrix vocabulary of :mod:`lyapkit.derivation.symbols`; :func:`check_written` decides every step
with the engine ``derive`` uses: generic instances with exactly the declared structure (symbolic entries
for n = 1, 2, 3; exact random probes for n = 4, 5; task-space sizes (n, m) when J appears).

How a step follows from the previous one is read off its left side: the same left side means the same
value; ``\\dot{V}`` after ``V`` means the time derivative; ``0`` means the value vanishes. In each case the
closed loop may be used: the highest derivative of q (qddot) is eliminated through the plant and the law,
A qddot = F, exactly: det(A) (rest) + a^T adj(A) F = 0 (no division). Time derivatives are taken
symbolically (:func:`tdiff`, the product rule on matrix expressions; gains are constant unless
declared ``varying``).

A failing step gets a diagnosis (:mod:`lyapkit.derivation.repair`): the residual, a concrete
counterexample in the declared structure, which missing assumption from a catalogue would make it hold
("holds only if ..."), and a repair found by a bounded search over single edits.
"""

from __future__ import annotations

import random
from dataclasses import dataclass, field, replace
from functools import lru_cache
from pathlib import Path

import sympy as sp

from ..errors import InputError
from ..verdict import FAILS, HOLDS, INCONCLUSIVE, worst
from . import symbols as S
from .backends import evaluate
from .steps import TASK_PROBES, TASK_SIZES, generic_backend

__all__ = ["WrittenDerivation", "WrittenStep", "Claim", "load_derivation", "sources_folder", "parse_derivation", "check_written",
           "CheckedStep", "CheckedDerivation", "tdiff", "MAX_STEPS"]

#: at most this many steps and claims in one file (bounded work)
MAX_STEPS = 60
#: the repair search tries at most this many single edits in one file (the first failing step first)
MAX_REPAIR_EDITS = 300
KINDS = ("matrix", "vector", "scalar")
PROPS = ("symmetric", "skew", "diagonal", "scalar", "positive definite", "positive semidefinite", "constant",
         "varying", "christoffel", "task", "jacobian", "inertia", "coriolis", "coordinates", "desired", "gravity",
         "nonsingular", "positive")
#: reserved names and their engine symbols (value, then its time derivatives)
RESERVED = {
    "q": ("q", "qdot", "qddot", "qdddot"), "q_d": ("q_d", "qdot_d", "qddot_d", "qdddot_d"),
    "D": ("D", "Ddot"), "C": ("C",), "B": ("B",), "g": ("g", "gdot"), "u": ("u",),
    "x": ("x", "xdot"), "x_d": ("x_d", "xdot_d", "xddot_d"), "J": ("J", "Jdot"), "x_e": ("x_e",), "K_e": ("K_e",),
    "B_e": ("B_e",), "F_e": ("F_e",),
}
TASK_NAMES = {"x", "x_d", "J", "x_e", "K_e", "B_e", "F_e"}
_ENGINE_SYMBOLS = {"q": S.q, "qdot": S.qdot, "qddot": S.qddot, "qdddot": S.V("qdddot"), "q_d": S.q_d,
                   "qdot_d": S.qdot_d, "qddot_d": S.qddot_d, "qdddot_d": S.V("qdddot_d"), "D": S.D,
                   "Ddot": S.Ddot, "C": S.C, "B": S.B, "g": S.g, "gdot": S.V("gdot"), "u": S.u, "x": S.x,
                   "xdot": S.xdot, "x_d": S.x_d, "xdot_d": S.xdot_d, "xddot_d": S.xddot_d, "J": S.J,
                   "Jdot": S.Jdot, "x_e": S.x_e, "K_e": S.K_e, "B_e": S.B_e, "F_e": S.F_e}
ACCENT_ORDER = {"dot": 1, "ddot": 2, "dddot": 3}
#: engine names with a meaning of their own (definitions, derivatives, the potential P, implicit vectors):
#: a declared gain or constant vector of that name gets another engine name
_INTERNAL_NAMES = (set(S.DEFINITIONS) | {nm for chain in RESERVED.values() for nm in chain} |
                   {nm for nm, _ in S.IMPLICIT_VECTORS} | {"P", "J_d", "z", "Jdot", "gdot"}) - set(S.GAIN_NAMES)
#: properties that make a written name play a reserved role (a model in other coordinates, e.g. M(x))
ALIASES = {"inertia": "D", "coriolis": "C", "coordinates": "q", "desired": "q_d", "gravity": "g"}
#: the assumption catalogue: file phrase -> engine key (or a handler)
CATALOGUE_HELP = ("q_d constant", "constant gains", "X symmetric", "X Y = Y X", "Ddot - 2C skew",
                  "x^T (Ddot - 2C) x = 0", "g = dP/dq", "x_d constant", "environment static")


@dataclass(frozen=True)
class WrittenStep:
    """One step as written: its left side, expression (engine vocabulary) and source text."""

    lhs: str
    expr: object
    text: str
    why: str = ""
    uses: tuple = ()
    kind: str = "equal"  # given, equal, dt, zero, approx
    error: object = None
    error_text: str = ""
    shown: object = None  # the expression with the written names (for the report)


@dataclass(frozen=True)
class Claim:
    kind: str  # quadratic, conclusion
    data: dict


@dataclass
class WrittenDerivation:
    """A parsed derivation file (see the module docstring)."""

    path: str
    title: str
    source: str
    version: str
    expect: dict
    symbols: dict  # name -> (kind, set of properties)
    definitions: dict  # name -> engine expression
    relation: object  # the closed-loop relation (a vector that vanishes) or None
    relation_text: str
    assumptions: tuple  # engine keys
    assumption_text: tuple
    setpoint: bool
    structures: dict  # engine gain name -> structure
    task_gains: tuple
    steps: list
    claims: list
    resolver: object = None
    scalar: bool = False  # every symbol a scalar: a 1-DOF derivation, checked at n = 1

    @property
    def uses_task(self) -> bool:
        key = (len(self.steps), id(self.relation))
        cached = self.__dict__.get("_uses_task")
        if cached is None or cached[0] != key:
            cached = (key, S.uses_task(*(st.expr for st in self.steps), self.relation))
            self.__dict__["_uses_task"] = cached
        return cached[1]


# -- reading ----------------------------------------------------------------------------------------------------------

def _fail(where, msg):
    raise InputError(f"{where}: {msg}")


def _props(text, where):
    parts = [p.strip().lower() for p in str(text).split(",") if p.strip()]
    if not parts or parts[0] not in KINDS:
        _fail(where, f"expected 'matrix', 'vector' or 'scalar' first, got {text!r}")
    bad = [p for p in parts[1:] if p not in PROPS]
    if bad:
        _fail(where, f"unknown propert{'ies' if len(bad) > 1 else 'y'} {', '.join(bad)} (known: {', '.join(PROPS)})")
    props = set(parts[1:])
    if "positive" in props and parts[0] != "scalar":
        _fail(where, f"'positive' is a property of scalars; a {parts[0]} is 'positive definite' or "
                     "'positive semidefinite'")
    clash = props & {"symmetric", "diagonal", "scalar", "positive definite", "positive semidefinite"}
    if "skew" in props and clash:
        _fail(where, f"'skew' contradicts {', '.join(sorted(clash))}")
    return parts[0], props


class _Display:
    """Keeps the written names (for the report): every symbol as itself, accents as its name's decoration."""

    def __init__(self, symbols, n):
        self.symbols, self.n = symbols, n

    def __call__(self, name, accents):
        kind = self.symbols.get(name + "".join(a for a in accents if a not in ACCENT_ORDER), ("matrix", set()))[0]
        if name not in self.symbols and name not in RESERVED:
            raise InputError(f"unknown symbol {name!r}")
        if name in ("x", "x_d", "x_e", "F_e"):
            kind = "vector"
        elif name in RESERVED:
            kind = "vector" if name in ("q", "q_d", "g", "u") else "matrix"
        shown = name
        for a in accents:
            head, _, sub = shown.partition("_")
            shown = head + a + (f"_{sub}" if sub else "")
        rows, cols = (S.n, 1) if kind == "vector" else (S.n, S.n)
        if name in ("J",):
            rows, cols = S.m, S.n
        elif name in ("x", "x_d", "x_e", "F_e"):
            rows, cols = S.m, 1
        elif name in ("K_e", "B_e") or "task" in self.symbols.get(name, ("", set()))[1]:
            rows, cols = S.m, S.m
        return sp.MatrixSymbol(shown, rows, cols)


class _Resolver:
    """Maps a written name with accents to an engine expression (see :func:`load_derivation`)."""

    def __init__(self, symbols, where):
        self.symbols = symbols
        self.where = where
        self.definitions = {}
        self.gain_names = {}
        self._cache = {}
        self.used = set()
        self.scalar = bool(symbols) and all(k == "scalar" for k, _ in symbols.values())

    def engine_name(self, name):
        """The engine name of a declared gain or constant vector: two written names never share one, and a
        name the engine gives a meaning of its own (e, r, P, qdot, ...) is renamed (else it would be
        evaluated as that engine quantity, e.g. a constant vector e as q - q_d)."""
        eng = {"Lambda": "Lambda", "K_p": "K_p", "K_d": "K_d", "K_v": "K_v"}.get(name, _clean(name))
        if name not in RESERVED and eng in _INTERNAL_NAMES:
            eng = f"{eng}__w"
        other = self.gain_names.get(eng)
        if other is not None and other != name:
            raise InputError(f"{self.where}: symbols {other!r} and {name!r} are the same name to the checker "
                             f"({eng}): rename one")
        self.gain_names[eng] = name
        return eng

    def engine_gain(self, name):
        """The engine matrix symbol of a declared gain (m x m for a task gain)."""
        kind, props = self.symbols[name]
        eng = self.engine_name(name)
        return S.task_gain(eng) if "task" in props else S.gain(eng)

    def parse(self, text, what):
        """parse_math with placeholders for the atoms, then the atoms' values substituted (no canonicalisation
        of the long expressions that definitions produce: the cost of parsing stays that of the text)."""
        from .mathtext import parse_math

        holders = {}

        def placeholder(name, accents):
            value = self(name, accents)
            key = (name, tuple(accents))
            if key not in holders:
                holders[key] = (sp.MatrixSymbol(f"__atom{len(holders)}", *value.shape), value)
            return holders[key][0]

        expr = parse_math(text, placeholder, what=what)
        return expr.xreplace({h: v for h, v in holders.values()})

    def __call__(self, name, accents):
        key_ = (name, tuple(accents), len(self.definitions))
        if key_ not in self._cache:
            self._cache[key_] = self._resolve(name, accents)
        return self._cache[key_]

    def _resolve(self, name, accents):
        order = 0
        extra = []
        for a in accents:
            if a in ACCENT_ORDER:
                order += ACCENT_ORDER[a]
            else:
                extra.append(a)
        key = name + "".join(extra)  # \tilde{x} -> xtilde, \bar{x} -> xbar
        if key not in self.symbols and key not in RESERVED:
            raise InputError(f"unknown symbol {key!r}: declare it in [symbols]" +
                             (" (an accented name is declared as e.g. xtilde, xbar)" if extra else ""))
        self.used.add(key)
        if self.scalar and key in RESERVED and key not in self.symbols and key != "u":
            raise InputError(f"{key} is not declared: a file whose symbols are all scalars is checked as a 1-DOF "
                             f"derivation (n = 1), so every name it uses must be declared a scalar "
                             f"({key} = \"scalar\"); declare {key} with its kind")
        kind, props = self.symbols.get(key, ("matrix", set()))
        if key in self.definitions:
            expr = self.definitions[key]
            for _ in range(order):
                expr = tdiff(expr, self.symbols)
            return expr
        alias = next((ALIASES[p] for p in props if p in ALIASES), None)
        base = alias or key
        own = (alias is None and key in TASK_NAMES - {"J"} and key in self.symbols and "task" not in props)
        if own and self.scalar and "constant" in props:
            v = sp.MatrixSymbol(_clean(key), 1, 1)
            self.gain_names[v.name] = key
            return sp.ZeroMatrix(1, 1) if order else v
        if base in RESERVED and not own:  # (x_e declared without 'task' is the file's own vector)
            names = RESERVED[base]
            if order >= len(names):
                if base in ("C", "B", "x_e", "K_e", "B_e", "u", "F_e"):
                    raise InputError(f"the time derivative of {key} is not supported (it is not in the engine's "
                                     "vocabulary)")
                raise InputError(f"derivative of order {order} of {key} is not supported")
            sym = _ENGINE_SYMBOLS[names[order]]
            return sp.MatrixSymbol(sym.name, 1, 1) if self.scalar else sym
        if kind == "scalar" or kind == "matrix":
            if order and "varying" in props:
                raise InputError(f"the time derivative of the varying {key} is not supported")
            M = self.engine_gain(key)
            if self.scalar:
                M = sp.MatrixSymbol(M.name, 1, 1)
            return sp.ZeroMatrix(*M.shape) if order else M
        if (kind == "vector" or self.scalar) and "constant" in props:  # the file's own constant vector (x_e)
            v = S.V(_clean(key) if key in RESERVED else self.engine_name(key), S.m if "task" in props else None)
            if self.scalar:
                v = sp.MatrixSymbol(v.name, 1, 1)
            self.gain_names[v.name] = key
            return sp.ZeroMatrix(*v.shape) if order else v
        raise InputError(f"vector {key!r} is neither reserved (q, q_d, g, x, ...) nor defined in [definitions]")


def _key(name):
    """A [symbols] or [definitions] key: 'tilde(x)' and '\\tilde{x}' are the name 'xtilde'."""
    import re

    t = str(name).strip()
    m = re.fullmatch(r"\\?(tilde|bar|hat)[({]\s*([A-Za-z][A-Za-z0-9_]*)\s*[)}]", t)
    return f"{m.group(2)}{m.group(1)}" if m else t


def _clean(name):
    return "".join(ch if ch.isalnum() or ch == "_" else "_" for ch in name)


def tdiff(expr, symbols=None):
    """The time derivative of a matrix expression in the engine vocabulary (product rule; gains constant)."""
    if isinstance(expr, sp.MatrixSymbol):
        name = expr.name
        for chain in RESERVED.values():
            if name in chain:
                k = chain.index(name)
                if k + 1 >= len(chain):
                    props = (symbols or {}).get(name, ("", set()))[1]
                    if name == "B" or (name in ("x_e", "K_e", "B_e") and "varying" not in props):
                        return sp.ZeroMatrix(*expr.shape)  # friction, and a static environment, are constant
                    raise InputError(f"the time derivative of {name} is not supported")
                return _ENGINE_SYMBOLS[chain[k + 1]]
        if name in ("xdot",):  # xdot = J qdot: the definition, differentiated
            return S.Jdot * S.qdot + S.J * S.qddot
        if name in S.DEFINITIONS:
            return tdiff(S.DEFINITIONS[name], symbols)
        return sp.ZeroMatrix(*expr.shape)  # a constant gain
    if isinstance(expr, (sp.ZeroMatrix, sp.Identity)):
        return sp.ZeroMatrix(*expr.shape)
    if isinstance(expr, sp.MatAdd):
        terms = [d for d in (tdiff(a, symbols) for a in expr.args) if not isinstance(d, sp.ZeroMatrix)]
        if not terms:
            return sp.ZeroMatrix(*expr.shape)
        return terms[0] if len(terms) == 1 else sp.MatAdd(*terms)
    if isinstance(expr, sp.MatMul):
        coeff, mats = expr.as_coeff_mmul()
        mats = list(mats.args) if isinstance(mats, sp.MatMul) else [mats]
        terms = []
        for i in range(len(mats)):
            d = tdiff(mats[i], symbols)
            if isinstance(d, sp.ZeroMatrix):
                continue
            terms.append(coeff * sp.MatMul(*(mats[:i] + [d] + mats[i + 1:])))
        if not terms:
            return sp.ZeroMatrix(*expr.shape)
        return sp.MatAdd(*terms) if len(terms) > 1 else terms[0]
    if isinstance(expr, sp.Transpose):
        d = tdiff(expr.arg, symbols)
        return sp.ZeroMatrix(*expr.shape) if isinstance(d, sp.ZeroMatrix) else d.T
    if isinstance(expr, sp.MatPow) and expr.exp.is_Integer and expr.exp > 0:
        return tdiff(sp.MatMul(*([expr.base] * int(expr.exp))), symbols)
    if isinstance(expr, sp.BlockMatrix):
        return sp.BlockMatrix([[tdiff(b, symbols) for b in row] for row in expr.blocks.tolist()])
    raise InputError(f"cannot take the time derivative of {type(expr).__name__} ({expr})")


def _assumption(text, symbols, resolver, where):
    """One catalogue phrase -> (engine keys, setpoint?)."""
    t = " ".join(str(text).replace("\\", "").split())
    low = t.lower()
    if low in ("q_d constant", "qd constant", "constant q_d", "set point", "setpoint", "x_d constant"):
        return ("setpoint",), True
    if low in ("constant gains", "gains constant"):
        return ("const_gains",), False
    if low in ("ddot - 2c skew", "dot{d} - 2c skew", "c christoffel", "christoffel", "mdot - 2c skew"):
        return ("christoffel", "D_sym"), False
    import re

    m = re.fullmatch(r"(?:dot\{)?([A-Za-z_]+?)\}?dot\s*-\s*2\s*([A-Za-z_]+)\s+skew", t.replace("\\", ""))
    if m and "inertia" in symbols.get(m.group(1), ("", set()))[1] and \
            "coriolis" in symbols.get(m.group(2), ("", set()))[1]:
        return ("christoffel", "D_sym"), False
    if low.replace(" ", "") in ("x^t(ddot-2c)x=0", "qdot^t(ddot-2c)qdot=0"):
        return ("energy",), False
    if low in ("g = dp/dq", "gravity"):
        return ("gravity",), False
    if low in ("environment static", "static environment"):
        return ("env_static",), False
    if low.endswith(" symmetric"):
        name = t[: -len(" symmetric")].strip()
        if name == "D":
            return ("D_sym",), False
        if name in symbols:
            return (f"sym:{resolver.engine_gain(name).name}",), False
    parts = t.replace("=", " = ").split()
    if len(parts) == 5 and parts[2] == "=" and parts[0] == parts[4] and parts[1] == parts[3]:
        a, b = parts[0], parts[1]
        if a in symbols and b in symbols:
            return (f"commute:{resolver.engine_gain(a).name},{resolver.engine_gain(b).name}",), False
    _fail(where, f"unknown assumption {text!r} (the catalogue: {', '.join(CATALOGUE_HELP)})")


def parse_derivation(text, source="derivation"):
    """A :class:`WrittenDerivation` from the TOML text of a derivation file."""
    from ..parse import parse_toml
    from .mathtext import parse_math, parse_relation

    data = parse_toml(text, source=source)
    known = {"title", "source", "version", "expect", "symbols", "definitions", "dynamics", "step", "claim"}
    extra = set(data) - known
    if extra:
        _fail(source, f"unknown field(s) {', '.join(sorted(extra))} (expected {', '.join(sorted(known))})")
    if not isinstance(data.get("title"), str):
        _fail(source, "title: expected a string")
    raw = data.get("symbols") or {}
    if not isinstance(raw, dict):
        _fail(source, "[symbols]: expected a table name = \"kind, properties\"")
    symbols = {_key(k): _props(v, f"{source}: symbols.{k}") for k, v in raw.items()}
    res = _Resolver(symbols, source)

    def math(txt, where):
        if not isinstance(txt, str):
            _fail(where, "expected a string")
        try:
            return res.parse(txt, where)
        except InputError as exc:
            msg = str(exc)
            raise InputError(msg if msg.startswith(where) else f"{where}: {msg}") from None

    for name, txt in (data.get("definitions") or {}).items():
        name = _key(name)
        if name not in symbols:
            _fail(source, f"definitions.{name}: declare {name} in [symbols] first")
        res.definitions[str(name)] = math(txt, f"{source}: definitions.{name}")
    structures, task_gains = {}, []
    for name, (kind, props) in symbols.items():
        own = name in TASK_NAMES - {"J"} and "task" not in props
        is_vec = kind == "vector" or (res.scalar and name in TASK_NAMES)
        if is_vec and "constant" in props and (name not in RESERVED or own) and name not in res.definitions \
                and not props & set(ALIASES):
            structures[_clean(name) if name in RESERVED else res.engine_name(name)] = \
                "vector:m" if "task" in props else "vector:n"
            continue
        if name in RESERVED or name in res.definitions or kind == "vector" or props & set(ALIASES):
            continue
        M = res.engine_gain(name)
        st = ("scalar" if kind == "scalar" or "scalar" in props else "diagonal" if "diagonal" in props
              else "symmetric" if "symmetric" in props else "full")
        structures[M.name] = st
        if "task" in props:
            task_gains.append(M.name)
    uses, texts, setpoint = ["D_sym"] if "symmetric" in symbols.get("D", ("", set()))[1] else [], [], False
    if "christoffel" in symbols.get("C", ("", set()))[1]:
        uses += ["christoffel", "D_sym"]
    for nm in ("K_e", "B_e"):  # the environment's reserved matrices, declared symmetric
        if "symmetric" in symbols.get(nm, ("", set()))[1]:
            uses.append(f"sym:{nm}")
    dyn = data.get("dynamics") or {}
    if not isinstance(dyn, dict) or set(dyn) - {"plant", "law", "closed_loop", "assumptions"}:
        _fail(source, "[dynamics]: expected plant, law, closed_loop, assumptions")
    for a in dyn.get("assumptions") or ():
        keys, sp_ = _assumption(a, symbols, res, f"{source}: dynamics.assumptions")
        uses += [k for k in keys if k not in uses]
        texts.append(str(a))
        setpoint = setpoint or sp_
    for nm in ("q_d", "x_d"):  # a set point declared constant
        if "constant" in symbols.get(nm, ("", set()))[1] and "setpoint" not in uses:
            uses.append("setpoint")
            setpoint = True
    relation, rel_text, law_value = None, "", None
    if dyn.get("law") is not None and dyn.get("closed_loop") is not None:
        _fail(source, "[dynamics]: give a law or a closed_loop relation, not both")
    if dyn.get("law") is not None or dyn.get("closed_loop") is not None:
        plant_text = dyn.get("plant", "D \\ddot{q} + C \\dot{q} + B \\dot{q} + g = u")
        if dyn.get("law") is not None:
            lhs, rel, law = _relation(parse_relation, dyn["law"], res, f"{source}: dynamics.law")
            if not (isinstance(lhs, sp.MatrixSymbol) and lhs.name == "u") or rel != "=":
                _fail(f"{source}: dynamics.law", "expected 'u = ...'")
            pl, rel, pr = _relation(parse_relation, plant_text, res, f"{source}: dynamics.plant")
            relation, law_value = _subs_u(pl - pr, law), law
            rel_text = f"{plant_text} with {dyn['law']}"
        else:
            lhs, rel, rhs = _relation(parse_relation, dyn["closed_loop"], res, f"{source}: dynamics.closed_loop")
            if rel != "=":
                _fail(f"{source}: dynamics.closed_loop", "expected an equation")
            relation, rel_text = lhs - rhs, dyn["closed_loop"]
    steps = []
    raw_steps = data.get("step") or []
    if not isinstance(raw_steps, list) or not raw_steps:
        _fail(source, "expected at least one [[step]]")
    if len(raw_steps) > MAX_STEPS:
        _fail(source, f"more than {MAX_STEPS} steps")
    prev_lhs = None
    for k, st in enumerate(raw_steps, start=1):
        where = f"{source}: step {k}"
        if not isinstance(st, dict) or set(st) - {"lhs", "expr", "why", "uses", "kind", "error"}:
            _fail(where, "expected lhs, expr, why, uses, kind, error")
        lhs = _canon_lhs(str(st.get("lhs", "")))
        expr = math(st.get("expr"), f"{where}: expr")
        expr = _subs_u(expr, law_value)
        kind = st.get("kind")
        if kind not in (None, "approx", "equal", "dt", "zero"):
            _fail(where, f"kind: expected approx (or nothing), got {kind!r}")
        if kind is None:
            if k == 1:
                kind = "given"
            elif lhs == "0":
                kind = "zero"
            elif prev_lhs is not None and _is_derivative(lhs, prev_lhs):
                kind = "dt"
            elif lhs == prev_lhs:
                kind = "equal"
            else:
                kind = "given"  # a new left side starts a new chain
        err, err_text = None, ""
        if st.get("error") is not None and kind != "approx":
            _fail(where, "error is the error term of an approximation: give kind = \"approx\" with it")
        if kind == "approx":
            if st.get("error") is None:
                _fail(where, "an approx step needs error = '...' (the previous value minus this one, exactly)")
            err, err_text = math(st["error"], f"{where}: error"), st["error"]
        uses_ = st.get("uses") or []
        if not isinstance(uses_, list):
            _fail(where, "uses: expected a list of strings")
        try:
            shown = parse_math(st.get("expr"), _Display(symbols, None), what=where)
        except (InputError, TypeError, ValueError):
            shown = None
        steps.append(WrittenStep(lhs, expr, st.get("expr"), str(st.get("why", "")), tuple(map(str, uses_)), kind,
                                 err, err_text, shown))
        prev_lhs = lhs
    claims = []
    for k, c in enumerate(data.get("claim") or [], start=1):
        where = f"{source}: claim {k}"
        if not isinstance(c, dict) or c.get("kind") not in ("quadratic", "conclusion"):
            _fail(where, "kind: expected quadratic or conclusion")
        if c["kind"] == "quadratic":
            if set(c) - {"kind", "w", "Q", "definite", "definite_blocks", "decomposition"} or "w" not in c or "Q" not in c:
                _fail(where, "a quadratic claim has w, Q and optionally definite, definite_blocks, decomposition")
            dec = c.get("decomposition") or []
            if not isinstance(dec, list) or len(dec) > 8:
                _fail(where, "decomposition: expected a list of at most 8 terms whose sum is Q")
            db = c.get("definite_blocks")
            if db is not None and (not isinstance(db, int) or isinstance(db, bool) or db < 1):
                _fail(where, "definite_blocks: expected a positive integer (the leading blocks that are definite)")
            claims.append(Claim("quadratic", {"w": math(c["w"], f"{where}: w"), "Q": math(c["Q"], f"{where}: Q"),
                                              "definite": bool(c.get("definite", False)) or db is not None,
                                              "definite_blocks": db, "Q_text": c["Q"], "w_text": c["w"],
                                              "decomposition": [math(t, f"{where}: decomposition[{i + 1}]")
                                                                for i, t in enumerate(dec)]}))
        else:
            if set(c) - {"kind", "theorem", "converges_to"} or c.get("theorem") not in ("lyapunov", "lasalle",
                                                                                        "barbalat"):
                _fail(where, "a conclusion has theorem = lyapunov, lasalle or barbalat (and optionally converges_to)")
            pt = c.get("converges_to")
            claims.append(Claim("conclusion", {"theorem": c["theorem"], "point": None if pt is None else
                                               math(pt, f"{where}: converges_to"), "point_text": pt}))
    exp = data.get("expect") or {}
    if not isinstance(exp, dict) or set(exp) - {"verdict", "step", "claim", "why", "repair"}:
        _fail(source, "[expect]: expected verdict, step, claim, why, repair")
    if exp and exp.get("verdict") not in ("holds", "fails", "inconclusive"):
        _fail(source, "expect.verdict: expected holds, fails or inconclusive")
    return WrittenDerivation(source, data["title"], str(data.get("source", "")), str(data.get("version", "")),
                             dict(exp), symbols, res.definitions, relation, rel_text, tuple(uses), tuple(texts),
                             setpoint, structures, tuple(task_gains), steps, claims, res, res.scalar)


def _subs_u(expr, law):
    """expr with u replaced by the law (None: refuse u outside the dynamics)."""
    us = [a for a in expr.atoms(sp.MatrixSymbol) if a.name == "u"]
    if not us:
        return expr
    if law is None:
        raise InputError("u appears in a step but [dynamics] gives no law: u is only known through the law")
    return expr.xreplace({a: law for a in us})


def _relation(parse_relation, text, res, where):
    try:
        return parse_relation(text, res, what=where)
    except InputError as exc:
        msg = str(exc)
        raise InputError(msg if msg.startswith(where) else f"{where}: {msg}") from None


def _canon_lhs(text):
    """A left side with its spelling normalised: '\\dot V', '\\dot{ V }', 'dot(V)' and 'Vdot' are '\\dot{V}'
    (a respelled left side would otherwise start a new, unchecked chain)."""
    import re

    t = " ".join(text.split())
    m = re.fullmatch(r"\\?(d?dot)\s*(?:\{\s*([A-Za-z][A-Za-z0-9_]*)\s*\}|\(\s*([A-Za-z][A-Za-z0-9_]*)\s*\)|"
                     r"\s([A-Za-z][A-Za-z0-9_]*))", t)
    if m:
        return f"\\{m.group(1)}{{{m.group(2) or m.group(3) or m.group(4)}}}"
    m = re.fullmatch(r"([A-Za-z][A-Za-z0-9]*?)(d?dot)", t)
    if m and m.group(1):
        return f"\\{m.group(2)}{{{m.group(1)}}}"
    return t


def _is_derivative(lhs, prev):
    """Whether the left side ``lhs`` is d/dt of ``prev`` (\\dot{V} after V, Vdot after V, dV/dt after V)."""
    forms = {f"\\dot{{{prev}}}", f"\\dot {prev}", f"{prev}dot", f"\\dot{prev}", f"dot({prev})", f"d{prev}/dt",
             f"\\frac{{d{prev}}}{{dt}}", f"\\frac{{d}}{{dt}} {prev}"}
    return lhs.replace(" ", "") in {f.replace(" ", "") for f in forms}


def sources_folder():
    """The sources' derivations (``derivations/``): in the working directory (a checkout), else next to the
    package (an editable install); None when neither has it (a plain install without the repository)."""
    for p in (Path.cwd() / "derivations", Path(__file__).resolve().parents[2] / "derivations"):
        if (p / "FORMAT.md").exists():
            return p
    return None


def load_derivation(path) -> WrittenDerivation:
    """Read a derivation file; an unreadable or malformed file is an InputError naming it."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"{path}: cannot read: {exc.strerror if isinstance(exc, OSError) else 'not UTF-8'}") from None
    if len(text) > 200_000:
        raise InputError(f"{path}: larger than 200 kB")
    return parse_derivation(text, str(path))


# -- checking ----------------------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class CheckedStep:
    step: WrittenStep
    verdict: str | None
    detail: str
    how: str = ""  # "directly" / "with the closed loop"
    diagnosis: dict | None = None


@dataclass(frozen=True)
class CheckedDerivation:
    derivation: WrittenDerivation
    steps: tuple
    claims: tuple  # (name, verdict, detail, data)
    verdict: str
    first_failure: dict | None = None
    expectation: dict | None = None
    seconds: float = 0.0
    notes: tuple = field(default=())

    def _repr_markdown_(self):
        """Jupyter: the check report (the same document as ``lyapkit check --format markdown``)."""
        from ..report import render
        from ..report.check import check_document

        return render(check_document(self), "markdown")


def _backends(wd, uses):
    """The generic instances for this derivation: (n, m) task sizes when J appears, else n = 1..3, probes 4, 5."""
    structures = dict(wd.structures)
    if wd.scalar:  # a 1-DOF derivation: its scalars are 1 x 1
        yield generic_backend("symbolic", 1, uses, structures, wd.setpoint)
        return
    if wd.uses_task:
        task = tuple(wd.task_gains)
        for n, m in TASK_SIZES:
            yield generic_backend("symbolic", n, uses, structures, wd.setpoint, m, task)
        for n, m in TASK_PROBES:
            yield generic_backend("probe", n, uses, structures, wd.setpoint, m, task)
    else:
        for n in (1, 2, 3):
            yield generic_backend("symbolic", n, uses, structures, wd.setpoint)
        for n in (4, 5):
            yield generic_backend("probe", n, uses, structures, wd.setpoint)


def _screen(wd, uses):
    """One cheap, discriminating instance for screening candidates (repairs, assumptions): exact random
    numbers at n = 3 (matrices there do not commute), (n, m) = (4, 3) in task space, n = 1 for scalar files."""
    structures = dict(wd.structures)
    if wd.scalar:
        return generic_backend("symbolic", 1, uses, structures, wd.setpoint)
    if wd.uses_task:
        return generic_backend("probe", 4, uses, structures, wd.setpoint, 3, tuple(wd.task_gains))
    return generic_backend("probe", 3, uses, structures, wd.setpoint)


def _flat(v):
    return [x for row in v for x in row]


def _det_adj(A, be):
    """det(A) and adj(A) of a small square matrix of backend elements (cofactor expansion; n <= 5)."""
    n = len(A)
    if n == 1:
        return A[0][0], [[be.const(1)]]

    def minor(M, i, j):
        return [row[:j] + row[j + 1:] for k, row in enumerate(M) if k != i]

    def det(M):
        if len(M) == 1:
            return M[0][0]
        total = be.const(0)
        for j in range(len(M)):
            if not be.is_zero(M[0][j]):
                term = M[0][j] * det(minor(M, 0, j))
                total = total + term if j % 2 == 0 else total - term
        return total

    d = det(A)
    adj = [[None] * n for _ in range(n)]
    for i in range(n):
        for j in range(n):
            c = det(minor(A, i, j))
            adj[j][i] = c if (i + j) % 2 == 0 else be.const(0) - c
    return d, adj


def _eliminate(diffs, relation_value, be):
    """The residuals with qddot eliminated through the closed loop A qddot + r0 = 0 (times det A), or None."""
    n = be.n
    rel = _flat(relation_value)
    if len(rel) != n:
        return None
    A = [be.qddot_coeffs(r) for r in rel]
    qdd = [x[0] for x in evaluate(S.qddot, be)]
    r0 = [r - sum((A[i][j] * qdd[j] for j in range(n)), be.const(0)) for i, r in enumerate(rel)]
    d, adj = _det_adj(A, be)
    if be.is_zero(d):
        return None
    out = []
    for x in diffs:
        a = be.qddot_coeffs(x)
        rest = x - sum((a[j] * qdd[j] for j in range(n)), be.const(0))
        # x = a^T qddot + rest with qddot = -A^-1 r0:  det(A) x = det(A) rest - a^T adj(A) r0
        sub = sum((a[i] * adj[i][j] * r0[j] for i in range(n) for j in range(n)), be.const(0))
        out.append(d * rest - sub)
    return out


def _values(wd, st, prev, be):
    """(this value, the previous value as this step relates to it) as flat lists, or raises TypeError."""
    cur = _flat(evaluate(st.expr, be))
    if st.kind == "zero":
        return cur, [be.const(0)] * len(cur)
    if st.kind == "dt":
        old = _flat(evaluate(tdiff(prev.expr, wd.symbols), be))
    elif st.kind == "approx" and st.lhs == "0":  # a relation that holds up to its error: its value is the error
        old = _flat(evaluate(st.error, be))
    elif st.kind == "approx":
        old = [a - b for a, b in zip(_flat(evaluate(prev.expr, be)), _flat(evaluate(st.error, be)))]
    else:
        old = _flat(evaluate(prev.expr, be))
    return cur, old


def _has_inverse(*exprs):
    return any(e is not None and _inverse_in(e) for e in exprs)


@lru_cache(maxsize=4096)
def _inverse_in(e):
    return e.has(sp.Inverse) or any(a.exp.is_negative for a in e.atoms(sp.MatPow))


def _expand_definitions(expr):
    """expr with the engine's defined symbols (xtilde, e, r, xdot, ...) replaced by their definitions."""
    for _ in range(6):
        reps = {a: S.DEFINITIONS[a.name] for a in expr.atoms(sp.MatrixSymbol) if a.name in S.DEFINITIONS}
        if not reps:
            return expr
        expr = expr.xreplace(reps)
    return expr


def _explicit_instances(wd, exprs, seed=17):
    """Explicit instances of every matrix symbol in ``exprs`` with its declared structure: symbolic entries
    at size 1, random exact rationals (positive definite ones made so) at sizes 2 and 3."""
    rng = random.Random(seed)
    mats = sorted({a for e in exprs for a in e.atoms(sp.MatrixSymbol)}, key=lambda a: a.name)
    pd = {"D"} | {M for M in list(wd.structures) + ["K_e"] if "positive definite" in _written_props(wd, M)}
    sizes = [(1, 1, True)] + ([] if wd.scalar else [(2, 2, False), (3, 3, False)]) + \
        ([(2, 3, False), (3, 2, False)] if wd.uses_task and not wd.scalar else [])
    out = []
    for nn, mm, symbolic in sizes:
        vals = {S.n: sp.Integer(nn), S.m: sp.Integer(mm)}
        for A in mats:
            r = int(sp.sympify(A.shape[0]).subs({S.n: nn, S.m: mm}))  # safe: dimensions
            c = int(sp.sympify(A.shape[1]).subs({S.n: nn, S.m: mm}))  # safe: dimensions
            st = wd.structures.get(A.name, "symmetric" if A.name in ("D", "K_e", "B_e") else "full")
            if symbolic:
                M = sp.Matrix(r, c, lambda i, j: sp.Symbol(f"{A.name}{min(i, j) + 1}{max(i, j) + 1}"
                                                          if st != "full" else f"{A.name}{i + 1}{j + 1}",
                                                          positive=A.name in pd))
            else:
                M = sp.Matrix(r, c, lambda i, j: sp.Rational(rng.randint(-9, 9), rng.randint(1, 5)))
                if st in ("symmetric", "diagonal", "scalar") and r == c:
                    M = (M + M.T) / 2
                if st == "diagonal":
                    M = sp.diag(*M.diagonal())
                if st == "scalar":
                    M = M[0, 0] * sp.eye(r)
                if A.name in pd and r == c:
                    M = M * M.T + sp.eye(r) if st not in ("diagonal", "scalar") else M.applyfunc(abs) + sp.eye(r)
            vals[A] = M
            vals[sp.MatrixSymbol(A.name, r, c)] = M
        out.append((f"{'symbolic' if symbolic else 'random exact probe'} (n, m) = ({nn}, {mm})", vals))
    return out


def _written_props(wd, engine_name):
    return wd.symbols.get(wd.resolver.gain_names.get(engine_name, engine_name), ("", set()))[1]


def _algebraic_holds(wd, st, prev):
    """A step with inverses (steady states, forces): checked on explicit instances with sympy (no dynamics)."""
    from .algebraic import check_algebraic
    from .steps import Derivation, Step

    if st.kind not in ("equal", "approx", "zero"):
        return INCONCLUSIVE, "a time derivative of an expression with an inverse is not supported", "", None, None
    exprs = [_expand_definitions(e) for e in (prev.expr, st.expr) + ((st.error,) if st.kind == "approx" else ())]
    if st.kind == "approx" and st.lhs == "0":  # a relation up to its error: its value is the error
        first, this = Step(exprs[2], "", kind="given"), Step(exprs[1], "", kind="equal")
    else:
        first = Step(exprs[0] if st.kind != "zero" else sp.ZeroMatrix(*exprs[1].shape), "", kind="given")
        this = Step(exprs[1], "", kind="approx" if st.kind == "approx" else "equal",
                    error=exprs[2] if st.kind == "approx" else None)
    insts = _explicit_instances(wd, exprs + ([_expand_definitions(wd.relation)] if wd.relation is not None else []))
    how = "directly"
    if wd.relation is not None and any(a.name == "qddot" for e in exprs for a in e.atoms(sp.MatrixSymbol)):
        insts, how = _impose_closed_loop(wd, insts), "with the closed loop"
    d = check_algebraic(Derivation("", (first, this)), insts)
    out = d.steps[1]
    return out.verdict, out.detail, how, None, None


def _impose_closed_loop(wd, instances):
    """Each explicit instance with qddot solved from the closed loop (a linear solve in that instance)."""
    from .algebraic import explicit

    rel = _expand_definitions(wd.relation)
    out = []
    for label, vals in instances:
        qdd = next((k for k in vals if isinstance(k, sp.MatrixSymbol) and k.name == "qddot" and
                    not isinstance(k.shape[0], sp.Symbol)), None)
        if qdd is None:
            out.append((label, vals))
            continue
        unknowns = sp.Matrix(qdd.shape[0], 1, lambda i, _: sp.Symbol(f"qdd_{i + 1}"))
        trial = dict(vals)
        trial[qdd] = unknowns
        trial[S.qddot] = unknowns
        r = explicit(rel, trial)
        sol = sp.solve(list(r), list(unknowns), dict=True)
        if len(sol) != 1:
            out.append((label + " (closed loop not solvable)", vals))
            continue
        solved = unknowns.xreplace(sol[0])
        new = dict(vals)
        new[qdd] = solved
        new[S.qddot] = solved
        out.append((label, new))
    return out


def _abstract_inverses(wd, st, prev):
    """Inverses of single symbols that appear without the symbol itself (J_n^-1, never J_n) as symbols of
    their own, so the step can use the closed loop and time derivatives; None when that is not possible."""
    exprs = [e for e in (st.expr, prev.expr, st.error, wd.relation) if e is not None]

    def is_inv(a):
        return isinstance(a, sp.Inverse) or (isinstance(a, sp.MatPow) and a.exp == -1)

    invs = {a for e in exprs for a in sp.preorder_traversal(e) if is_inv(a)}
    args = {a: (a.arg if isinstance(a, sp.Inverse) else a.base) for a in invs}
    plain = {a: (b.arg if isinstance(b, sp.Transpose) else b) for a, b in args.items()}
    if not invs or not all(isinstance(X, sp.MatrixSymbol) for X in plain.values()):
        return None
    reps, structures = {}, dict(wd.structures)
    for a in invs:
        X = plain[a]
        placeholder = {b: sp.MatrixSymbol("_", *b.shape) for b in invs}
        if any(X in e.xreplace(placeholder).atoms(sp.MatrixSymbol) for e in exprs) or X.name in ("D", "C"):
            return None  # X and X^-1 together: the algebra needs X X^-1 = I
        name = f"{X.name}_inv"
        Xi = sp.MatrixSymbol(name, X.shape[1], X.shape[0])
        reps[a] = Xi.T if isinstance(args[a], sp.Transpose) else Xi
        structures[name] = "symmetric" if structures.get(X.name) in ("symmetric", "diagonal", "scalar") else "full"
        wd.resolver.gain_names[name] = f"{wd.resolver.gain_names.get(X.name, X.name)}^-1"
    w2 = replace(wd, structures=structures, relation=None if wd.relation is None else wd.relation.xreplace(reps))
    st2 = replace(st, expr=st.expr.xreplace(reps), error=None if st.error is None else st.error.xreplace(reps))
    return w2, st2, replace(prev, expr=prev.expr.xreplace(reps))


def step_holds(wd, st, prev, uses, *, first_only=False):
    """(verdict, detail, how, failing backend, residual element) of one step in every instance."""
    if _has_inverse(st.expr, prev.expr, st.error, wd.relation):
        abstract = _abstract_inverses(wd, st, prev)
        if abstract is None:
            return _algebraic_holds(wd, st, prev)
        wd, st, prev = abstract
    instances, how = [], "directly"
    backends = [_screen(wd, tuple(uses))] if first_only else list(_backends(wd, tuple(uses)))
    for be in backends:
        try:
            cur, old = _values(wd, st, prev, be)
        except TypeError as exc:
            return INCONCLUSIVE, f"cannot evaluate in {be.describe()}: {exc}", how, be, None
        if len(cur) != len(old):
            return FAILS, "the shape differs from the previous step's", how, be, None
        diffs = [a - b for a, b in zip(cur, old)]
        if any(not be.is_zero(x) for x in diffs):
            ok = False
            if wd.relation is not None:
                try:
                    elim = _eliminate(diffs, evaluate(wd.relation, be), be)
                except TypeError:
                    elim = None
                if elim is not None and all(be.is_zero(x) for x in elim):
                    ok, how = True, "with the closed loop"
            if not ok:
                bad = next(x for x in diffs if not be.is_zero(x))
                return FAILS, f"not an identity in the {be.describe()} instance", how, be, (bad, cur, old, diffs)
        instances.append(be.describe())
        if first_only:
            break
    from .steps import summarize_instances

    return HOLDS, "exact identity for " + summarize_instances(instances), how, None, None


def check_written(wd, *, repair=True, max_edits=None) -> CheckedDerivation:
    """Check every step and claim of a written derivation (see the module docstring)."""
    import time

    from .repair import diagnose

    t0 = time.perf_counter()
    out, first = [], None
    budget = MAX_REPAIR_EDITS if max_edits is None else max_edits  # edits tried over the whole file
    for k, st in enumerate(wd.steps):
        if st.kind == "given":
            out.append(CheckedStep(st, None, "start" if k == 0 else "a new left side: given"))
            continue
        prev = wd.steps[k - 1]
        verdict, detail, how, be, bad = step_holds(wd, st, prev, wd.assumptions)
        diag = None
        if verdict == FAILS and repair:
            diag = diagnose(wd, k, be, bad, max_edits=budget)
            budget -= (diag.get("repair") or {}).get("tried", 0)
            if diag.get("holds_only_if"):
                detail = f"holds only if {diag['holds_only_if']} (not stated)"
        if verdict == FAILS and first is None:
            first = {"step": k + 1, "detail": detail, "diagnosis": diag}
        out.append(CheckedStep(st, verdict, detail, how if verdict == HOLDS else "", diag))
    results = {id(c): _quadratic(wd, c, out) for c in wd.claims if c.kind == "quadratic"}
    quad_verdicts = {k: v[1] for k, v in results.items()}  # what the conclusions rest on
    results.update({id(c): _conclusion(wd, c, out, quad_verdicts) for c in wd.claims if c.kind != "quadratic"})
    claims = [results[id(c)] for c in wd.claims]
    if first is None:
        bad = next((c for c in claims if c[1] == FAILS), None)
        if bad is not None:
            first = {"claim": bad[0], "detail": bad[2]}
    verdicts = [s.verdict for s in out if s.step.kind != "given"] + [c[1] for c in claims]
    verdict = worst(verdicts) if verdicts else INCONCLUSIVE
    res = CheckedDerivation(wd, tuple(out), tuple(claims), verdict, first, seconds=time.perf_counter() - t0)
    return replace(res, expectation=_expectation(res)) if wd.expect else res


def _expectation(res):
    """Whether the outcome matches the file's [expect]: {"met": bool, "detail": str}."""
    exp = res.derivation.expect
    want = exp.get("verdict")
    got = res.verdict
    why = []
    if want != got:
        why.append(f"verdict {got}, expected {want}")
    if want == "fails" and res.first_failure:
        ff = res.first_failure
        if "step" in exp and ff.get("step") != exp["step"]:
            why.append(f"first failure at {('step ' + str(ff['step'])) if 'step' in ff else ff.get('claim')}, "
                       f"expected step {exp['step']}")
        if "claim" in exp and ff.get("claim") != exp["claim"]:
            why.append(f"first failure {ff.get('claim') or 'step ' + str(ff.get('step'))}, expected claim "
                       f"{exp['claim']}")
        if exp.get("repair"):
            rep = ((ff.get("diagnosis") or {}).get("repair") or {}).get("text", "")
            if exp["repair"] not in rep:
                why.append(f"repair {rep or 'none found'!r} does not contain {exp['repair']!r}")
    return {"met": not why, "detail": "; ".join(why) or "as expected"}


# -- claims ------------------------------------------------------------------------------------------------------------

def _last_value(wd):
    for st in reversed(wd.steps):
        if st.kind != "zero":
            return st
    return wd.steps[-1]


def _quadratic(wd, claim, checked):
    w, Q = claim.data["w"], claim.data["Q"]
    last = _last_value(wd)
    name = "quadratic"
    try:
        form = -(w.T * Q * w)
    except (TypeError, ValueError, sp.ShapeError) as exc:
        return (name, FAILS, f"-w^T Q w is not defined: {exc}", {})
    probe = WrittenStep(last.lhs, form, claim.data["Q_text"], kind="equal")
    verdict, detail, _, be, bad = step_holds(wd, probe, last, wd.assumptions)
    if verdict != HOLDS:
        return (name, verdict, f"the last step is not -w^T Q w: {detail}", {})
    sym = WrittenStep("Q", Q.T, "", kind="equal")
    sv, sd, *_ = step_holds(wd, sym, WrittenStep("Q", Q, ""), wd.assumptions)
    if sv != HOLDS:
        return (name, FAILS, f"the last step equals -w^T Q w, but Q is not symmetric ({sd}): only its symmetric part "
                "counts; write that", {})
    from .repair import definiteness

    db = claim.data.get("definite_blocks")
    dec = claim.data.get("decomposition") or []
    if dec:
        total = sp.MatAdd(*dec) if len(dec) > 1 else dec[0]
        sv, sd, *_ = step_holds(wd, WrittenStep("Q", total, "", kind="equal"), WrittenStep("Q", Q, ""), wd.assumptions)
        if sv != HOLDS:
            return (name, FAILS if sv == FAILS else sv, f"the decomposition does not sum to Q ({sd})", {})
        from .repair import sum_definiteness

        dv, dd = sum_definiteness(wd, dec, strict=claim.data["definite"])
        dd = "Q = " + " + ".join(f"T{i + 1}" for i in range(len(dec))) + " (exact identity); " + dd
    else:
        dv, dd = definiteness(wd, Q, strict=claim.data["definite"], definite_blocks=db)
    what = (f"positive definite in its first {db} block(s), positive semidefinite in the others (-Vdot is "
            f"bounded below by a positive definite form of those components)" if db else
            "positive definite" if claim.data["definite"] else "positive semidefinite")
    return (name, dv, f"the last step equals -w^T Q w (exact identity); Q is symmetric; Q {what}: {dd}", {})


def _conclusion(wd, claim, checked, quad_verdicts):
    theorem = claim.data["theorem"]
    name = "conclusion"
    steps_ok = all(s.verdict == HOLDS for s in checked if s.step.kind != "given")
    if theorem == "lasalle" and not wd.setpoint:
        return (name, FAILS, "LaSalle's invariance principle needs an autonomous closed loop: q_d(t) is not declared "
                "constant (add 'q_d constant', or conclude with Barbalat's lemma)", {})
    point = claim.data["point"]
    if point is not None and theorem == "lyapunov" and point != S.q_d:
        return (name, FAILS, f"the direct method on the error state (e, edot) gives q -> q_d, not "
                f"{claim.data['point_text']}", {})
    if point is not None and theorem == "lasalle" and wd.relation is not None:
        verdict, detail = _rest_point(wd, point, claim.data["point_text"])
        if verdict != HOLDS:
            return (name, verdict, detail, {})
    if theorem == "barbalat":
        return (name, INCONCLUSIVE, "Barbalat's lemma: Vdot -> 0 follows from V bounded below, Vdot <= 0 and Vddot "
                "bounded; the boundedness of Vddot is not machine-checked", {})
    if not steps_ok:
        return (name, INCONCLUSIVE, "rests on a step that does not hold", {})
    last = _last_value(wd)
    upto = wd.steps[:next(i for i, s in enumerate(wd.steps) if s is last) + 1]
    broken = next((i for i, s in enumerate(upto) if i > 0 and s.kind == "given"), None)
    if broken is not None:
        return (name, INCONCLUSIVE, f"step {broken + 1} (lhs {upto[broken].lhs!r}) starts a new chain: it is neither "
                f"the previous left side nor its time derivative, so the last value is not connected to the "
                f"candidate V of step 1", {})
    approx = next((i for i, s in enumerate(upto) if s.kind == "approx"), None)
    if approx is not None:
        return (name, INCONCLUSIVE, f"step {approx + 1} is an approximation: the claims are about the value without "
                "its error term, so the theorem does not follow from them", {})
    from .repair import bounded_below

    try:
        vb, vd = bounded_below(wd, wd.steps[0].expr)
    except (InputError, TypeError, ValueError) as exc:
        vb, vd = None, str(exc)
    if not vb:
        return (name, INCONCLUSIVE, f"the candidate V (step 1) is not shown to be positive semidefinite ({vd}): "
                f"{theorem} needs V bounded below", {})
    quad = [c for c in wd.claims if c.kind == "quadratic"]
    if theorem == "lasalle" and not quad:
        return (name, FAILS, "LaSalle's invariance principle needs Vdot <= 0: no quadratic claim", {})
    if point is not None and theorem == "lasalle" and wd.relation is None:
        return (name, INCONCLUSIVE, f"the rest point {claim.data['point_text']} is not checked: [dynamics] gives no "
                "closed loop", {})
    decided = {id(c): quad_verdicts[id(c)] for c in quad}
    if theorem == "lyapunov":
        definite = [c for c in quad if c.data["definite"]]
        if not definite:
            return (name, FAILS, "the direct method needs -Vdot positive definite: no definite quadratic claim", {})
        v = worst([decided[id(c)] for c in definite])
        if v != HOLDS:
            return (name, v, "the direct method rests on -Vdot positive definite, which is not established", {})
        if not any(_covers_state(wd, c) for c in definite):
            return (name, FAILS, "the definite part of -Vdot is not a form in the error state (e, edot) = (q - q_d, "
                    "qdot - qdot_d): the direct method does not follow from it", {})
    elif quad and worst(decided.values()) != HOLDS:
        return (name, worst(decided.values()), "rests on a quadratic claim that is not established", {})
    where = ""
    if point is not None:
        where = (f"; the closed loop at rest vanishes at {claim.data['point_text']}" if theorem == "lasalle" else
                 "; (e, edot) -> 0, so q -> q_d")
    return (name, HOLDS, f"{theorem}: its premises are the steps and claims above{where}", {})


def _covers_state(wd, claim):
    """Whether the definite blocks of a quadratic claim's w are the error state q - q_d and its derivative."""
    w = claim.data["w"]
    blocks = [row[0] for row in w.blocks.tolist()] if isinstance(w, sp.BlockMatrix) else [w]
    k = claim.data.get("definite_blocks") or len(blocks)
    want = [S.q - S.q_d, S.qdot - S.qdot_d]
    found = []
    for b in blocks[:k]:
        for tgt in want:
            z = WrittenStep("0", b - tgt, "", kind="zero")
            try:
                if b.shape == tgt.shape and step_holds(wd, z, z, wd.assumptions, first_only=True)[0] == HOLDS:
                    found.append(tgt)
            except (InputError, TypeError, ValueError):
                pass
    return all(any(t == f for f in found) for t in want)


def _rest_point(wd, point, text):
    """Whether the closed loop at rest (qdot = qddot = 0, constant set point) vanishes at the claimed point.

    The rest relation with the coordinates (x, or q) replaced by the point is checked on explicit instances
    (the point may have inverses, e.g. (K_p + K_e)^-1 (K_p x_d + K_e x_e)).
    """
    from .algebraic import check_algebraic
    from .steps import Derivation, Step

    if not wd.setpoint:
        return INCONCLUSIVE, "the rest point of a time-varying loop is not defined"
    rel = _expand_definitions(wd.relation)
    zero = {v: sp.ZeroMatrix(*v.shape) for v in (S.qdot, S.qddot, S.qdot_d, S.qddot_d, S.xdot_d, S.xddot_d)}
    rest = rel.xreplace(zero)
    var = next((v for v in (S.x, S.q) if point.shape == v.shape and v in rest.atoms(sp.MatrixSymbol)), None)
    if var is None:
        return INCONCLUSIVE, f"the closed loop at rest does not involve the point's coordinates ({text})"
    at = rest.xreplace({var: point})
    d = check_algebraic(Derivation("", (Step(sp.ZeroMatrix(*at.shape), "", kind="given"), Step(at, ""))),
                        _explicit_instances(wd, [at]))
    v = d.steps[1]
    if v.verdict == FAILS:
        return FAILS, (f"{text} is not a rest point: the closed loop at rest (qdot = 0) does not vanish there "
                       f"({v.detail}); the state converges elsewhere (for a spring contact, to "
                       "x̄ = (K_p + K_e)^-1 (K_p x_d + K_e x_e))")
    if v.verdict != HOLDS:
        return v.verdict, f"the rest point is not decided: {v.detail}"
    return HOLDS, f"{text} is a rest point of the closed loop ({v.detail})"
