"""The package's one numba-cache policy: a kernel's cache is keyed on every source it uses.

numba's ``cache=True`` stamps a cached kernel with the source of the one file that defines
it.  A kernel also freezes into its machine code the njit functions it calls and the
module constants it reads (parameter indices, bounds), often from other files: edit one of
those (a plant formula in ``plant/submodels.py``) and every caller in another file keeps
returning the old values from its cache, until the cache is wiped by hand.

This module registers one more cache locator with numba, first in numba's list, for the
files of the registered packages (``mpctune`` itself; :func:`key_caches_on_sources` adds
others).  It keeps numba's choice of directory — ``NUMBA_CACHE_DIR`` when that is set, else
``__pycache__`` beside the source, else the user-wide cache — by delegating to numba's own
locators, and replaces numba's source stamp with :func:`sources_digest`: a digest of the
defining file and of every module of the package it imports, transitively, read from the
import statements.  numba then treats a cache whose stamp differs as stale, recompiles and
overwrites it; this module itself deletes and writes nothing, and unlike numba's own
locators it leaves the cache directory to be created when the first kernel is saved, so
importing the package creates nothing.

It must be imported before any of the package's kernels is decorated: each package that
defines kernels (``plant``, ``mpc``, ``sim``, ``features``) imports it first thing.  Setting
``NUMBA_CACHE_LOCATOR_CLASSES`` replaces numba's list and with it this policy.
"""

from __future__ import annotations

import ast
import hashlib
import os
from collections.abc import Callable, Iterator
from functools import cache
from pathlib import Path
from typing import Any

from numba.core import caching, config

__all__ = [
    "SourceKeyedLocator",
    "dependency_files",
    "key_caches_on_sources",
    "sources_digest",
]

_STAMP_TAG = "mpctune-sources-v1"
#: Package name → its directory; files under these are cached by this policy.
_PACKAGES: dict[str, Path] = {}
_Locator: Any = caching._CacheLocator  # numba's locator base (not public API)
_Impl: Any = caching.CacheImpl


def _module_file(name: str, package: str, root: Path) -> Path | None:
    """The source file of module ``name`` if it belongs to ``package`` (rooted at ``root``)."""
    if name != package and not name.startswith(package + "."):
        return None
    parts = name.split(".")[1:]
    module = root.joinpath(*parts)
    for candidate in (module.with_suffix(".py"), module / "__init__.py"):
        if candidate.is_file():
            return candidate
    return None


def _module_name(path: Path, package: str, root: Path) -> str:
    parts = path.relative_to(root).with_suffix("").parts
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join((package, *parts))


def _top_level_imports(tree: ast.Module) -> Iterator[ast.Import | ast.ImportFrom]:
    """Import statements that run at import time (not those inside functions or classes)."""
    pending: list[ast.AST] = list(tree.body)
    while pending:
        node = pending.pop()
        if isinstance(node, ast.Import | ast.ImportFrom):
            yield node
        elif isinstance(node, ast.If | ast.Try | ast.With):
            for field in ("body", "orelse", "finalbody", "handlers"):
                pending.extend(getattr(node, field, []))
        elif isinstance(node, ast.ExceptHandler):
            pending.extend(node.body)


def _imported_modules(node: ast.Import | ast.ImportFrom, importer: str, is_pkg: bool) -> list[str]:
    if isinstance(node, ast.Import):
        return [alias.name for alias in node.names]
    base = node.module or ""
    if node.level:
        anchor = importer.split(".")
        anchor = anchor if is_pkg else anchor[:-1]
        anchor = anchor[: len(anchor) - (node.level - 1)]
        base = ".".join([*anchor, base]) if base else ".".join(anchor)
    # ``from pkg import name`` may name a submodule as well as an attribute.
    return [base, *(f"{base}.{alias.name}" for alias in node.names)]


@cache
def _direct_dependencies(path: Path, package: str, root: Path) -> tuple[Path, ...]:
    name = _module_name(path, package, root)
    tree = ast.parse(path.read_bytes(), filename=str(path))
    found: set[Path] = set()
    for node in _top_level_imports(tree):
        for module in _imported_modules(node, name, path.name == "__init__.py"):
            dep = _module_file(module, package, root)
            if dep is not None:
                found.add(dep)
    return tuple(sorted(found))


