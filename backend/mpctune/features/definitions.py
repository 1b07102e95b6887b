"""Named, versioned feature sets: which features a response is described by, and how.

A :class:`FeatureSet` fixes the feature names, their units and meanings, and the numerical
parameters of their definitions (settling band, noise tolerance, failure penalty ...).  A
cost model is trained on one feature set and stores it (:meth:`FeatureSet.to_dict`); a
model must only ever score features computed with the same definition, so any change of a
definition or of a parameter that changes feature values bumps the version.

Outputs are the normalised step responses ``y1`` (boost pressure p_im) and ``y2`` (EGR rate
F_egr), each going 0 → 1 for a perfect response (see :mod:`mpctune.features.measures`).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any

from mpctune.conventions import SETTLING_BAND
from mpctune.errors import InvalidInputError

#: Output labels, in column order of ``y_norm``: boost pressure, EGR rate.
OUTPUTS = ("y1", "y2")
#: Input labels, in column order of ``u``: throttle, EGR valve, VGT.
INPUTS = ("u_thr", "u_egr", "u_vgt")

_PER_OUTPUT = (
    ("undershoot", "%", "largest excursion below the start value, in % of the step"),
    ("overshoot", "%", "largest excursion above max(reference, final value), in % of the step"),
    ("settling_time", "s", "last exit from the ±1 % band around the final value"),
    ("steady_state_error", "%", "|reference − final value|, in % of the step"),
)
_EFFORT = ("effort", "10 %", "total variation of the input, in units of 10 % open")
_IAE = ("iae", "s", "integral of |1 − y_norm| over the window (normalised units × s)")


@dataclass(frozen=True)
class FeatureParams:
    """Numerical parameters of the feature definitions (all in normalised units of the step).

    Parameters
    ----------
    band : float
        Half-width of the settling band around the final value (0.01 = 1 % of the step).
    tolerance : float
        Noise tolerance (fraction of the step).  Over/undershoot and steady-state error below
        ``tolerance`` count as zero and above ``2 * tolerance`` are exact (continuous ramp in
        between); the settling band has a soft inner edge of this width.
    median_window : int
        Odd number of samples of the running median applied to the deviation from the final
        value before the settling test: excursions shorter than half of it are ignored and
        measurement noise is averaged down (9 samples = 0.16 s at the spec's 20 ms).
    tail_fraction : float
        Fraction of the window at its end whose mean is the final (steady-state) value.
    failure_penalty : float
        Seconds added beyond the window to the settling time of a failed output [s].
    stall_error : float
        Minimum |reference − final value| (fraction of the step) for a stall.
    pin_tolerance : float
        Distance from an actuator bound [% open] within which the actuator counts as pinned.
    oscillation_lobes : int
        Number of half-periods exceeding the band in the second half of the window from which
        an output counts as oscillating (if not decaying; see ``mpctune.features.failure``).
    """

    band: float = SETTLING_BAND
    tolerance: float = 0.002
    median_window: int = 9
    tail_fraction: float = 0.1
    failure_penalty: float = 2.0
    stall_error: float = 0.05
    pin_tolerance: float = 0.5
    oscillation_lobes: int = 4

    def __post_init__(self) -> None:
        if not 0.0 < self.band < 0.5:
            raise InvalidInputError(f"band must lie in (0, 0.5), got {self.band}")
        if not 0.0 < self.tolerance < self.band:
            raise InvalidInputError(f"tolerance must lie in (0, band), got {self.tolerance}")
        if self.median_window < 1 or self.median_window % 2 == 0:
            raise InvalidInputError(f"median_window must be odd ≥ 1, got {self.median_window}")
        if not 0.0 < self.tail_fraction < 0.5:
            raise InvalidInputError(f"tail_fraction must lie in (0, 0.5), got {self.tail_fraction}")
        if self.failure_penalty < 0.0 or self.stall_error <= 0.0 or self.pin_tolerance < 0.0:
            raise InvalidInputError("failure_penalty, pin_tolerance ≥ 0 and stall_error > 0")
        if self.oscillation_lobes < 2:
            raise InvalidInputError("oscillation_lobes must be at least 2")


@dataclass(frozen=True)
class FeatureSet:
    """A named, versioned list of response features with their definitions.

    Parameters
    ----------
    name : str
        Identifier, e.g. ``"paper8"`` or ``"extended"``.
    version : int
        Bumped whenever a definition or parameter changes feature values.
    names, units, descriptions : tuple of str
        One entry per feature, in column order of feature matrices.
    params : FeatureParams
        Numerical parameters of the definitions.

    Examples
    --------
    >>> from mpctune.features import EXTENDED, FeatureSet
    >>> FeatureSet.from_dict(EXTENDED.to_dict()) == EXTENDED
    True
    >>> EXTENDED.names[:4]
    ('y1_undershoot', 'y1_overshoot', 'y1_settling_time', 'y1_steady_state_error')
    """

    name: str
    version: int
    names: tuple[str, ...]
    units: tuple[str, ...]
    descriptions: tuple[str, ...]
    params: FeatureParams = field(default_factory=FeatureParams)

    def __post_init__(self) -> None:
        n = len(self.names)
        if n == 0 or len(self.units) != n or len(self.descriptions) != n:
            raise InvalidInputError("names, units and descriptions must be non-empty and equal")
        if len(set(self.names)) != n:
            raise InvalidInputError(f"duplicate feature names in {self.names}")
        unknown = [x for x in self.names if x not in _CATALOGUE]
        if unknown:
            raise InvalidInputError(f"unknown features {unknown}; known: {sorted(_CATALOGUE)}")

    @property
    def size(self) -> int:
        """Number of features ``l``."""
        return len(self.names)

    @property
    def needs_inputs(self) -> bool:
        """Whether the set contains actuator-effort features (the inputs ``u`` are needed)."""
        return any(n.startswith("u_") for n in self.names)

    def index(self, name: str) -> int:
        """Column of feature ``name``; raises :class:`InvalidInputError` if absent."""
        try:
            return self.names.index(name)
        except ValueError:
            raise InvalidInputError(f"feature {name!r} not in feature set {self.name}") from None

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready definition (name, version, names, units, descriptions, params)."""
        return {
            "name": self.name,
            "version": self.version,
            "names": list(self.names),
            "units": list(self.units),
            "descriptions": list(self.descriptions),
            "params": asdict(self.params),
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> FeatureSet:
        """Inverse of :meth:`to_dict`; raises :class:`InvalidInputError` on malformed data."""
        try:
            return cls(
                name=str(data["name"]),
                version=int(data["version"]),
                names=tuple(str(x) for x in data["names"]),
                units=tuple(str(x) for x in data["units"]),
                descriptions=tuple(str(x) for x in data["descriptions"]),
                params=FeatureParams(**data.get("params", {})),
            )
        except (KeyError, TypeError, ValueError) as exc:
            raise InvalidInputError(f"malformed feature set definition: {exc}") from exc


def _catalogue() -> dict[str, tuple[str, str]]:
    entries: dict[str, tuple[str, str]] = {}
    for out, label in zip(OUTPUTS, ("boost", "EGR rate"), strict=True):
        for key, unit, text in _PER_OUTPUT:
            entries[f"{out}_{key}"] = (unit, f"{label}: {text}")
        entries[f"{out}_{_IAE[0]}"] = (_IAE[1], f"{label}: {_IAE[2]}")
    for inp in INPUTS:
        entries[f"{inp}_{_EFFORT[0]}"] = (_EFFORT[1], f"{inp}: {_EFFORT[2]}")
    return entries


_CATALOGUE = _catalogue()


def make_feature_set(
    name: str, version: int, names: tuple[str, ...], params: FeatureParams | None = None
) -> FeatureSet:
    """Build a feature set from catalogue names (units and descriptions filled in)."""
    unknown = [x for x in names if x not in _CATALOGUE]
    if unknown:
        raise InvalidInputError(f"unknown features {unknown}; known: {sorted(_CATALOGUE)}")
    return FeatureSet(
        name=name,
        version=version,
        names=names,
        units=tuple(_CATALOGUE[x][0] for x in names),
        descriptions=tuple(_CATALOGUE[x][1] for x in names),
        params=params or FeatureParams(),
    )


_PAPER_NAMES = tuple(f"{o}_{k[0]}" for o in OUTPUTS for k in _PER_OUTPUT)

#: The paper's eight features: per output undershoot, overshoot, settling time, s.s. error.
PAPER_8 = make_feature_set("paper8", 1, _PAPER_NAMES)

#: The paper's eight plus actuator effort (3 inputs) and IAE (2 outputs); the default.
EXTENDED = make_feature_set(
    "extended",
    1,
    _PAPER_NAMES + tuple(f"{i}_effort" for i in INPUTS) + tuple(f"{o}_iae" for o in OUTPUTS),
)

FEATURE_SETS: dict[tuple[str, int], FeatureSet] = {
    (fs.name, fs.version): fs for fs in (PAPER_8, EXTENDED)
}


def feature_set_by_name(name: str, version: int | None = None) -> FeatureSet:
    """The registered feature set ``name`` (latest version unless ``version`` is given)."""
    matches = [fs for (n, v), fs in FEATURE_SETS.items() if n == name and version in (None, v)]
    if not matches:
        raise InvalidInputError(f"no feature set {name!r} version {version}")
    return max(matches, key=lambda fs: fs.version)
