"""Offset-free MPC: a constant output disturbance, its observer and the shifted target.

The paper's MPC regulates the scaled deviation x̃ = (x − x_r*)/s_x to zero around the
feedforward point (x_r*, u_r*) of the design model.  On a plant that is not the design model
that point is not an equilibrium, and the loop settles with an offset.  The standard remedy
(Pannocchia & Rawlings 2003; Maeder, Borrelli & Morari 2009) augments the prediction model
with a constant disturbance, estimates it from the measurements, and steers to the steady
state that tracks the reference *with* that disturbance.

The disturbance here is the output disturbance of the two tracked outputs,

    x̃⁺ = A x̃ + B ũ,      y = C x̃ + d,      d⁺ = d      (scaled coordinates, d ∈ R²),

and the target (x̃_s, ũ_s) is the steady state whose model outputs cancel it,

    x̃_s = A x̃_s + B ũ_s,      C x̃_s = −d,

two outputs, three inputs: of its solutions the one with the smallest ‖ũ_s‖ (the spec's
feedforward rule, in the same 10 % units), a linear map of d.  The controller then works
around the shifted point (x_r* + s_x x̃_s, u_r* + s_u ũ_s), so the QP, its bounds and the fast
path are the paper's; without the option nothing moves.

All four MPC states are measured, so the estimate is driven by the tracking error itself,

    d_k = d_{k−1} + α·C x̃_k      (C x̃_k = (y_k − r)/s_y),

an integrating observer: d stops moving only when y = r, so a converging loop has no
offset in the tracked outputs whatever the constant mismatch the actuators can absorb.  It
integrates conditionally (anti-windup): an update whose target inputs would leave the
actuator bounds is not taken.  A state-disturbance
estimate from the one-step prediction error (also standard) was tried first and rejected:
on a plant with actuator delays the prediction error is correlated with the last input
move, and feeding it back through the target destabilised 7 of 12 regions on the
higher-fidelity plant even at α = 0.1.  α ∈ (0, 1] sets the integral action's speed; the
default 0.05 (a 0.4 s time constant) keeps the integral loop an order of magnitude slower
than the engine's 40–65 ms actuator delays.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from numba import njit
from numpy.typing import NDArray

from mpctune.errors import InvalidInputError
from mpctune.mpc.scaling import INPUT_LOWER, INPUT_UPPER

FloatArray = NDArray[np.float64]

#: Rows of the MPC state that are the tracked outputs (p_im, F_egr).
OUTPUT_STATES = (0, 3)
_OUTPUT_STATES = np.array(OUTPUT_STATES, dtype=np.int64)
#: Default observer gain: a 20-sample (0.4 s) integral time constant (module docstring).
DEFAULT_GAIN = 0.05


@dataclass(frozen=True)
class OffsetFree:
    """The offset-free option of a controller.

    Parameters
    ----------
    gain : float
        Observer gain α per sample, in (0, 1].
    """

    gain: float = DEFAULT_GAIN

    def __post_init__(self) -> None:
        if not (0.0 < self.gain <= 1.0) or not np.isfinite(self.gain):
            raise InvalidInputError(f"offset-free observer gain must be in (0, 1], got {self.gain}")

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form."""
        return {"gain": self.gain}

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> OffsetFree:
        """Inverse of :meth:`to_dict`."""
        extra = set(data) - {"gain"}
        if extra:
            raise InvalidInputError(f"unknown offset-free field(s): {sorted(extra)}")
        try:
            return cls(gain=float(data.get("gain", DEFAULT_GAIN)))
        except (TypeError, ValueError) as exc:
            raise InvalidInputError(f"malformed offset-free gain: {exc}") from exc


@dataclass(frozen=True, eq=False)
class DisturbanceTarget:
    """The linear maps from the output disturbance d (2,) to the target, scaled coordinates.

    Attributes
    ----------
    M_x : ndarray, shape (4, 2)
        x̃_s = M_x d.
    M_u : ndarray, shape (3, 2)
        ũ_s = M_u d.
    """

    M_x: FloatArray
    M_u: FloatArray


def disturbance_target(A: FloatArray, B: FloatArray) -> DisturbanceTarget:
    """Minimum-input target maps of the state-disturbance model (module docstring).

    Parameters
    ----------
    A : ndarray, shape (4, 4)
        Scaled discrete state matrix (``Scaling.scale_model``).
    B : ndarray, shape (4, 3)
        Scaled discrete input matrix.

    Returns
    -------
    DisturbanceTarget

    Raises
    ------
    InvalidInputError
        When the model has an integrator (I − A singular) or its steady-state gain to the
        outputs has rank below 2 (the outputs cannot be held by the inputs).

    Examples
    --------
    >>> A = 0.9 * np.eye(4); B = np.zeros((4, 3)); B[0, 0] = B[3, 1] = B[1, 2] = 0.1
    >>> t = disturbance_target(A, B)
    >>> d = np.array([0.1, -0.2])
    >>> xs = t.M_x @ d; us = t.M_u @ d
    >>> bool(np.allclose(xs, A @ xs + B @ us)), bool(np.allclose(xs[[0, 3]], -d))
    (True, True)
    """
    A = np.asarray(A, dtype=np.float64)
    B = np.asarray(B, dtype=np.float64)
    if A.shape != (4, 4) or B.shape != (4, 3):
        raise InvalidInputError(f"need A (4, 4) and B (4, 3), got {A.shape} and {B.shape}")
    I_A = np.eye(4) - A
    if np.linalg.cond(I_A) > 1e12:
        raise InvalidInputError("offset-free target: the model has an integrator (I − A singular)")
    inv = np.linalg.inv(I_A)
    C = np.eye(4)[list(OUTPUT_STATES)]
    G = C @ inv @ B  # steady-state gain inputs -> outputs, (2, 3)
    if np.linalg.matrix_rank(G, tol=1e-9 * max(1.0, float(np.abs(G).max()))) < 2:
        raise InvalidInputError("offset-free target: the outputs cannot be held by the inputs")
    M_u = -np.linalg.pinv(G)  # ũ_s = −G⁺ d: the smallest inputs with C x̃_s = −d
    M_x = inv @ B @ M_u
    return DisturbanceTarget(M_x=np.ascontiguousarray(M_x), M_u=np.ascontiguousarray(M_u))


