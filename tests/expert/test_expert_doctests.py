"""The docstring examples of mpctune.expert run and hold."""

from __future__ import annotations

import doctest
import importlib

import pytest

MODULES = ["calibrators", "synthesis", "labels", "queries"]


@pytest.mark.parametrize("name", MODULES)
def test_docstring_examples(name: str) -> None:
    module = importlib.import_module(f"mpctune.expert.{name}")
    result = doctest.testmod(module, optionflags=doctest.NORMALIZE_WHITESPACE)
    assert result.failed == 0
