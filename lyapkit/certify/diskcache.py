"""lyapkit's on-disk cache: where it is, how an entry is keyed, read and written.

Nothing read from it is trusted: every user re-verifies an entry (a partition box by box, a certificate claim
by claim) before using it, and recomputes what does not re-verify. Writes are atomic (a temporary file renamed
into place); a cache that cannot be written is only a slower next run.
"""

from __future__ import annotations

import hashlib
import json
import os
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


def read_entry(path):
    """The JSON object stored at ``path``, or None (missing, unreadable or not an object)."""
    try:
        data = json.loads(Path(path).read_text())
    except (OSError, ValueError):
        return None
    return data if isinstance(data, dict) else None


def write_entry(path, data):
    """Write a JSON entry atomically; silently nothing where the cache cannot be written."""
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(f".{os.getpid()}.tmp")
        tmp.write_text(json.dumps(data))
        tmp.replace(path)
    except OSError:
        pass
