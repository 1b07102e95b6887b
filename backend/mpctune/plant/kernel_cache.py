"""Keeps numba's on-disk kernel cache of this package consistent with its sources.

Numba's ``cache=True`` invalidates a cached kernel only when the file that defines it
changes, not when a kernel it calls (in another file) or a global it reads (the parameter
layout) does.  :func:`refresh_kernel_cache` runs when the package is imported: it hashes
the package's Python sources and, when the hash differs from the one recorded with the
cache, deletes the cached kernels so they are recompiled from the current code.
"""

from __future__ import annotations

import contextlib
import hashlib
from pathlib import Path

_PACKAGE_DIR = Path(__file__).resolve().parent
_STAMP_NAME = "kernel-sources.sha256"


def sources_digest(package_dir: Path = _PACKAGE_DIR) -> str:
    """SHA-256 hex digest of the package's ``*.py`` files (names and contents)."""
    digest = hashlib.sha256()
    for path in sorted(package_dir.glob("*.py")):
        digest.update(path.name.encode())
        digest.update(path.read_bytes())
    return digest.hexdigest()


def refresh_kernel_cache(package_dir: Path = _PACKAGE_DIR) -> bool:
    """Delete stale numba cache files of the package; True if it deleted (or found none).

    Never raises for file-system problems: an unwritable cache directory (an installed
    package) holds no stale kernels of edited sources.
    """
    cache_dir = package_dir / "__pycache__"
    stamp = cache_dir / _STAMP_NAME
    digest = sources_digest(package_dir)
    with contextlib.suppress(OSError):
        if stamp.read_text(encoding="ascii").strip() == digest:
            return False
    for cached in [*cache_dir.glob("*.nbi"), *cache_dir.glob("*.nbc")]:
        with contextlib.suppress(OSError):
            cached.unlink()
    with contextlib.suppress(OSError):
        cache_dir.mkdir(exist_ok=True)
        stamp.write_text(digest, encoding="ascii")
    return True
