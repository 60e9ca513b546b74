"""C code generation for CasADi functions, compiled with the system compiler and cached on disk.

:func:`compiled` generates C for a function (and, on request, its Jacobian,
which CVODES needs), hashes the code together with the compiler command and
the CasADi version, and loads ``<cache>/casadi/<name>-<hash>.so`` if it is
there; otherwise it compiles into a temporary file and renames it into place
(so a half-written library is never loaded). The cache directory is
``$LYAPKIT_CACHE_DIR`` (default ``~/.cache/lyapkit``), shared with the bound
cache. Without a compiler, with ``LYAPKIT_NO_COMPILE=1`` or when compiling
fails, the interpreted CasADi function is returned with a note saying so.
"""

from __future__ import annotations

import hashlib
import os
import shlex
import shutil
import subprocess
import tempfile

__all__ = ["FLAGS", "compile_source", "compiled", "find_compiler"]

FLAGS = ("-O3", "-fPIC", "-shared")
COMPILE_TIMEOUT = 600  # seconds; a very large robot's closed loop is a big C file


def find_compiler():
    """The C compiler command as a list: $CC (may carry flags), else cc, else gcc; None when there is none."""
    cc = os.environ.get("CC", "").strip()
    if cc:
        try:
            parts = shlex.split(cc)
        except ValueError:
            return None
        exe = shutil.which(parts[0]) if parts else None
        return [exe, *parts[1:]] if exe else None
    exe = shutil.which("cc") or shutil.which("gcc")
    return [exe] if exe else None


def _compiler_id(cc):
    """The first line of ``cc --version`` (part of the cache key), cached per command."""
    key = tuple(cc)
    if key not in _IDS:
        try:
            out = subprocess.run([*cc, "--version"], capture_output=True, text=True, timeout=30, check=False)
            _IDS[key] = (out.stdout.strip().splitlines() or [""])[0]
        except (OSError, subprocess.SubprocessError):
            _IDS[key] = ""
    return _IDS[key]


_IDS = {}


def _cache_dir():
    from ..certify.verify import _cache_dir as base

    return base() / "casadi"


def compile_source(name, code, flags, libs=("-lm",), key_extra=""):
    """Compile C source into a cached shared library: (path, note) or (None, reason)."""
    import casadi as ca

    cc = find_compiler()
    if cc is None:
        return None, "no C compiler found (or $CC is not a command): set CC"
    key = hashlib.sha256("\n".join([ca.__version__, *cc, _compiler_id(cc), *flags, *libs, key_extra, code])
                         .encode()).hexdigest()[:24]
    cache = _cache_dir()
    path = cache / f"{name}-{key}.so"
    if path.exists():
        return path, f"cached {path.name}"
    try:
        cache.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryDirectory(dir=cache) as tmp:
            src = os.path.join(tmp, f"{name}.c")
            with open(src, "w") as fh:
                fh.write(code)
            out = os.path.join(tmp, f"{name}.so")
            res = subprocess.run([*cc, *flags, "-o", out, src, *libs], capture_output=True, text=True,
                                 timeout=COMPILE_TIMEOUT, check=False)
            if res.returncode != 0:
                first = (res.stderr.strip().splitlines() or ["unknown error"])[0]
                return None, f"the C compiler failed: {first[:200]}"
            os.replace(out, path)
    except (OSError, subprocess.SubprocessError) as exc:
        return None, f"could not compile: {exc}"
    return path, f"{path.name}, {os.path.basename(cc[0])} {' '.join(flags)}"


def compiled(fn, *, jacobian=False, openmp=False, enabled=True, fd=False):
    """A compiled equivalent of the CasADi function ``fn`` (cached), or ``fn`` itself.

    Returns
    -------
    (function, compiled, note)
        ``compiled`` is True for generated C; ``note`` says which was used and why.
    """
    import casadi as ca

    if not enabled or os.environ.get("LYAPKIT_NO_COMPILE"):
        return fn, False, "interpreted CasADi function (compilation switched off)"
    name = fn.name()
    cg = ca.CodeGenerator(f"{name}.c", {"with_header": False})
    cg.add(fn)
    if jacobian:
        cg.add(fn.jacobian())
    flags = (*FLAGS, "-fopenmp") if openmp else FLAGS
    path, note = compile_source(name, cg.dump(), flags)
    if path is None:
        return fn, False, f"interpreted CasADi function ({note})"
    try:
        opts = {"enable_fd": True, "fd_method": "central"} if fd else {}
        return ca.external(name, str(path), opts), True, f"compiled C ({note})"
    except RuntimeError as exc:
        path.unlink(missing_ok=True)
        return fn, False, f"interpreted CasADi function (loading {path.name} failed: {str(exc)[:120]})"