@njit(cache=True)
def shifted_point(
    x: FloatArray,
    x_ref: FloatArray,
    u_ref: FloatArray,
    s_x: FloatArray,
    s_u: FloatArray,
    M_x: FloatArray,
    M_u: FloatArray,
    gain: float,
    d: FloatArray,
    x_ref_out: FloatArray,
    u_ref_out: FloatArray,
) -> None:
    """One sample of the offset-free controller's observer and target (compiled).

    Updates the output-disturbance estimate ``d`` (2,) in place from the tracking error,
    then writes the shifted feedforward point ``x_ref_out`` (4,) and ``u_ref_out`` (3,) in
    physical units.

    Parameters
    ----------
    x : ndarray, shape (4,)
        Measured MPC state now (physical units).
    x_ref, u_ref : ndarray, shapes (4,), (3,)
        The feedforward point (x_r*, u_r*) now; its output rows are the reference.
    s_x, s_u : ndarray
        State and input scales.
    M_x, M_u : ndarray, shapes (4, 2), (3, 2)
        The active region's :class:`DisturbanceTarget` maps.
    gain : float
        Observer gain α.
    """
    d_old0, d_old1 = d[0], d[1]
    for i in range(2):
        c = _OUTPUT_STATES[i]
        d[i] += gain * (x[c] - x_ref[c]) / s_x[c]
    if not _target_inputs(u_ref, s_u, M_u, d, u_ref_out):
        # Conditional integration (anti-windup): a target the actuators cannot reach would
        # only wind the estimate up; keep the last reachable one.
        d[0], d[1] = d_old0, d_old1
        _target_inputs(u_ref, s_u, M_u, d, u_ref_out)
    for i in range(4):
        s = 0.0
        for j in range(2):
            s += M_x[i, j] * d[j]
        x_ref_out[i] = x_ref[i] + s_x[i] * s


@njit(cache=True)
def _target_inputs(
    u_ref: FloatArray, s_u: FloatArray, M_u: FloatArray, d: FloatArray, u_ref_out: FloatArray
) -> bool:
    """Write u_r* + s_u M_u d; whether it lies within the actuator bounds."""
    inside = True
    for i in range(3):
        s = 0.0
        for j in range(2):
            s += M_u[i, j] * d[j]
        u_ref_out[i] = u_ref[i] + s_u[i] * s
        inside = inside and INPUT_LOWER[i] <= u_ref_out[i] <= INPUT_UPPER[i]
    return inside


class DisturbanceObserver:
    """Stateful offset-free observer of one controller (the Python loop's counterpart of
    :func:`shifted_point`, same arithmetic).

    Parameters
    ----------
    A, B : ndarray
        Scaled discrete model.
    scale_x, scale_u : ndarray, shapes (4,), (3,)
        State and input scales.
    option : OffsetFree
    """

    def __init__(
        self,
        A: FloatArray,
        B: FloatArray,
        scale_x: FloatArray,
        scale_u: FloatArray,
        option: OffsetFree,
    ) -> None:
        self.target = disturbance_target(A, B)
        self.s_x = np.ascontiguousarray(scale_x, dtype=np.float64)
        self.s_u = np.ascontiguousarray(scale_u, dtype=np.float64)
        self.gain = float(option.gain)
        self.d = np.zeros(2)

    def reset(self) -> None:
        """Forget the estimate."""
        self.d = np.zeros(2)

    def take_over(self, other: DisturbanceObserver) -> None:
        """Continue from ``other``'s estimate (a region switch)."""
        self.d = other.d.copy()

    def point(
        self, x: FloatArray, x_ref: FloatArray, u_ref: FloatArray
    ) -> tuple[FloatArray, FloatArray]:
        """Update with the measurement ``x`` and return the shifted (x_ref, u_ref)."""
        x_out, u_out = np.empty(4), np.empty(3)
        shifted_point(
            np.ascontiguousarray(x, dtype=np.float64),
            np.ascontiguousarray(x_ref, dtype=np.float64),
            np.ascontiguousarray(u_ref, dtype=np.float64),
            self.s_x, self.s_u, self.target.M_x, self.target.M_u, self.gain, self.d,
            x_out, u_out,
        )  # fmt: skip
        return x_out, u_out
