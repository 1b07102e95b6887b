"""The identity of a feature set as a cost model records it, and feature-matrix validation.

A model is only valid for the feature columns it was trained on; :class:`FeatureSetRecord`
keeps the name, version, column names and the full definition of
:class:`mpctune.features.FeatureSet`, so a stored model can refuse mismatching features.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

import numpy as np
from numpy.typing import ArrayLike, NDArray

from mpctune.errors import InvalidInputError
from mpctune.features import FeatureSet


@runtime_checkable
class FeatureSetLike(Protocol):
    """What a cost model needs to know of a feature set (``mpctune.features.FeatureSet``)."""

    @property
    def name(self) -> str: ...

    @property
    def version(self) -> int | str: ...

    @property
    def names(self) -> Sequence[str]: ...


@dataclass(frozen=True)
class FeatureSetRecord:
    """The identity of a feature set as stored in a cost-model artifact.

    Parameters
    ----------
    name, version : str, int or str
        The feature set's name and version.
    names : tuple of str
        Column names of the feature matrix, in order (length ``l``).
    definition : dict
        The full definition as the feature set serialises it (``to_dict()``), kept verbatim.
    """

    name: str
    version: int | str
    names: tuple[str, ...]
    definition: dict[str, Any] = field(default_factory=dict, compare=False)

    @classmethod
    def of(cls, feature_set: FeatureSetLike) -> FeatureSetRecord:
        """Record ``feature_set`` (a ``FeatureSet`` or another record)."""
        if isinstance(feature_set, FeatureSetRecord):
            return feature_set
        to_dict = getattr(feature_set, "to_dict", None)
        definition = dict(to_dict()) if callable(to_dict) else {}
        return cls(
            name=str(feature_set.name),
            version=feature_set.version,
            names=tuple(str(n) for n in feature_set.names),
            definition=definition,
        )

    @classmethod
    def anonymous(cls, n_features: int) -> FeatureSetRecord:
        """A record for unnamed features ``f0 … f{l-1}`` (notebooks, tests)."""
        return cls(name="anonymous", version=0, names=tuple(f"f{i}" for i in range(n_features)))

    def matches(self, other: FeatureSetLike) -> bool:
        """True when ``other`` has the same name, version, column names and, where both
        carry one, the same full definition (e.g. numerical parameters of the features)."""
        other_record = other if isinstance(other, FeatureSetRecord) else FeatureSetRecord.of(other)
        same_identity = (
            self.name == other_record.name
            and str(self.version) == str(other_record.version)
            and self.names == other_record.names
        )
        if not (same_identity and self.definition and other_record.definition):
            return same_identity
        return bool(_normalised(self.definition) == _normalised(other_record.definition))

    def resolve(self) -> FeatureSet:
        """The :class:`mpctune.features.FeatureSet` this record describes.

        Raises
        ------
        InvalidInputError
            The record holds no full definition (anonymous features) or a malformed one.
        """
        if not self.definition:
            raise InvalidInputError(f"feature set {self.name!r} was stored without a definition")
        return FeatureSet.from_dict(self.definition)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form: name, version, names and the verbatim definition."""
        return {
            "name": self.name,
            "version": self.version,
            "names": list(self.names),
            "definition": self.definition,
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> FeatureSetRecord:
        """Inverse of :meth:`to_dict`."""
        return cls(
            name=str(data["name"]),
            version=data["version"],
            names=tuple(str(n) for n in data["names"]),
            definition=dict(data.get("definition", {})),
        )


def _normalised(definition: dict[str, Any]) -> Any:
    """A definition as it reads back from JSON (tuples become lists)."""
    return json.loads(json.dumps(definition, sort_keys=True))


def feature_matrix(features: ArrayLike, *, n_features: int | None = None) -> NDArray[np.float64]:
    """Validate and return a finite float64 feature matrix of shape (n, l).

    Raises
    ------
    InvalidInputError
        Not two-dimensional, empty, with NaN/inf entries, or with other than ``n_features``
        columns.
    """
    F = np.asarray(features, dtype=np.float64)
    if F.ndim != 2:
        raise InvalidInputError(f"features must be an (n, l) matrix, got shape {F.shape}")
    if F.shape[0] == 0 or F.shape[1] == 0:
        raise InvalidInputError(f"features must not be empty, got shape {F.shape}")
    if n_features is not None and F.shape[1] != n_features:
        raise InvalidInputError(f"features have {F.shape[1]} columns, expected {n_features}")
    bad = ~np.isfinite(F)
    if bad.any():
        rows = np.flatnonzero(bad.any(axis=1))
        raise InvalidInputError(
            f"features contain NaN or inf in {rows.size} row(s), first at row {int(rows[0])}"
        )
    return F
