"""Named optimiser settings: the paper's constants, the measured default and baselines.

A :class:`Preset` fixes everything about one region's optimisation except the objective
and the seed: how many random initial points, how many of the most promising are optimised
(restarts), and the optimiser with its constants.  ``evaluations`` gives the budget in
closed-loop simulations, so baselines can be run at equal cost.

``paper`` is App. C verbatim: μ = 1e-9, h_j = 1e-6/√(j+1), 50 iterations, forward oracle,
one direction, matrix coordinates, d = 1e-15, 20 initial points and the best one optimised.
In this project's scaling (weights O(0.01–10), costs O(1) badness points) those steps move
the weights by ~1e-6, so the result is in effect the best initial point.

``default`` was chosen by measurement on the closed loop (AirPath4, regions 0, 3, 5, 8, 11,
the ``balanced`` simulated calibrator's true cost, 561 evaluations per region, seed 1; mean
tuned cost, lower is better): CMA-ES from the best of 20 initial points 1.83, random search
2.00; Nesterov–Spokoiny in log coordinates (central differences, 4 directions per batch,
normalised steps) from 20 initial points 1.96 with step0 = 0.6 and 1.78 with step0 = 2.0,
from 200 initial points 1.70 (CMA-ES from 200: 1.81).  The cost is multimodal across the
random initial points, so a wide initial batch pays more than long runs, and large relative
steps that decay as 1/√(j+1) explore before they refine.  Log coordinates keep every
eigenvalue positive and make a step a relative change, so one step size serves weights that
span four decades; ``eig_upper`` and ``log_floor`` bound them to [1e-4, 1e4] (R ≥ 1e-2, the
floor below which the spec reports limit cycles).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any, Literal

from mpctune.errors import InvalidInputError
from mpctune.tuning.space import Block, Coordinates, MatrixSpace

Method = Literal["nesterov", "cmaes", "random"]
Difference = Literal["forward", "central"]
StepRule = Literal["plain", "normalised"]
StepDecay = Literal["sqrt", "constant"]


@dataclass(frozen=True)
class Preset:
    """Settings of one region's optimisation.

    Attributes
    ----------
    name : str
        Preset name, recorded in every result.
    method : {"nesterov", "cmaes", "random"}
        Optimiser run from each selected initial point.
    n_initial : int
        Random initial points evaluated (``random_weights``).
    n_restarts : int
        How many of the lowest-cost initial points are optimised (the paper: 1).
    iterations : int
        Iterations (CMA-ES: generations) per restart.
    mu : float
        Smoothing parameter μ of the random oracle, in optimisation coordinates.
    step0 : float
        Step ``h_j = step0/√(j + 1)`` (``step_decay="sqrt"``, the paper's rule (42) for
        non-smooth problems) or ``h_j = step0`` (``"constant"``, their rule for smooth
        convex ones, ``1/(4(n + 4)L)``); with ``step_rule="normalised"`` the step is taken
        along ``g/‖g‖_F``, so ``step0`` is a distance in coordinates.
    step_decay : {"sqrt", "constant"}
        See ``step0``.
    step_rule : {"plain", "normalised"}
        ``P ← π(P − h_j g)`` (the paper) or along the normalised oracle.
    difference : {"forward", "central"}
        Forward (the paper) or central differences in the oracle.
    directions : int
        Random directions per iteration, evaluated as one batch and averaged.
    coordinates : {"matrix", "log"}
        Optimisation coordinates (:class:`~mpctune.tuning.space.MatrixSpace`).
    d : float
        Eigenvalue floor of R (PD cone); P and Q are kept ⪰ 0.
    eig_upper : float
        Eigenvalue ceiling for all weights (``inf``: none).
    log_floor : float
        Smallest eigenvalue of P, Q reachable in log coordinates.
    include_default : bool
        Add ``Weights.default()`` to the initial batch, so the result is never worse than
        the default tuning under the objective.
    sigma0 : float
        CMA-ES initial step size (coordinates).
    """

    name: str
    method: Method = "nesterov"
    n_initial: int = 20
    n_restarts: int = 1
    iterations: int = 50
    mu: float = 1e-9
    step0: float = 1e-6
    step_decay: StepDecay = "sqrt"
    step_rule: StepRule = "plain"
    difference: Difference = "forward"
    directions: int = 1
    coordinates: Coordinates = "matrix"
    d: float = 1e-15
    eig_upper: float = math.inf
    log_floor: float = 1e-6
    include_default: bool = False
    sigma0: float = 0.5

    def __post_init__(self) -> None:
        if self.n_initial < 1 or self.n_restarts < 1 or self.iterations < 0:
            raise InvalidInputError("n_initial, n_restarts ≥ 1 and iterations ≥ 0 required")
        if self.n_restarts > self.n_initial + int(self.include_default):
            raise InvalidInputError("cannot optimise more restarts than initial points")
        if self.mu <= 0.0 or self.step0 <= 0.0 or self.d <= 0.0 or self.directions < 1:
            raise InvalidInputError("mu, step0, d must be positive and directions ≥ 1")

    @property
    def evaluations_per_iteration(self) -> int:
        """Closed-loop evaluations per iteration (current point included)."""
        if self.method != "nesterov":
            return self.directions
        probes = 2 * self.directions if self.difference == "central" else self.directions
        return probes + 1

    @property
    def evaluations(self) -> int:
        """Closed-loop evaluations for one region (default tuning, initial batch, restarts)."""
        # The start's cost comes from the initial batch; in the Nesterov method the final
        # iterate's evaluation takes the place of the first iteration's centre point.
        per_restart = self.iterations * self.evaluations_per_iteration
        return 1 + self.n_initial + self.n_restarts * per_restart

    def space(self) -> MatrixSpace:
        """The (P, Q, R) search space of this preset."""
        blocks = (
            Block(4, 0.0, self.eig_upper),
            Block(4, 0.0, self.eig_upper),
            Block(3, self.d, self.eig_upper),
        )
        return MatrixSpace(blocks, self.coordinates, self.log_floor)

    def with_overrides(self, **changes: Any) -> Preset:
        """A copy with some fields changed (e.g. ``n_initial``, ``iterations``).

        Raises
        ------
        InvalidInputError
            For a field a preset does not have (the message lists those it has), or a
            value the preset's own checks refuse.
        """
        fields = [f.name for f in dataclasses.fields(self) if f.init]
        unknown = sorted(set(changes) - set(fields))
        if unknown:
            raise InvalidInputError(
                f"unknown preset field(s) {unknown}; a preset has {', '.join(fields)}"
            )
        return dataclasses.replace(self, **changes)


PAPER = Preset(name="paper")

# Chosen by measurement (see docs in the module docstring): on the closed loop the cost is
# multimodal, so a wide initial batch pays more than long runs; steps are relative (log
# coordinates) and normalised, so they do not depend on the cost's scale.
DEFAULT = Preset(
    name="default",
    n_initial=200,
    n_restarts=2,
    iterations=20,
    mu=0.1,
    step0=2.0,
    step_rule="normalised",
    difference="central",
    directions=4,
    coordinates="log",
    d=1e-2,
    eig_upper=1e4,
    log_floor=1e-4,
    include_default=True,
)

# Baselines at the default preset's budget per restart.
CMAES = DEFAULT.with_overrides(name="cmaes", method="cmaes", directions=9, sigma0=0.5)
RANDOM = DEFAULT.with_overrides(name="random", method="random", directions=9)

PRESETS: dict[str, Preset] = {p.name: p for p in (PAPER, DEFAULT, CMAES, RANDOM)}


def get_preset(preset: str | Preset, **overrides: Any) -> Preset:
    """Look a preset up by name (or pass one through) and apply field overrides.

    Raises
    ------
    InvalidInputError
        For an unknown name.
    """
    if isinstance(preset, str):
        if preset not in PRESETS:
            raise InvalidInputError(f"unknown preset {preset!r}; known: {sorted(PRESETS)}")
        preset = PRESETS[preset]
    return preset.with_overrides(**overrides) if overrides else preset
