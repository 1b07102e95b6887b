"""The docstring examples of mpctune.refine run and hold."""

from __future__ import annotations

import doctest
import importlib

import pytest

MODULES = ["knobs", "update", "upload", "measured", "requests", "benchsim"]


@pytest.mark.parametrize("name", MODULES)
def test_docstring_examples(name: str) -> None:
    module = importlib.import_module(f"mpctune.refine.{name}")
    result = doctest.testmod(module, optionflags=doctest.NORMALIZE_WHITESPACE)
    assert result.failed == 0
