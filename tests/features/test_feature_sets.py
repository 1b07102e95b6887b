"""Feature-set definitions: names, versions, serialisation, input validation."""

from __future__ import annotations

import numpy as np
import pytest

from mpctune.errors import InvalidInputError
from mpctune.features import (
    EXTENDED,
    PAPER_8,
    FeatureParams,
    FeatureSet,
    feature_matrix,
    feature_set_by_name,
    make_feature_set,
    series_features,
    step_features,
)

T = np.linspace(0.0, 5.0, 251)
Y = np.column_stack([1 - np.exp(-T / 0.3), 1 - np.exp(-T / 0.5)])


def test_paper_set_has_the_eight_features_in_order() -> None:
    assert PAPER_8.size == 8
    assert PAPER_8.names[4:] == (
        "y2_undershoot",
        "y2_overshoot",
        "y2_settling_time",
        "y2_steady_state_error",
    )
    assert PAPER_8.units[:4] == ("%", "%", "s", "%")
    assert not PAPER_8.needs_inputs and EXTENDED.needs_inputs
    assert EXTENDED.size == 13


@pytest.mark.parametrize("fs", [PAPER_8, EXTENDED])
def test_round_trip_and_registry(fs: FeatureSet) -> None:
    assert FeatureSet.from_dict(fs.to_dict()) == fs
    assert feature_set_by_name(fs.name) is fs
    assert feature_set_by_name(fs.name, fs.version) is fs


def test_params_change_the_definition() -> None:
    other = make_feature_set("paper8", 1, PAPER_8.names, FeatureParams(band=0.02))
    assert other != PAPER_8
    f1 = step_features(T, Y, feature_set=PAPER_8)["y1_settling_time"]
    f2 = step_features(T, Y, feature_set=other)["y1_settling_time"]
    np.testing.assert_allclose(f1 - f2, 0.3 * np.log(2.0), atol=2e-3)


@pytest.mark.parametrize(
    "bad",
    [
        {"name": "x"},
        {**PAPER_8.to_dict(), "names": ["nope"] * 8},
        {**PAPER_8.to_dict(), "params": {"band": -1.0}},
    ],
)
def test_malformed_definitions_are_refused(bad: dict[str, object]) -> None:
    with pytest.raises(InvalidInputError):
        FeatureSet.from_dict(bad)


def test_bad_series_are_refused() -> None:
    with pytest.raises(InvalidInputError, match="needs the inputs"):
        step_features(T, Y)  # EXTENDED needs u
    with pytest.raises(InvalidInputError, match="NaN"):
        step_features(T, np.where(T[:, None] > 2, np.nan, Y), feature_set=PAPER_8)
    with pytest.raises(InvalidInputError, match="shape"):
        step_features(T, Y[:, :1], feature_set=PAPER_8)
    with pytest.raises(InvalidInputError, match="increasing"):
        step_features(T[::-1], Y, feature_set=PAPER_8)
    with pytest.raises(InvalidInputError):
        feature_set_by_name("nope")


class _Response:
    def __init__(self, y: np.ndarray) -> None:
        self.t, self.y_norm, self.u = T, y, np.full((T.size, 3), 50.0)


def test_feature_matrix_of_responses() -> None:
    F = feature_matrix([_Response(Y), _Response(Y[:, ::-1])])
    assert F.shape == (2, EXTENDED.size)
    assert F[0, EXTENDED.index("y1_settling_time")] == F[1, EXTENDED.index("y2_settling_time")]
    assert feature_matrix([], PAPER_8).shape == (0, 8)


def test_physical_series_are_normalised_first() -> None:
    y0, r = np.array([116.4e3, 0.174]), np.array([106.4e3, 0.204])  # boost falls, EGR rises
    y = y0 + (r - y0) * Y
    f = series_features(T, y, r, feature_set=PAPER_8)
    np.testing.assert_allclose(f.values, step_features(T, Y, feature_set=PAPER_8).values)
    with pytest.raises(InvalidInputError, match="differ"):
        series_features(T, y, y0, feature_set=PAPER_8)
