"""Tune budget vocabulary (library names, deprecated REST aliases) and the params schemas the
browser's job form is built from."""

from __future__ import annotations

import pytest

from mpctune.conventions import N_REGIONS
from mpctune.errors import InvalidInputError
from mpctune.jobs.params import DEPRECATED_NAMES, TuneParams, params_schemas, validate_params
from mpctune.jobs.tune import _params, preset_of
from mpctune.tuning import Preset


def test_the_budget_has_the_librarys_names() -> None:
    library = set(Preset.__dataclass_fields__)
    assert {"n_initial", "iterations", "n_restarts"} <= library
    assert {"n_initial", "iterations", "n_restarts"} <= set(TuneParams.model_fields)
    assert not set(DEPRECATED_NAMES) & set(TuneParams.model_fields)
    preset = preset_of(validate_params("tune", {"n_initial": 7, "n_restarts": 3}))  # type: ignore[arg-type]
    assert (preset.n_initial, preset.n_restarts) == (7, 3)


def test_deprecated_names_are_accepted_with_a_warning() -> None:
    with pytest.warns(DeprecationWarning, match="'initial_points' is deprecated, use 'n_initial'"):
        old = validate_params("tune", {"initial_points": 4, "restarts": 2, "iterations": 3})
    assert old == validate_params("tune", {"n_initial": 4, "n_restarts": 2, "iterations": 3})
    assert isinstance(old, TuneParams)
    assert (old.initial_points, old.restarts) == (4, 2)  # deprecated read names
    assert "initial_points" not in old.model_dump() and old.model_dump()["n_initial"] == 4


def test_old_and_new_name_together_must_agree() -> None:
    with pytest.raises(InvalidInputError, match="initial_points: deprecated name of n_initial"):
        validate_params("tune", {"initial_points": 4, "n_initial": 5})
    with pytest.raises(InvalidInputError, match=r"params\.n_initial"):
        validate_params("tune", {"initial_points": 0})  # the bound is checked on the new name


def test_task_arguments_of_old_and_new_plans() -> None:
    new_plan = {"n_initial": 3, "n_restarts": 2, "restarts": 2, "regions": [1], "units": []}
    old_plan = {"initial_points": 5, "restarts": 4, "regions": [1], "units": []}
    with pytest.warns(DeprecationWarning) as seen:
        from_new, from_old = _params(new_plan), _params(old_plan)
    assert (from_new.n_initial, from_new.n_restarts) == (3, 2)
    assert (from_old.n_initial, from_old.n_restarts) == (5, 4)
    assert len(seen) == 2  # only the old plan's two names warn


def test_schemas_give_every_field_a_label_and_the_forms_widgets() -> None:
    schemas = params_schemas()
    assert list(schemas) == ["generate", "train", "tune", "validate"]
    for kind, schema in schemas.items():
        for name, prop in schema["properties"].items():
            assert prop.get("title") and prop["title"] != name.replace("_", " ").title(), (
                kind,
                name,
            )
    tune = schemas["tune"]
    assert list(tune["properties"])[:6] == [
        "cost_model_id", "regions", "preset", "n_initial", "iterations", "n_restarts"
    ]  # fmt: skip
    assert {"default": 20, "minimum": 1, "maximum": 500}.items() <= tune["properties"][
        "n_initial"
    ].items()
    assert tune["properties"]["cost_model_id"]["x-widget"] == "cost_model"
    assert tune["properties"]["aggregate"]["x-placeholder"] == "the set's own"
    assert tune["x-deprecated-names"] == DEPRECATED_NAMES
    assert str(N_REGIONS) in tune["properties"]["regions"]["title"]
    validate = schemas["validate"]
    assert validate["required"] == ["controller_set_id"]
    assert validate["properties"]["plant"]["x-widget"] == "none"
    assert validate["properties"]["plants"]["x-default"] == ["airpath4", "wahlstrom"]
