"""Stale numba cache files are dropped when the package's sources change."""

from __future__ import annotations

from mpctune.plant.kernel_cache import refresh_kernel_cache


def test_cache_files_are_deleted_only_when_sources_change(tmp_path):
    (tmp_path / "kernels.py").write_text("x = 1\n")
    cache = tmp_path / "__pycache__"
    cache.mkdir()
    (cache / "kernels.f-1.py311.nbi").write_bytes(b"index")
    (cache / "kernels.f-1.py311.1.nbc").write_bytes(b"code")
    assert refresh_kernel_cache(tmp_path)  # no stamp yet: drop whatever is there
    assert not list(cache.glob("*.nb*"))
    (cache / "kernels.f-1.py311.nbi").write_bytes(b"index")
    assert not refresh_kernel_cache(tmp_path)  # sources unchanged: keep the cache
    assert (cache / "kernels.f-1.py311.nbi").exists()
    (tmp_path / "kernels.py").write_text("x = 2\n")
    assert refresh_kernel_cache(tmp_path)
    assert not (cache / "kernels.f-1.py311.nbi").exists()
