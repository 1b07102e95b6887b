"""The runnable examples in the plant's docstrings."""

from __future__ import annotations

import doctest
import importlib

import pytest

MODULES = [
    "mpctune.plant.parameters",
    "mpctune.plant.airpath4",
    "mpctune.plant.steady",
    "mpctune.plant.nominal",
    "mpctune.plant.linear",
    "mpctune.plant.regions",
    "mpctune.plant.ffmap",
    "mpctune.plant.cycle",
]


@pytest.mark.parametrize("name", MODULES)
def test_docstring_examples(name, tmp_path, monkeypatch):
    monkeypatch.setenv("MPCTUNE_CACHE_DIR", str(tmp_path))
    module = importlib.import_module(name)
    result = doctest.testmod(module, optionflags=doctest.NORMALIZE_WHITESPACE)
    assert result.failed == 0
