"""Preset overrides: a misspelt field is a clear input error, not a bare TypeError."""

from __future__ import annotations

import pytest

from mpctune.errors import InvalidInputError
from mpctune.tuning import DEFAULT


def test_misspelt_override_names_the_valid_fields() -> None:
    with pytest.raises(
        InvalidInputError, match=r"unknown preset field\(s\) \['n_intial'\].*n_initial"
    ):
        DEFAULT.with_overrides(n_intial=3)


def test_override_values_are_still_checked() -> None:
    with pytest.raises(InvalidInputError):
        DEFAULT.with_overrides(n_initial=0)


def test_known_override_changes_only_that_field() -> None:
    p = DEFAULT.with_overrides(n_initial=7)
    assert p.n_initial == 7 and p.iterations == DEFAULT.iterations and p.name == DEFAULT.name
