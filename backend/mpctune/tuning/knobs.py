"""Calibration knobs about a tuned set, and their trust region (used by the polish on the
engine stand-in, :mod:`mpctune.tuning.polish`, and by bench refinement, :mod:`mpctune.refine`).

Ten bench runs cannot identify 26 weights, and what the twin gets wrong is mostly how hard
each signal may be pushed on the engine (delays and actuator dynamics the 4-state model
lacks) and how the controller trades boost against EGR.  A refinement therefore moves eight
knobs about the offline solution W₀ = (P₀, Q₀, R₀), each a log factor — one per signal a
calibrator talks about, plus the terminal weight:

``a[0:4]`` (``q_p_im``, ``q_p_em``, ``q_w_c``, ``q_f_egr``)
    Q ← D Q₀ D with D = diag(e^{a₀/2}, …, e^{a₃/2}) over the states (p_im, p_em, W_c,
    F_egr): the weight on each state's tracking (its diagonal entry moves by e^{aᵢ});
``a[4:7]`` (``r_throttle``, ``r_egr_valve``, ``r_vgt``)
    R ← E R₀ E with E = diag(e^{a₄/2}, e^{a₅/2}, e^{a₆/2}) over the inputs (u_th, u_egr,
    u_vgt): how calmly each actuator moves (all three up: a calmer controller);
``a[7]`` (``terminal_scale``)
    P ← e^{a₇}·P₀.

Congruences keep P, Q ⪰ 0 and R ≻ 0, and an entry of Q or R moves by e^{(aᵢ+aⱼ)/2}, so in
the trust region — the box |a_i| ≤ ln(factor) — no weight moves by more than ``factor``
from the offline solution.  (Earlier versions had four knobs — R's scale, P's scale, a
boost-vs-EGR and a valve-vs-VGT balance; they span a subspace of these eight, and the twin
found half the reachable improvement in it.)
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from mpctune.errors import InvalidInputError
from mpctune.mpc import Weights

FloatArray = NDArray[np.float64]

KNOB_NAMES = (
    "q_p_im",
    "q_p_em",
    "q_w_c",
    "q_f_egr",
    "r_throttle",
    "r_egr_valve",
    "r_vgt",
    "terminal_scale",
)
N_KNOBS = len(KNOB_NAMES)


def _congruence(M: FloatArray, d: FloatArray) -> FloatArray:
    out = d[:, None] * M * d[None, :]
    return np.asarray(0.5 * (out + out.T), dtype=np.float64)


def apply_knobs(base: Weights, knobs: ArrayLike) -> Weights:
    """The weights of knob setting ``knobs`` (shape (8,), log factors) about ``base``.

    Examples
    --------
    >>> w = apply_knobs(Weights.default(), [0, 0, 0, math.log(2.0), 0, 0, 0, 0])
    >>> round(float(w.Q[3, 3]), 12), float(w.Q[0, 0]), float(w.R[0, 0])
    (2.0, 1.0, 1.0)
    """
    a = np.asarray(knobs, dtype=np.float64)
    if a.shape != (N_KNOBS,) or not np.all(np.isfinite(a)):
        raise InvalidInputError(f"knobs: need {N_KNOBS} finite log factors, got {a.tolist()}")
    return Weights(
        P=math.exp(a[7]) * base.P,
        Q=_congruence(base.Q, np.exp(a[0:4] / 2)),
        R=_congruence(base.R, np.exp(a[4:7] / 2)),
    )


def calmer(factor: float) -> FloatArray:
    """The knob setting that scales R by ``factor`` (every actuator moves more calmly)."""
    a = np.zeros(N_KNOBS)
    a[4:7] = math.log(factor)
    return a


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
        """``n`` knob settings in the box: half scrambled-Sobol points of the whole box, half
        of the box of half the radius about ``around`` (clipped to the box), so that the
        search both explores and refines about the incumbent."""
        from scipy.stats import qmc

        centre = np.asarray(around, dtype=np.float64)
        r = self.radius
        sobol = qmc.Sobol(N_KNOBS, scramble=True, seed=rng).random_base2(
            max(1, math.ceil(math.log2(max(n, 2))))
        )
        unit = 2 * sobol[:n] - 1
        n_local = n // 2
        local = np.clip(centre + 0.5 * r * unit[:n_local], -r, r)
        return np.asarray(np.vstack([local, r * unit[n_local:]]), dtype=np.float64)
