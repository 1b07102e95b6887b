"""Simulated calibrators: documented hidden costs over response features.

A :class:`SimulatedCalibrator` stands in for a human expert in demos, tests and benchmarks.
Its hidden cost over the features ``f`` (by name, any feature set) is

.. math::

    c(f) = \\Big(\\sum_j \\big(w_j \\, \\max(0, f_j - d_j)/a_j\\big)^{p_j q}\\Big)^{1/q}

with per-feature weight ``w_j``, dead level ``d_j`` (values below it do not bother the
expert), scale ``a_j`` (the excess that costs one unit) and exponent ``p_j ≥ 1``; ``q ≥ 1``
blends a sum of penalties (``q = 1``) toward "the worst feature decides" (large ``q``).
Features the calibrator has no term for are ignored.  From the cost:

- ``true_grade = 10·exp(−c)`` in (0, 10], higher is better;
- ``true_badness = 10 − true_grade`` (comparable to ``CostModel.badness``);
- ``grade`` adds the bias and Gaussian noise, clips to [0, 10] and optionally rounds;
- ``prefer`` compares two responses through their true grades plus comparison noise, with
  a tie when the perceived difference is below ``tie_margin``.

:data:`CALIBRATORS` holds distinct presets (balanced, boost-, EGR- and smoothness-focused,
and a strict worst-feature one), so nothing downstream is tuned to a single expert.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import asdict, dataclass, field, replace

import numpy as np
from numpy.typing import ArrayLike, NDArray

from mpctune.conventions import GRADE_MAX, GRADE_MIN
from mpctune.errors import InvalidInputError
from mpctune.features import EXTENDED, FeatureSet

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class Penalty:
    """One term of a hidden cost: ``(weight·max(0, f − dead)/scale)^power``.

    Parameters
    ----------
    weight : float
        Importance (≥ 0).
    scale : float
        Excess over ``dead`` (in the feature's unit) that costs one unit (> 0).
    dead : float
        Level below which the feature does not matter (feature unit).
    power : float
        Growth of the penalty (≥ 1: convex).
    """

    weight: float
    scale: float
    dead: float = 0.0
    power: float = 2.0

    def __post_init__(self) -> None:
        if self.weight < 0.0 or self.scale <= 0.0 or self.power < 1.0:
            raise InvalidInputError(f"invalid penalty {self}")


@dataclass(frozen=True)
class SimulatedCalibrator:
    """A modelled expert (hidden cost in the module docstring).

    Parameters
    ----------
    name : str
        Identifier (used as the rater id of its labels).
    description : str
        What this expert cares about.
    penalties : mapping of feature name → Penalty
        The hidden cost's terms.
    blend : float
        ``q`` of the cost (1 = sum, large = worst feature).
    noise : float
        Standard deviation of the grade noise [grade points].
    bias : float
        Offset added to every grade (lenient > 0, harsh < 0) [grade points].
    comparison_noise : float
        Standard deviation of the perceived grade difference in comparisons.
    tie_margin : float
        Perceived differences below this are ties [grade points].
    resolution : float or None
        Round given grades to multiples of this (e.g. 0.5); ``None`` keeps them continuous.

    Examples
    --------
    >>> import numpy as np
    >>> from mpctune.expert import CALIBRATORS
    >>> cal = CALIBRATORS["balanced"]
    >>> F = np.zeros((1, 13)); F[0, 2] = F[0, 6] = 0.5   # fast, clean responses
    >>> bool(cal.true_grade(F)[0] > 9.0)
    True
    """

    name: str
    description: str
    penalties: Mapping[str, Penalty]
    blend: float = 1.0
    noise: float = 0.4
    bias: float = 0.0
    comparison_noise: float = 0.2
    tie_margin: float = 0.25
    resolution: float | None = None
    feature_set: FeatureSet = field(default=EXTENDED)

    def __post_init__(self) -> None:
        if self.blend < 1.0 or self.noise < 0.0 or self.comparison_noise < 0.0:
            raise InvalidInputError("blend must be ≥ 1 and noise levels ≥ 0")
        if self.resolution is not None and self.resolution <= 0.0:
            raise InvalidInputError("resolution must be positive")
        unknown = [n for n in self.penalties if n not in self.feature_set.names]
        if unknown:
            raise InvalidInputError(f"penalties for unknown features {unknown}")

    def to_dict(self) -> dict[str, object]:
        """JSON-ready description (for provenance records and reports)."""
        return {
            "name": self.name,
            "description": self.description,
            "penalties": {n: asdict(p) for n, p in self.penalties.items()},
            "blend": self.blend,
            "noise": self.noise,
            "bias": self.bias,
            "comparison_noise": self.comparison_noise,
            "tie_margin": self.tie_margin,
            "resolution": self.resolution,
            "feature_set": {"name": self.feature_set.name, "version": self.feature_set.version},
        }

    def with_noise(self, noise: float, *, bias: float | None = None) -> SimulatedCalibrator:
        """A copy with another grade noise (and optionally bias)."""
        return replace(self, noise=noise, bias=self.bias if bias is None else bias)

    def _matrix(self, F: ArrayLike, feature_set: FeatureSet | None) -> FloatArray:
        M = np.asarray(F, dtype=np.float64)
        if M.ndim == 1:
            M = M[None, :]
        fs = feature_set or self.feature_set
        if M.ndim != 2 or M.shape[1] != fs.size:
            raise InvalidInputError(f"features must have shape (n, {fs.size}), got {M.shape}")
        if not np.all(np.isfinite(M)):
            raise InvalidInputError("features contain NaN or inf")
        return M

    def hidden_cost(self, F: ArrayLike, feature_set: FeatureSet | None = None) -> FloatArray:
        """Hidden cost ``c(f) ≥ 0`` of each row of ``F`` (n, l), shape (n,)."""
        fs = feature_set or self.feature_set
        M = self._matrix(F, fs)
        total = np.zeros(M.shape[0])
        for name, pen in self.penalties.items():
            if name not in fs.names:
                continue
            excess = np.maximum(M[:, fs.index(name)] - pen.dead, 0.0) / pen.scale
            total += (pen.weight * excess) ** (pen.power * self.blend)
        return np.asarray(total ** (1.0 / self.blend))

    def true_grade(self, F: ArrayLike, feature_set: FeatureSet | None = None) -> FloatArray:
        """Noise-free grade ``10·exp(−c)`` in (0, 10], shape (n,)."""
        return np.asarray(10.0 * np.exp(-self.hidden_cost(F, feature_set)))

    def true_badness(self, F: ArrayLike, feature_set: FeatureSet | None = None) -> FloatArray:
        """``10 − true_grade`` in [0, 10), shape (n,)."""
        return np.asarray(GRADE_MAX - self.true_grade(F, feature_set))

    def grade(
        self, F: ArrayLike, rng: np.random.Generator, feature_set: FeatureSet | None = None
    ) -> FloatArray:
        """Grades as this expert gives them: true grade + bias + noise, in [0, 10], (n,)."""
        g = self.true_grade(F, feature_set) + self.bias
        g = g + self.noise * rng.standard_normal(g.shape)
        if self.resolution is not None:
            g = np.round(g / self.resolution) * self.resolution
        return np.asarray(np.clip(g, GRADE_MIN, GRADE_MAX))

    def prefer(
        self,
        Fa: ArrayLike,
        Fb: ArrayLike,
        rng: np.random.Generator,
        feature_set: FeatureSet | None = None,
    ) -> NDArray[np.str_]:
        """Pairwise judgements of rows of ``Fa`` vs ``Fb``: ``"a"``, ``"b"`` or ``"tie"``."""
        ga = self.true_grade(Fa, feature_set)
        gb = self.true_grade(Fb, feature_set)
        if ga.shape != gb.shape:
            raise InvalidInputError(f"Fa and Fb differ in rows: {ga.shape} vs {gb.shape}")
        diff = ga - gb + self.comparison_noise * rng.standard_normal(ga.shape)
        out = np.where(diff > 0.0, "a", "b")
        return np.asarray(np.where(np.abs(diff) < self.tie_margin, "tie", out))


def _per_output(
    names: tuple[str, str, str, str], prefix: str, scales: tuple[float, float, float, float]
) -> dict[str, Penalty]:
    return {f"{prefix}_{n}": Penalty(1.0, s) for n, s in zip(names, scales, strict=True)}


_KEYS = ("undershoot", "overshoot", "settling_time", "steady_state_error")


def _preset(
    name: str,
    description: str,
    y1: tuple[float, float, float, float],
    y2: tuple[float, float, float, float],
    effort: float,
    iae: float,
    *,
    noise: float = 0.4,
    bias: float = 0.0,
    blend: float = 1.0,
    resolution: float | None = None,
) -> SimulatedCalibrator:
    """A calibrator with penalty scales per output (undershoot %, overshoot %, settling s,
    s.s. error %), an effort scale (10 % units) and an IAE scale (s); dead levels fixed."""
    penalties = {**_per_output(_KEYS, "y1", y1), **_per_output(_KEYS, "y2", y2)}
    # Small excursions and fast settling do not bother anyone: dead levels.
    for out in ("y1", "y2"):
        penalties[f"{out}_undershoot"] = replace(penalties[f"{out}_undershoot"], dead=3.0)
        penalties[f"{out}_overshoot"] = replace(penalties[f"{out}_overshoot"], dead=1.0)
        penalties[f"{out}_settling_time"] = replace(penalties[f"{out}_settling_time"], dead=0.3)
        penalties[f"{out}_iae"] = Penalty(1.0, iae, dead=0.1, power=1.0)
    for inp in ("u_thr", "u_egr", "u_vgt"):
        penalties[f"{inp}_effort"] = Penalty(1.0, effort, dead=1.0, power=1.5)
    return SimulatedCalibrator(
        name=name,
        description=description,
        penalties=penalties,
        blend=blend,
        noise=noise,
        bias=bias,
        resolution=resolution,
    )


#: Distinct simulated experts (see each ``description``).
CALIBRATORS: dict[str, SimulatedCalibrator] = {
    c.name: c
    for c in (
        _preset(
            "balanced",
            "Weighs boost and EGR rate alike; dislikes slow settling and large overshoot.",
            y1=(50.0, 25.0, 3.5, 5.0),
            y2=(50.0, 25.0, 3.5, 5.0),
            effort=20.0,
            iae=3.0,
        ),
        _preset(
            "boost_focused",
            "Torque response first: fast, accurate boost; tolerates a poor EGR transient.",
            y1=(30.0, 15.0, 2.0, 2.5),
            y2=(150.0, 80.0, 8.0, 12.0),
            effort=30.0,
            iae=2.0,
            bias=0.3,
        ),
        _preset(
            "egr_focused",
            "Emissions first: EGR rate must not dip or lag; boost may be slower.",
            y1=(80.0, 50.0, 8.0, 10.0),
            y2=(30.0, 15.0, 2.0, 2.5),
            effort=30.0,
            iae=2.0,
            bias=-0.3,
        ),
        _preset(
            "smoothness_focused",
            "Drivability and actuator wear: no overshoot, little actuator travel; lenient on time.",
            y1=(30.0, 8.0, 5.0, 6.0),
            y2=(30.0, 8.0, 5.0, 6.0),
            effort=6.0,
            iae=5.0,
            noise=0.5,
        ),
        _preset(
            "strict",
            "The worst feature decides (blend q = 4); otherwise balanced, graded in half points.",
            y1=(45.0, 20.0, 3.0, 4.0),
            y2=(45.0, 20.0, 3.0, 4.0),
            effort=15.0,
            iae=3.0,
            blend=4.0,
            resolution=0.5,
        ),
    )
}