def dependency_files(path: Path, package: str, root: Path) -> list[Path]:
    """``path`` and every module of ``package`` it imports at import time, transitively.

    Parameters
    ----------
    path : Path
        A source file under ``root``.
    package : str
        The package's import name (``"mpctune"``).
    root : Path
        The package's directory.

    Returns
    -------
    list of Path
        Sorted, resolved, ``path`` included.
    """
    root = root.resolve()
    seen: set[Path] = set()
    pending = [path.resolve()]
    while pending:
        current = pending.pop()
        if current in seen:
            continue
        seen.add(current)
        pending.extend(_direct_dependencies(current, package, root))
    return sorted(seen)


@cache
def sources_digest(path: Path, package: str, root: Path) -> str:
    """SHA-256 hex digest of :func:`dependency_files` (their paths under ``root`` and bytes):
    what a cached kernel defined in ``path`` is valid for."""
    digest = hashlib.sha256()
    for dep in dependency_files(path, package, root):
        digest.update(dep.relative_to(root.resolve()).as_posix().encode())
        digest.update(b"\0")
        digest.update(dep.read_bytes())
        digest.update(b"\0")
    return digest.hexdigest()


def _package_of(path: Path) -> tuple[str, Path] | None:
    for package, root in _PACKAGES.items():
        if path.is_relative_to(root):
            return package, root
    return None


class SourceKeyedLocator(_Locator):  # type: ignore[misc]
    """numba's own locator for a kernel's file, with the stamp of :func:`sources_digest`.

    numba calls :meth:`from_function` for every ``cache=True`` kernel as it is decorated;
    this locator answers only for files of the registered packages.
    """

    def __init__(self, base: Any, py_file: str, package: str, root: Path) -> None:
        self._base = base
        self._py_file = py_file  # numba's warnings read it
        self._stamp = (_STAMP_TAG, sources_digest(Path(py_file).resolve(), package, root))

    def ensure_cache_path(self) -> None:
        self._base.ensure_cache_path()

    def get_cache_path(self) -> str:
        path: str = self._base.get_cache_path()
        return path

    def get_source_stamp(self) -> tuple[str, str]:
        return self._stamp

    def get_disambiguator(self) -> str:
        disambiguator: str = self._base.get_disambiguator()
        return disambiguator

    @classmethod
    def from_function(cls, py_func: Callable[..., Any], py_file: str) -> SourceKeyedLocator | None:
        found = _package_of(Path(py_file).resolve())
        if found is None or not Path(py_file).is_file():
            return None
        # numba's choice for a source file, in numba's order, but without numba's probe
        # (which creates the directory at decoration, i.e. on import): numba creates it
        # before it first saves a kernel.
        bases: list[Any] = [caching.InTreeCacheLocator, caching.UserWideCacheLocator]
        if getattr(config, "CACHE_DIR", ""):  # NUMBA_CACHE_DIR, as numba read it
            bases.insert(0, caching.UserProvidedCacheLocator)
        for base_class in bases:
            base = base_class(py_func, py_file)
            if _can_create(Path(base.get_cache_path())):
                return cls(base, py_file, *found)
        return None


def _can_create(directory: Path) -> bool:
    """Whether ``directory`` exists writable or could be created (nearest existing parent)."""
    existing = directory
    while not existing.exists():
        if existing.parent == existing:
            return False
        existing = existing.parent
    return existing.is_dir() and os.access(existing, os.W_OK | os.X_OK)


def key_caches_on_sources(package: str, root: Path) -> None:
    """Apply this policy to the kernels of ``package`` (directory ``root``) decorated from
    now on; idempotent.  ``mpctune`` is registered when this module is imported."""
    _PACKAGES[package] = root.resolve()
    if SourceKeyedLocator not in _Impl._locator_classes:
        _Impl._locator_classes.insert(0, SourceKeyedLocator)


key_caches_on_sources("mpctune", Path(__file__).parent)
