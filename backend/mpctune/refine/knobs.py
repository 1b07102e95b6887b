"""The few calibration knobs a bench refinement moves, and its trust region.

Ten bench runs cannot identify 26 weights, and what the twin gets wrong is mostly *how
aggressive* a controller may be on the engine (delays and actuator dynamics the 4-state model
lacks) and how it trades boost against EGR.  A refinement therefore moves four knobs about
the offline solution W₀ = (P₀, Q₀, R₀), each a log factor:

``a[0]`` (``input_weight``)
    R = e^{a₀}·R₀: larger is calmer (the overall scale of the cost does not change the MPC,
    so this knob is its aggressiveness);
``a[1]`` (``terminal_weight``)
    P = e^{a₁}·P₀;
``a[2]`` (``boost_vs_egr``)
    Q, P ← D Q D with D = diag(e^{a₂/2}, 1, 1, e^{−a₂/2}) over (p_im, p_em, W_c, F_egr):
    positive favours boost-pressure tracking, negative EGR-rate tracking;
``a[3]`` (``egr_valve_vs_vgt``)
    R ← E R E with E = diag(1, e^{a₃/2}, e^{−a₃/2}) over (u_th, u_egr, u_vgt): positive
    moves the EGR valve less and the VGT more.

Congruences keep P, Q ⪰ 0 and R ≻ 0.  The trust region is the box |a_i| ≤ ln(factor): no
knob moves a weight by more than ``factor`` from the offline solution.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from mpctune.errors import InvalidInputError
from mpctune.mpc import Weights

FloatArray = NDArray[np.float64]

KNOB_NAMES = ("input_weight", "terminal_weight", "boost_vs_egr", "egr_valve_vs_vgt")
N_KNOBS = len(KNOB_NAMES)


def _congruence(M: FloatArray, d: FloatArray) -> FloatArray:
    out = d[:, None] * M * d[None, :]
    return np.asarray(0.5 * (out + out.T), dtype=np.float64)


def apply_knobs(base: Weights, knobs: ArrayLike) -> Weights:
    """The weights of knob setting ``knobs`` (shape (4,), log factors) about ``base``.

    Examples
    --------
    >>> w = apply_knobs(Weights.default(), [math.log(2.0), 0.0, 0.0, 0.0])
    >>> float(w.R[0, 0]), float(w.Q[0, 0])
    (2.0, 1.0)
    """
    a = np.asarray(knobs, dtype=np.float64)
    if a.shape != (N_KNOBS,) or not np.all(np.isfinite(a)):
        raise InvalidInputError(f"knobs: need {N_KNOBS} finite log factors, got {a.tolist()}")
    d = np.array([math.exp(a[2] / 2), 1.0, 1.0, math.exp(-a[2] / 2)])
    e = np.array([1.0, math.exp(a[3] / 2), math.exp(-a[3] / 2)])
    return Weights(
        P=_congruence(math.exp(a[1]) * base.P, d),
        Q=_congruence(base.Q, d),
        R=_congruence(math.exp(a[0]) * base.R, e),
    )


@dataclass(frozen=True)
class TrustRegion:
    """The box |a_i| ≤ ln(factor) about the offline solution.

    Parameters
    ----------
    factor : float
        Largest factor (> 1) by which a knob may move a weight.
    """

    factor: float = 2.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.factor) and self.factor > 1.0):
            raise InvalidInputError(f"trust_factor: must be > 1, got {self.factor}")

    @property
    def radius(self) -> float:
        """ln(factor), the box's half width in every knob."""
        return math.log(self.factor)

    def contains(self, knobs: ArrayLike) -> bool:
        """Whether ``knobs`` lies in the box (to rounding)."""
        a = np.asarray(knobs, dtype=np.float64)
        return bool(a.shape == (N_KNOBS,) and np.all(np.abs(a) <= self.radius * (1 + 1e-9)))

    def candidates(self, rng: np.random.Generator, n: int, around: ArrayLike) -> FloatArray:
        """``n`` knob settings in the box: one-knob moves from ``around`` (both ways, at half
        and full radius, clipped to the box) then scrambled-Sobol points of the whole box."""
        from scipy.stats import qmc

        centre = np.asarray(around, dtype=np.float64)
        r = self.radius
        moves = [
            np.clip(centre + sign * step * r * np.eye(N_KNOBS)[i], -r, r)
            for i in range(N_KNOBS)
            for sign in (1.0, -1.0)
            for step in (0.5, 1.0)
        ]
        need = max(n - len(moves), 1)
        sobol = qmc.Sobol(N_KNOBS, scramble=True, seed=rng).random_base2(
            max(0, math.ceil(math.log2(need)))
        )[:need]
        points = np.vstack([*moves, (2 * sobol - 1) * self.radius])[:n]
        return np.asarray(points, dtype=np.float64)
