"""Plants a controller is simulated on, and sets of them for robust tuning and validation.

A :class:`PlantSpec` names one plant: the design model ``AirPath4``, the higher-fidelity
``WahlstromEriksson`` (the stand-in for the engine), or a perturbed design model — AirPath4
with actuator lags and transport delays of the higher-fidelity plant's size and scaled
uncertain parameters.  A :class:`PlantSet` is a tuple of specs with the rule that combines
a candidate's costs over them (mean, worst case or a quantile).  Both are frozen values
with a JSON form, so jobs, provenance and the REST API can name them.

Examples
--------
>>> robust = plant_set("robust")
>>> [p.name for p in robust.plants]
['airpath4', 'wahlstrom', 'airpath4-lag', 'airpath4-lag-slow', 'airpath4-lag-fast']
>>> PlantSet(robust.plants[:2], aggregate="worst").combine(np.array([[1.0, 2.0], [3.0, 0.0]]))
array([3., 2.])
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from mpctune.errors import InvalidInputError
from mpctune.plant.parameters import Parameters, load_parameters

FloatArray = NDArray[np.float64]
BaseModel = Literal["airpath4", "wahlstrom"]
Aggregate = Literal["mean", "worst", "quantile"]

BASE_MODELS: tuple[str, ...] = ("airpath4", "wahlstrom")
AGGREGATES: tuple[str, ...] = ("mean", "worst", "quantile")

#: Parameters a perturbed design model may scale: the ones a mean-value model of an engine
#: knows least well (flow areas, efficiencies, volumes, the turbo time constant).
UNCERTAIN_PARAMETERS: tuple[str, ...] = (
    "A_egrmax",
    "A_vgtmax",
    "eta_tmmax",
    "eta_cmax",
    "c_vol3",
    "V_im",
    "V_em",
    "tau_tc",
)

#: Largest relative change of an uncertain parameter a spec may ask for.
MAX_SCALE_CHANGE = 0.5
#: Largest actuator lag or transport delay a spec may ask for [s].
MAX_ACTUATOR_TIME = 0.5


@dataclass(frozen=True)
class PlantSpec:
    """One plant to simulate a closed loop on.

    Attributes
    ----------
    name : str
        Unique label (``"airpath4"``, ``"wahlstrom"``, ``"airpath4-lag"`` ...).
    base : {"airpath4", "wahlstrom"}
        The model simulated.
    egr_delay_s, vgt_delay_s : float
        Extra transport delay [s] of the EGR and VGT commands (AirPath4 variants only; the
        higher-fidelity plant has its own, ``tau_degr`` and ``tau_dvgt``).
    egr_lag_s, vgt_lag_s : float
        First-order lag [s] of the EGR valve and VGT positions (AirPath4 variants only).
    scale : tuple of (str, float)
        Multiplicative factors on :data:`UNCERTAIN_PARAMETERS` (e.g. ``(("A_egrmax", 0.85),)``).
    description : str
        What the variant stands for (shown to engineers).
    """

    name: str
    base: BaseModel = "airpath4"
    egr_delay_s: float = 0.0
    vgt_delay_s: float = 0.0
    egr_lag_s: float = 0.0
    vgt_lag_s: float = 0.0
    scale: tuple[tuple[str, float], ...] = ()
    description: str = ""

    def __post_init__(self) -> None:
        if not self.name or len(self.name) > 64:
            raise InvalidInputError("plant name must have 1-64 characters")
        if self.base not in BASE_MODELS:
            raise InvalidInputError(f"plant base must be one of {BASE_MODELS}, got {self.base!r}")
        times = (self.egr_delay_s, self.vgt_delay_s, self.egr_lag_s, self.vgt_lag_s)
        if any(not (0.0 <= t <= MAX_ACTUATOR_TIME) for t in times):
            raise InvalidInputError(
                f"plant {self.name!r}: actuator lags and delays must be in [0, "
                f"{MAX_ACTUATOR_TIME}] s"
            )
        if self.base == "wahlstrom" and any(t > 0.0 for t in times):
            raise InvalidInputError(
                f"plant {self.name!r}: the higher-fidelity plant has its own actuator "
                "dynamics; lags and delays apply to AirPath4 variants only"
            )
        for key, factor in self.scale:
            if key not in UNCERTAIN_PARAMETERS:
                raise InvalidInputError(
                    f"plant {self.name!r}: cannot scale {key!r}; uncertain parameters are "
                    f"{UNCERTAIN_PARAMETERS}"
                )
            if not (1.0 - MAX_SCALE_CHANGE <= factor <= 1.0 + MAX_SCALE_CHANGE):
                raise InvalidInputError(
                    f"plant {self.name!r}: factor {factor} on {key} is outside "
                    f"[{1 - MAX_SCALE_CHANGE}, {1 + MAX_SCALE_CHANGE}]"
                )
        if len({k for k, _ in self.scale}) != len(self.scale):
            raise InvalidInputError(f"plant {self.name!r}: a parameter is scaled twice")

    @property
    def nominal(self) -> bool:
        """Whether this is an unmodified base model."""
        return not self.scale and not self.has_actuator_dynamics

    @property
    def has_actuator_dynamics(self) -> bool:
        """Whether the AirPath4 variant adds lags or delays."""
        times = (self.egr_delay_s, self.vgt_delay_s, self.egr_lag_s, self.vgt_lag_s)
        return any(t > 0.0 for t in times)

    def parameters(self, base: Parameters | None = None) -> Parameters:
        """The model constants of this plant (``base`` default: the packaged set)."""
        params = load_parameters() if base is None else base
        if not self.scale:
            return params
        return params.replace(**{k: getattr(params, k) * f for k, f in self.scale})

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form (round-trips through :meth:`from_dict`)."""
        return {
            "name": self.name,
            "base": self.base,
            "egr_delay_s": self.egr_delay_s,
            "vgt_delay_s": self.vgt_delay_s,
            "egr_lag_s": self.egr_lag_s,
            "vgt_lag_s": self.vgt_lag_s,
            "scale": {k: f for k, f in self.scale},
            "description": self.description,
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> PlantSpec:
        """Inverse of :meth:`to_dict` (unknown keys are refused)."""
        known = {"name", "base", "egr_delay_s", "vgt_delay_s", "egr_lag_s", "vgt_lag_s",
                 "scale", "description"}  # fmt: skip
        extra = set(data) - known
        if extra:
            raise InvalidInputError(f"unknown plant field(s): {sorted(extra)}")
        if "name" not in data:
            raise InvalidInputError("a plant needs a name")
        scale = data.get("scale") or {}
        if not isinstance(scale, Mapping):
            raise InvalidInputError("plant scale must be an object {parameter: factor}")
        try:
            return cls(
                name=str(data["name"]),
                base=data.get("base", "airpath4"),
                egr_delay_s=float(data.get("egr_delay_s", 0.0)),
                vgt_delay_s=float(data.get("vgt_delay_s", 0.0)),
                egr_lag_s=float(data.get("egr_lag_s", 0.0)),
                vgt_lag_s=float(data.get("vgt_lag_s", 0.0)),
                scale=tuple(sorted((str(k), float(v)) for k, v in scale.items())),
                description=str(data.get("description", "")),
            )
        except (TypeError, ValueError) as exc:
            raise InvalidInputError(f"malformed plant: {exc}") from exc


# The higher-fidelity plant's actuator sizes: EGR delay 65 ms and a two-time-constant valve
# (50 / 130 ms), VGT delay 40 ms and lag 25 ms (shared/spec parameters).
_EGR_DELAY, _VGT_DELAY, _EGR_LAG, _VGT_LAG = 0.065, 0.04, 0.09, 0.025

FAST_SCALE = (
    ("A_egrmax", 1.15),
    ("V_em", 0.85),
    ("V_im", 0.85),
    ("eta_tmmax", 1.05),
    ("tau_tc", 0.8),
)

NAMED_PLANTS: dict[str, PlantSpec] = {
    p.name: p
    for p in (
        PlantSpec("airpath4", description="design model (the paper's four-state model)"),
        PlantSpec(
            "wahlstrom",
            base="wahlstrom",
            description="higher-fidelity plant: dynamic turbo, actuator dynamics and delays",
        ),
        PlantSpec(
            "airpath4-lag",
            egr_delay_s=_EGR_DELAY,
            vgt_delay_s=_VGT_DELAY,
            egr_lag_s=_EGR_LAG,
            vgt_lag_s=_VGT_LAG,
            description="design model with the engine's actuator lags and transport delays",
        ),
        PlantSpec(
            "airpath4-lag-slow",
            egr_delay_s=_EGR_DELAY,
            vgt_delay_s=_VGT_DELAY,
            egr_lag_s=_EGR_LAG,
            vgt_lag_s=_VGT_LAG,
            scale=(("A_egrmax", 0.85), ("V_em", 1.2), ("V_im", 1.2), ("tau_tc", 1.2)),
            description="lagged design model: EGR valve −15 %, manifold volumes and "
            "compressor-flow lag +20 % (slower)",
        ),
        PlantSpec(
            "airpath4-lag-fast",
            egr_delay_s=_EGR_DELAY,
            vgt_delay_s=_VGT_DELAY,
            egr_lag_s=_EGR_LAG,
            vgt_lag_s=_VGT_LAG,
            scale=FAST_SCALE,
            description="lagged design model: EGR valve +15 %, turbine efficiency +5 %, "
            "manifold volumes −15 %, compressor-flow lag −20 % (faster)",
        ),
    )
}


def plant_spec(plant: str | PlantSpec | Mapping[str, Any]) -> PlantSpec:
    """A :class:`PlantSpec` from a name of :data:`NAMED_PLANTS`, a spec or its JSON form."""
    if isinstance(plant, PlantSpec):
        return plant
    if isinstance(plant, Mapping):
        return PlantSpec.from_dict(plant)
    if isinstance(plant, str) and plant in NAMED_PLANTS:
        return NAMED_PLANTS[plant]
    raise InvalidInputError(f"unknown plant {plant!r}: named plants are {tuple(NAMED_PLANTS)}")


@dataclass(frozen=True)
class PlantSet:
    """Plants a candidate is scored on, and how its costs on them are combined.

    Attributes
    ----------
    plants : tuple of PlantSpec
        At least one; names unique.
    aggregate : {"mean", "worst", "quantile"}
        Combine a candidate's costs over the plants by their mean, their maximum, or the
        ``quantile`` (linear interpolation) — lower is better in every case.
    quantile : float
        In (0, 1]; used by ``aggregate="quantile"``.
    name : str
        Label recorded in provenance (``"custom"`` unless a named set).
    guard : bool
        Do no harm on any plant: a candidate's excess over the baseline (the default
        weights) on each plant is added to the combined cost, so gains on some plants
        cannot buy a loss on another — the test a validation applies before deployment.
    """

    plants: tuple[PlantSpec, ...]
    aggregate: Aggregate = "mean"
    quantile: float = 0.75
    name: str = "custom"
    guard: bool = False
    _names: tuple[str, ...] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if not self.plants:
            raise InvalidInputError("a plant set needs at least one plant")
        names = tuple(p.name for p in self.plants)
        if len(set(names)) != len(names):
            raise InvalidInputError(f"plant names in a set must be unique, got {names}")
        if self.aggregate not in AGGREGATES:
            raise InvalidInputError(
                f"aggregate must be one of {AGGREGATES}, got {self.aggregate!r}"
            )
        if not (0.0 < self.quantile <= 1.0):
            raise InvalidInputError(f"quantile must be in (0, 1], got {self.quantile}")
        object.__setattr__(self, "_names", names)

    @property
    def names(self) -> tuple[str, ...]:
        """The plants' names, in order."""
        return self._names

    def combine(self, costs: FloatArray, baseline: FloatArray | None = None) -> FloatArray:
        """Aggregate ``costs`` of shape (n_plants, n) over the plants -> (n,).

        With :attr:`guard`, ``baseline`` (n_plants,) is the baseline's cost on each plant
        and ``Σ_p max(0, costs[p] − baseline[p])`` is added.
        """
        c = np.asarray(costs, dtype=np.float64)
        if c.ndim != 2 or c.shape[0] != len(self.plants):
            raise InvalidInputError(f"costs must have shape ({len(self.plants)}, n), got {c.shape}")
        out = self._aggregate(c)
        if self.guard:
            if baseline is None:
                raise InvalidInputError("a guarded plant set needs the baseline's costs")
            b = np.asarray(baseline, dtype=np.float64).reshape(-1, 1)
            if b.shape[0] != len(self.plants):
                raise InvalidInputError(f"baseline must have {len(self.plants)} costs")
            out = out + np.maximum(c - b, 0.0).sum(axis=0)
        return out

    def _aggregate(self, c: FloatArray) -> FloatArray:
        if self.aggregate == "mean":
            out: FloatArray = c.mean(axis=0)
        elif self.aggregate == "worst":
            out = c.max(axis=0)
        else:
            out = np.quantile(c, self.quantile, axis=0)
        return out

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form (round-trips through :meth:`from_dict`)."""
        return {
            "name": self.name,
            "plants": [p.to_dict() for p in self.plants],
            "aggregate": self.aggregate,
            "quantile": self.quantile,
            "guard": self.guard,
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> PlantSet:
        """Inverse of :meth:`to_dict`; plants may be given by name."""
        plants = data.get("plants")
        if not isinstance(plants, Sequence) or isinstance(plants, str | bytes):
            raise InvalidInputError("a plant set needs a list of plants")
        try:
            quantile = float(data.get("quantile", 0.75))
        except (TypeError, ValueError) as exc:
            raise InvalidInputError(f"malformed quantile: {exc}") from exc
        return cls(
            plants=tuple(plant_spec(p) for p in plants),
            aggregate=data.get("aggregate", "mean"),
            quantile=quantile,
            name=str(data.get("name", "custom")),
            guard=_flag(data.get("guard", False), "guard"),
        )


#: The default robust set: design model, engine stand-in, and three perturbed design models.
ROBUST_PLANTS = ("airpath4", "wahlstrom", "airpath4-lag", "airpath4-lag-slow", "airpath4-lag-fast")

NAMED_PLANT_SETS: dict[str, PlantSet] = {
    "design": PlantSet((NAMED_PLANTS["airpath4"],), aggregate="mean", name="design"),
    "robust": PlantSet(
        tuple(NAMED_PLANTS[n] for n in ROBUST_PLANTS),
        aggregate="mean",
        name="robust",
        guard=True,
    ),
}


def _flag(value: Any, name: str) -> bool:
    if not isinstance(value, bool):
        raise InvalidInputError(f"{name} must be true or false, got {value!r}")
    return value


def plant_set(value: str | PlantSet | Mapping[str, Any]) -> PlantSet:
    """A :class:`PlantSet` from a name of :data:`NAMED_PLANT_SETS`, a set or its JSON form."""
    if isinstance(value, PlantSet):
        return value
    if isinstance(value, Mapping):
        return PlantSet.from_dict(value)
    if isinstance(value, str) and value in NAMED_PLANT_SETS:
        return NAMED_PLANT_SETS[value]
    raise InvalidInputError(
        f"unknown plant set {value!r}: named sets are {tuple(NAMED_PLANT_SETS)}"
    )
