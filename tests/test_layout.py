"""Package layout: imports flow one way, and no private name crosses a module.

Every import in every module of lyapkit is read with ``ast`` (module level and
inside functions, where the lazy imports are), and mapped to its *unit*: a
subpackage (``models``, ``control``, ...) or a top-level module (``exact``,
``dynamics``, ...). The unit graph must have no cycle, and must follow the
layers below (models -> dynamics -> control -> lyapunov -> certify ->
simulate -> report -> cli, with the small kernels underneath).
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent / "lyapkit"

#: bottom to top; a unit may import only units listed before it
LAYERS = ("errors", "exact", "verdict", "progress", "parse", "diskcache", "algebra", "models", "dynamics", "kinematics", "parallel", "lagrange",
          "properties", "derivation", "control", "lyapunov", "certify", "simulate", "report", "cli", "lyapkit")

#: (importer unit, imported unit) -> why the edge is still there. Remove an entry when its reason goes.
EXCEPTIONS = {
    # derivation/steps.py (describe_assumption) and derivation/backends/symbolic.py (_user_point) print gain
    # names with control.gains.gain_symbol_name ("K_d" -> "Kd"). That mapping belongs in derivation/symbols.py,
    # next to the gain symbols; control/gains.py, which defines it, is being restructured (controller plug-in
    # interface, issue 10) and was not to be edited. Move the function to derivation/symbols.py, import it in
    # control/gains.py, and delete this entry.
    ("derivation", "control"): "gain_symbol_name lives in control/gains.py",
    # Results display themselves (Jupyter _repr_markdown_, and LyapunovAnalysis.to_dict, the derive JSON):
    # lazy imports inside those methods of the document builders in report/derive.py and report/verify.py.
    # Nothing else in lyapunov or certify uses the report layer. Moving the builders below (a display
    # registry that report fills) would remove these two entries.
    ("lyapunov", "report"): "LyapunovAnalysis._repr_markdown_ / to_dict use report.derive (lazy)",
    ("certify", "report"): "VerifyResult._repr_markdown_ uses report.verify (lazy)",
    ("derivation", "report"): "CheckedDerivation._repr_markdown_ uses report.check (lazy)",
    ("simulate", "report"): "Trajectory._repr_markdown_ uses report.simulate (lazy)",
    # Manipulator.evaluate at float states (issue 15) builds its numeric function from the simulator's SX
    # values of the model (simulate.system.model_values, on simulate.translate.PolySX) and compiles it with
    # simulate.compile, lazily inside NumericDynamics. Moving those and the C-compile cache to a kernel
    # module below models would remove this entry.
    ("models", "simulate"): "NumericDynamics uses simulate.system.model_values and simulate.compile (lazy)",
}


def _module_name(path: Path) -> str:
    parts = list(path.with_suffix("").relative_to(ROOT.parent).parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _unit(module: str) -> str:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else "lyapkit"


def _is_module(dotted: str) -> bool:
    p = ROOT.parent.joinpath(*dotted.split("."))
    return p.with_suffix(".py").exists() or (p / "__init__.py").exists()


def _imports(path: Path):
    """(imported module, line, names) for every lyapkit import in a file, lazy ones included."""
    name = _module_name(path)
    package = name if path.name == "__init__.py" else name.rsplit(".", 1)[0]
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            for a in node.names:
                if a.name.split(".")[0] == "lyapkit":
                    yield a.name, node.lineno, ()
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - (node.level - 1)]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            if mod.split(".")[0] != "lyapkit":
                continue
            names = tuple(a.name for a in node.names)
            # "from .. import x": x may be a submodule (then it is the import) or a name of the package
            subs = [f"{mod}.{x}" for x in names if _is_module(f"{mod}.{x}")]
            yield from ((s, node.lineno, ()) for s in subs)
            rest = tuple(x for x in names if not _is_module(f"{mod}.{x}"))
            if rest:
                yield mod, node.lineno, rest


def _edges():
    edges = {}
    for path in sorted(ROOT.rglob("*.py")):
        src = _module_name(path)
        for target, line, names in _imports(path):
            if target == "lyapkit" and set(names) <= {"__version__"}:
                continue  # the version string of the facade, which is initialised before any submodule
            a, b = _unit(src), _unit(target)
            if a != b:
                edges.setdefault((a, b), []).append(f"{src}:{line}")
    return edges


def _cycles(edges):
    """The strongly connected components with more than one unit (Tarjan)."""
    graph = {}
    for a, b in edges:
        graph.setdefault(a, set()).add(b)
        graph.setdefault(b, set())
    index, low, stack, on, out, counter = {}, {}, [], set(), [], [0]

    def visit(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in sorted(graph[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = set()
            while True:
                w = stack.pop()
                on.discard(w)
                comp.add(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def test_every_unit_has_a_layer():
    units = {_unit(_module_name(p)) for p in ROOT.rglob("*.py")}
    assert units <= set(LAYERS), f"add {sorted(units - set(LAYERS))} to LAYERS"


def test_package_import_graph_has_no_cycles():
    edges = {e: w for e, w in _edges().items() if e not in EXCEPTIONS}
    assert _cycles(edges) == [], {e: w for e, w in edges.items()
                                  if any(e[0] in c and e[1] in c for c in _cycles(edges))}


def test_imports_flow_down_the_layers():
    rank = {u: k for k, u in enumerate(LAYERS)}
    upward = {f"{a} -> {b}": w for (a, b), w in _edges().items() if rank[a] < rank[b] and (a, b) not in EXCEPTIONS}
    assert upward == {}, "a lower layer imports a higher one"


def test_exceptions_are_still_needed():
    """An exception whose edge has gone must be deleted, so that it cannot hide a new one."""
    edges = _edges()
    assert [e for e in EXCEPTIONS if e not in edges] == []


def test_cycle_finder_finds_a_cycle():
    assert _cycles({("a", "b"): [], ("b", "c"): [], ("c", "a"): [], ("c", "d"): []}) == [["a", "b", "c"]]


def _private_imports():
    for path in sorted(ROOT.rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.ImportFrom) and (node.level or (node.module or "").startswith("lyapkit")):
                for a in node.names:
                    if a.name.startswith("_") and not a.name.startswith("__"):
                        yield f"{_module_name(path)}:{node.lineno} imports {a.name}"


def test_no_private_name_is_imported_across_modules():
    assert list(_private_imports()) == []


@pytest.mark.parametrize("name", ["ldl", "ldl_psd", "is_psd_exact", "LDLResult", "PSDResult"])
def test_exact_kernel_is_public_under_certify(name):
    import lyapkit.certify
    import lyapkit.exact

    assert getattr(lyapkit.certify, name) is getattr(lyapkit.exact, name)
