"""The docstring examples of mpctune.refine (and the knobs it moves) run and hold."""

from __future__ import annotations

import doctest
import importlib

import pytest

MODULES = [
    "mpctune.tuning.knobs",
    *(f"mpctune.refine.{m}" for m in ("update", "upload", "measured", "requests", "benchsim")),
]


@pytest.mark.parametrize("name", MODULES)
def test_docstring_examples(name: str) -> None:
    module = importlib.import_module(name)
    result = doctest.testmod(module, optionflags=doctest.NORMALIZE_WHITESPACE)
    assert result.failed == 0
