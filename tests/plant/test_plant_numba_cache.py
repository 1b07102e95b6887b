"""The numba-cache policy (:mod:`mpctune._numba_cache`): caches follow every source a kernel
uses, under ``NUMBA_CACHE_DIR`` as well as in the source tree."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

import mpctune
from mpctune._numba_cache import dependency_files, sources_digest

_ROOT = Path(mpctune.__file__).resolve().parent

_INNER = (
    "from numba import njit\n\nOFFSET = {offset}\n\n\n"
    "@njit(cache=True)\ndef inner(x):\n    return x + OFFSET\n"
)
_OUTER = (
    "from numba import njit\n\nfrom kpkg.inner import inner\n\n\n"
    "@njit(cache=True)\ndef outer(x):\n    return 2.0 * inner(x)\n"
)
_RUN = """
import json, sys
from pathlib import Path
sys.path.insert(0, {root!r})
import mpctune._numba_cache as policy
if {keyed!r}:
    policy.key_caches_on_sources("kpkg", Path({root!r}) / "kpkg")
from kpkg.outer import outer
value = outer(1.0)
print(json.dumps({{"value": value, "hits": sum(outer.stats.cache_hits.values()),
                   "cache_path": outer.stats.cache_path}}))
"""


def _outer_value(root: Path, cache_dir: Path, *, keyed: bool) -> dict[str, object]:
    env = {**os.environ, "NUMBA_CACHE_DIR": str(cache_dir), "PYTHONDONTWRITEBYTECODE": "1"}
    done = subprocess.run(
        [sys.executable, "-c", _RUN.format(root=str(root), keyed=keyed)],
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
    )
    assert done.returncode == 0, done.stderr[-3000:]
    result: dict[str, object] = json.loads(done.stdout.strip().splitlines()[-1])
    return result


def _package(tmp_path: Path) -> Path:
    root = tmp_path / "src"
    (root / "kpkg").mkdir(parents=True)
    (root / "kpkg" / "__init__.py").write_text("")
    (root / "kpkg" / "inner.py").write_text(_INNER.format(offset="1.0"))
    (root / "kpkg" / "outer.py").write_text(_OUTER)
    return root


@pytest.mark.parametrize("keyed", [True, False], ids=["policy", "numba-alone"])
def test_changed_callee_source_invalidates_the_callers_cache(tmp_path: Path, keyed: bool) -> None:
    """Under NUMBA_CACHE_DIR, a kernel calling another file's kernel sees that file's edit.

    numba alone (the control) keys ``outer``'s cache on ``outer.py`` only and returns the
    stale value: the bug the policy fixes, and proof that this test can fail.
    """
    root, cache_dir = _package(tmp_path), tmp_path / "numba-cache"
    first = _outer_value(root, cache_dir, keyed=keyed)
    assert first["value"] == 4.0 and first["hits"] == 0
    assert str(first["cache_path"]).startswith(str(cache_dir))
    again = _outer_value(root, cache_dir, keyed=keyed)
    assert again["value"] == 4.0 and again["hits"] == 1  # unchanged sources: cache used

    (root / "kpkg" / "inner.py").write_text(_INNER.format(offset="10.0"))
    changed = _outer_value(root, cache_dir, keyed=keyed)
    if keyed:
        assert changed["value"] == 22.0 and changed["hits"] == 0
    else:
        assert changed["value"] == 4.0  # numba's own stamp: stale


def test_every_package_kernel_is_keyed_and_cached_under_numba_cache_dir(tmp_path: Path) -> None:
    script = textwrap.dedent(
        """
        import json, sys
        import numba
        import mpctune.plant, mpctune.mpc, mpctune.sim, mpctune.features, mpctune.tuning
        import mpctune.sim.loop, mpctune.sim.control, mpctune.plant.wahlstrom
        from mpctune._numba_cache import SourceKeyedLocator
        kernels = {
            f"{mod.__name__}.{name}": obj
            for mod in list(sys.modules.values())
            if getattr(mod, "__name__", "").startswith("mpctune")
            for name, obj in vars(mod).items()
            if isinstance(obj, numba.core.registry.CPUDispatcher)
            and obj.py_func.__module__ == mod.__name__
            and obj._cache.cache_path is not None
        }
        print(json.dumps({
            name: [type(k._cache._impl.locator).__name__, k._cache.cache_path]
            for name, k in kernels.items()
        }))
        """
    )
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path)}
    done = subprocess.run(
        [sys.executable, "-c", script],
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
    )
    assert done.returncode == 0, done.stderr[-3000:]
    kernels = json.loads(done.stdout.strip().splitlines()[-1])
    assert "mpctune.plant.airpath4_kernels.step_kernel" in kernels
    assert "mpctune.sim.loop.closed_loop_kernel" in kernels
    assert len(kernels) >= 30
    for name, (locator, cache_path) in kernels.items():
        assert locator == "SourceKeyedLocator", name
        assert cache_path.startswith(str(tmp_path)), name


def test_the_step_kernel_depends_on_the_files_of_its_callees_and_constants() -> None:
    kernels = _ROOT / "plant" / "airpath4_kernels.py"
    files = {p.relative_to(_ROOT).as_posix() for p in dependency_files(kernels, "mpctune", _ROOT)}
    assert {
        "plant/airpath4_kernels.py",
        "plant/submodels.py",  # the formulas it calls
        "plant/turbo.py",
        "plant/parameters.py",  # the parameter indices it reads
    } <= files
    assert not any(name.startswith(("api/", "store/", "jobs/")) for name in files)


def test_the_closed_loop_depends_on_the_plant_and_the_fast_path() -> None:
    loop = _ROOT / "sim" / "loop.py"
    files = {p.relative_to(_ROOT).as_posix() for p in dependency_files(loop, "mpctune", _ROOT)}
    assert {
        "plant/submodels.py",
        "mpc/fastpath.py",
        "sim/control.py",
        "plant/actuators.py",
    } <= files


def test_digest_follows_a_transitive_import(tmp_path: Path) -> None:
    root = tmp_path / "kpkg"
    root.mkdir()
    (root / "__init__.py").write_text("")
    (root / "a.py").write_text("from kpkg.b import K\n")
    (root / "b.py").write_text("from . import c\nK = 1\n")
    (root / "c.py").write_text("X = 1\n")
    (root / "unrelated.py").write_text("Y = 1\n")
    files = {p.name for p in dependency_files(root / "a.py", "kpkg", root)}
    assert files == {"a.py", "b.py", "c.py", "__init__.py"}
    before = sources_digest(root / "a.py", "kpkg", root)
    sources_digest.cache_clear()
    (root / "c.py").write_text("X = 2\n")
    assert sources_digest(root / "a.py", "kpkg", root) != before
