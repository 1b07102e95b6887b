"""The docstring examples of mpctune.features run and hold."""

from __future__ import annotations

import doctest
import importlib

import pytest


@pytest.mark.parametrize("name", ["definitions", "extract", "measures"])
def test_docstring_examples(name: str) -> None:
    module = importlib.import_module(f"mpctune.features.{name}")
    result = doctest.testmod(module, optionflags=doctest.NORMALIZE_WHITESPACE)
    assert result.attempted > 0 and result.failed == 0
