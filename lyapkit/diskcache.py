"""lyapkit's on-disk cache: where it is, how an entry is keyed, read and written.

Nothing read from it is trusted: every user re-verifies an entry (a partition box by box, a certificate claim
by claim) before using it, and recomputes what does not re-verify. Writes are atomic (a temporary file renamed
into place); a cache that cannot be written is only a slower next run.
"""

from __future__ import annotations

import hashlib
import json
import os
import stat
from pathlib import Path

__all__ = ["cache_dir", "entry_key", "read_entry", "write_entry"]


def cache_dir() -> Path:
    """``$LYAPKIT_CACHE_DIR``, else ``$XDG_CACHE_HOME/lyapkit`` or ``~/.cache/lyapkit``."""
    base = os.environ.get("LYAPKIT_CACHE_DIR") or os.path.join(
        os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache"), "lyapkit")
    return Path(base)


def entry_key(*parts) -> str:
    """A 32-hex-digit key: the hash of the parts' text (the canonical model, the method and its settings, the
    lyapkit version), one per line."""
    return hashlib.sha256("\n".join(str(p) for p in parts).encode()).hexdigest()[:32]


#: the largest entry read (bytes): a D(q) partition of the most boxes a search may leave (400,000) takes under
#: 8 MB; anything larger is not an entry lyapkit wrote
MAX_ENTRY_BYTES = 64 * 2 ** 20


def read_entry(path):
    """The JSON object stored at ``path``, or None: missing, not a regular file (a FIFO, a device, a directory:
    opened without blocking and not read), larger than :data:`MAX_ENTRY_BYTES`, unreadable, nested too deeply
    for the parser, or not an object."""
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK)
    except OSError:
        return None
    try:
        with os.fdopen(fd, "rb") as f:
            st = os.fstat(f.fileno())
            if not stat.S_ISREG(st.st_mode) or st.st_size > MAX_ENTRY_BYTES:
                return None
            raw = f.read(MAX_ENTRY_BYTES + 1)
        if len(raw) > MAX_ENTRY_BYTES:
            return None
        data = json.loads(raw.decode("utf-8"))
    except (OSError, ValueError, RecursionError):
        return None
    return data if isinstance(data, dict) else None


def write_entry(path, data):
    """Write a JSON entry atomically; silently nothing where the cache cannot be written."""
    path = Path(path)
    tmp = path.with_suffix(f".{os.getpid()}.tmp")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp.write_text(json.dumps(data))
        tmp.replace(path)
    except OSError:
        try:
            tmp.unlink()
        except OSError:
            pass
