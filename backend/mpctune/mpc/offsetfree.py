"""Offset-free MPC: output-disturbance model, steady-state Kalman filter, shifted target.

The paper's MPC regulates the scaled deviation x̃ = (x − x_r*)/s_x to zero around the
feedforward point (x_r*, u_r*) of the design model.  On a plant that is not the design model
that point is not an equilibrium, and the loop settles with an offset.  The standard remedy
(Pannocchia & Rawlings 2003; Maeder, Borrelli & Morari 2009) augments the prediction model
with a constant disturbance, estimates state and disturbance with an observer, and steers to
the steady state that tracks the reference *with* the estimated disturbance.

Model (scaled coordinates), with a disturbance on each of the four measured states:

    x̃⁺ = A x̃ + B ũ,      d⁺ = d,      z = x̃ + d      (z: the measured MPC state).

As many disturbances as measurements (Pannocchia & Rawlings' condition n_d = n_y): with
fewer, the estimator can rest with a non-zero innovation and leave an offset.  The pair is
detectable (I − A invertible), so the steady-state Kalman gain L of the augmented system
exists; it is computed from the discrete
Riccati equation with measurement noise I and process noise ``state_noise``·I on x̃ and
``disturbance_noise``·I on d.  Each sample predicts with the last applied input, corrects
with the measurement, and the MPC works from the *estimate* x̂ (not the raw measurement)
around the target (x̃_s, ũ_s):

    x̃_s = A x̃_s + B ũ_s,      C x̃_s = −C d̂      (C: the rows p_im, F_egr),

two outputs, three inputs: of its solutions the one with the smallest ‖ũ_s‖ (the spec's
feedforward rule, in the same 10 % units), a linear map of d̂.  The controller works around
the shifted point (x_r* + s_x x̃_s, u_r* + s_u ũ_s), so the QP, its bounds and its fast path
are the paper's.  At a steady state the innovation is zero and x̂ = x̃_s (the closed loop on
the model converges), so the measured outputs equal C x̂ + C d̂ = 0: no offset, whatever the
constant mismatch the actuators can absorb.  The disturbance update is skipped when the
target it implies needs inputs beyond the actuator bounds (anti-windup).

Why this observer: on the higher-fidelity plant the measured EGR rate is the instantaneous
flow ratio behind a 65 ms actuator delay, while the design model's is a manifold state.  A
controller fed the raw measurement oscillates or chatters there with the default weights
in 2 of 12 regions (4 with R = 0.3 I); fed the filtered estimate (state noise 0.01,
disturbance noise 0.01) in none.  Two simpler estimates were tried and rejected: a state
disturbance from the one-step prediction error (it feeds the delayed actuator's prediction
errors back through the target and destabilised 7 of 12 regions) and an integral of the
tracking error (it winds up during the step itself: 5–30 % overshoot).

What it costs (``bench/offset_free.py``, default weights, median over the 12 regions of the
``balanced`` calibrator's hidden cost): on a design model with perturbed parameters
(``airpath4-lag-slow``, large steady offsets) 61.9 without and 1.95 with it; on the design
model itself 1.07 and 1.32 (the large region-0 step's linearisation error enters d̂ and the
near-singular throttle direction of the target turns it into a throttle excursion); on the
higher-fidelity plant, whose turbo is slower than the design model's but whose offsets are
small, 6.44 and 8.55 (the estimate reads the lagging plant as a disturbance and overshoots).
No variance pair tried (state 0.01–1, disturbance 0.001–0.01) wins on all three: a slower
disturbance estimate helps the higher-fidelity plant and leaves the perturbed model's
offsets.  Hence it is an option, off by default, for plants known to sit off the design
model's equilibria.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from functools import lru_cache
from typing import Any

import numpy as np
from numba import njit
from numpy.typing import NDArray
from scipy import linalg

from mpctune.errors import InvalidInputError
from mpctune.mpc.scaling import INPUT_LOWER, INPUT_UPPER

FloatArray = NDArray[np.float64]

#: Rows of the MPC state that are the tracked outputs (p_im, F_egr).
OUTPUT_STATES = (0, 3)
#: Default process-noise variances (scaled units², measurement noise 1): module docstring.
DEFAULT_STATE_NOISE = 0.01
DEFAULT_DISTURBANCE_NOISE = 0.01


@dataclass(frozen=True)
class OffsetFree:
    """The offset-free option of a controller: the Kalman filter's noise variances.

    Parameters
    ----------
    state_noise : float
        Process-noise variance of the scaled states, relative to a unit measurement noise:
        larger trusts the measurement more (faster, noisier).
    disturbance_noise : float
        Process-noise variance of the output disturbances: larger removes offsets faster.
    """

    state_noise: float = DEFAULT_STATE_NOISE
    disturbance_noise: float = DEFAULT_DISTURBANCE_NOISE

    def __post_init__(self) -> None:
        for name in ("state_noise", "disturbance_noise"):
            value = getattr(self, name)
            if not (np.isfinite(value) and 1e-8 <= value <= 1e4):
                raise InvalidInputError(f"offset-free {name} must be in [1e-8, 1e4], got {value}")

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form."""
        return {"state_noise": self.state_noise, "disturbance_noise": self.disturbance_noise}

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> OffsetFree:
        """Inverse of :meth:`to_dict`."""
        extra = set(data) - {"state_noise", "disturbance_noise"}
        if extra:
            raise InvalidInputError(f"unknown offset-free field(s): {sorted(extra)}")
        try:
            return cls(
                state_noise=float(data.get("state_noise", DEFAULT_STATE_NOISE)),
                disturbance_noise=float(data.get("disturbance_noise", DEFAULT_DISTURBANCE_NOISE)),
            )
        except (TypeError, ValueError) as exc:
            raise InvalidInputError(f"malformed offset-free option: {exc}") from exc


@dataclass(frozen=True, eq=False)
class OffsetFreeDesign:
    """The matrices of one region's offset-free controller (scaled coordinates).

    Attributes
    ----------
    A : ndarray, shape (4, 4)
    B : ndarray, shape (4, 3)
        The prediction model.
    L : ndarray, shape (8, 4)
        Steady-state Kalman gain of the augmented state (x̃, d) from the measured x̃.
    M_x : ndarray, shape (4, 4)
        Target x̃_s = M_x d̂.
    M_u : ndarray, shape (3, 4)
        Target ũ_s = M_u d̂.
    """

    A: FloatArray
    B: FloatArray
    L: FloatArray
    M_x: FloatArray
    M_u: FloatArray


def _disturbance_input(A: FloatArray, B: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Minimum-input target maps (M_x, M_u) of the output disturbance."""
    I_A = np.eye(4) - A
    if np.linalg.cond(I_A) > 1e12:
        raise InvalidInputError("offset-free target: the model has an integrator (I − A singular)")
    inv = np.linalg.inv(I_A)
    G = inv[list(OUTPUT_STATES)] @ B  # steady-state gain inputs -> outputs, (2, 3)
    if np.linalg.matrix_rank(G, tol=1e-9 * max(1.0, float(np.abs(G).max()))) < 2:
        raise InvalidInputError("offset-free target: the outputs cannot be held by the inputs")
    # ũ_s = −G⁺ C d: the smallest inputs with C x̃_s = −C d (other rows of d do not matter)
    M_u = -np.linalg.pinv(G) @ np.eye(4)[list(OUTPUT_STATES)]
    return inv @ B @ M_u, M_u


def offset_free_design(A: FloatArray, B: FloatArray, option: OffsetFree) -> OffsetFreeDesign:
    """Kalman gain and target maps of the offset-free controller (module docstring).

    Parameters
    ----------
    A : ndarray, shape (4, 4)
        Scaled discrete state matrix (``Scaling.scale_model``).
    B : ndarray, shape (4, 3)
        Scaled discrete input matrix.
    option : OffsetFree

    Returns
    -------
    OffsetFreeDesign

    Raises
    ------
    InvalidInputError
        When the model has an integrator (I − A singular) or its steady-state gain to the
        outputs has rank below 2 (the outputs cannot be held by the inputs).

    Examples
    --------
    >>> A = 0.9 * np.eye(4); B = np.zeros((4, 3)); B[0, 0] = B[3, 1] = B[1, 2] = 0.1
    >>> t = offset_free_design(A, B, OffsetFree())
    >>> d = np.array([0.1, 0.5, 0.0, -0.2])
    >>> xs = t.M_x @ d; us = t.M_u @ d
    >>> bool(np.allclose(xs, A @ xs + B @ us)), bool(np.allclose(xs[[0, 3]], -d[[0, 3]]))
    (True, True)
    """
    A = np.ascontiguousarray(A, dtype=np.float64)
    B = np.ascontiguousarray(B, dtype=np.float64)
    if A.shape != (4, 4) or B.shape != (4, 3):
        raise InvalidInputError(f"need A (4, 4) and B (4, 3), got {A.shape} and {B.shape}")
    # The Riccati solve costs ~20 ms, four closed-loop step responses: one per model.
    return _design_cached(A.tobytes(), B.tobytes(), option)


@lru_cache(maxsize=256)
def _design_cached(a: bytes, b: bytes, option: OffsetFree) -> OffsetFreeDesign:
    A = np.frombuffer(a, dtype=np.float64).reshape(4, 4)
    B = np.frombuffer(b, dtype=np.float64).reshape(4, 3)
    M_x, M_u = _disturbance_input(A, B)
    A_aug = np.block([[A, np.zeros((4, 4))], [np.zeros((4, 4)), np.eye(4)]])
    C_aug = np.hstack([np.eye(4), np.eye(4)])
    W = np.diag([option.state_noise] * 4 + [option.disturbance_noise] * 4)
    P = linalg.solve_discrete_are(A_aug.T, C_aug.T, W, np.eye(4))
    L = P @ C_aug.T @ np.linalg.inv(C_aug @ P @ C_aug.T + np.eye(4))
    design = OffsetFreeDesign(
        A=np.array(A),
        B=np.array(B),
        L=np.ascontiguousarray(L),
        M_x=np.ascontiguousarray(M_x),
        M_u=np.ascontiguousarray(M_u),
    )
    for m in (design.A, design.B, design.L, design.M_x, design.M_u):
        m.setflags(write=False)  # shared by every controller of the same model
    return design


@njit(cache=True)
def estimate_step(
    x: FloatArray,
    u_prev: FloatArray,
    has_prev: bool,
    x_ref: FloatArray,
    u_ref: FloatArray,
    s_x: FloatArray,
    s_u: FloatArray,
    A: FloatArray,
    B: FloatArray,
    L: FloatArray,
    M_x: FloatArray,
    M_u: FloatArray,
    est: FloatArray,
    x_hat_out: FloatArray,
    x_ref_out: FloatArray,
    u_ref_out: FloatArray,
) -> None:
    """One sample of the offset-free observer and target (compiled).

    Parameters
    ----------
    x : ndarray, shape (4,)
        Measured MPC state now (physical units).
    u_prev : ndarray, shape (3,)
        Input applied over the last sample [% open].
    has_prev : bool
        False at the first sample: the estimate starts at the measurement, d̂ = 0.
    x_ref, u_ref : ndarray, shapes (4,), (3,)
        The feedforward point (x_r*, u_r*) now.
    s_x, s_u : ndarray
        State and input scales.
    A, B, L, M_x, M_u : ndarray
        The active region's :class:`OffsetFreeDesign`.
    est : ndarray, shape (8,)
        In/out: the estimate (x̂ in physical units (4,), d̂ scaled (4,)).
    x_hat_out : ndarray, shape (4,)
        Written: x̂ [physical], the state the MPC starts from.
    x_ref_out, u_ref_out : ndarray, shapes (4,), (3,)
        Written: the shifted feedforward point (physical units).
    """
    z = np.empty(8)
    if has_prev:
        for i in range(4):
            s = 0.0
            for j in range(4):
                s += A[i, j] * (est[j] - x_ref[j]) / s_x[j]
            for j in range(3):
                s += B[i, j] * (u_prev[j] - u_ref[j]) / s_u[j]
            z[i] = s
            z[4 + i] = est[4 + i]
    else:
        for i in range(4):
            z[i] = (x[i] - x_ref[i]) / s_x[i]
            z[4 + i] = 0.0
    nu = np.empty(4)
    for i in range(4):
        nu[i] = (x[i] - x_ref[i]) / s_x[i] - z[i] - z[4 + i]
    d_prior = z[4:].copy()
    for i in range(8):
        for j in range(4):
            z[i] += L[i, j] * nu[j]
    d = z[4:]
    if not _target_inputs(u_ref, s_u, M_u, d, u_ref_out):
        # Anti-windup: a target the actuators cannot reach would only wind d̂ up.
        d[:] = d_prior
        _target_inputs(u_ref, s_u, M_u, d, u_ref_out)
    for i in range(4):
        s = 0.0
        for j in range(4):
            s += M_x[i, j] * d[j]
        x_ref_out[i] = x_ref[i] + s_x[i] * s
        x_hat_out[i] = x_ref[i] + s_x[i] * z[i]
        est[i] = x_hat_out[i]
        est[4 + i] = d[i]


@njit(cache=True)
def _target_inputs(
    u_ref: FloatArray, s_u: FloatArray, M_u: FloatArray, d: FloatArray, u_ref_out: FloatArray
) -> bool:
    """Write u_r* + s_u M_u d; whether it lies within the actuator bounds."""
    inside = True
    for i in range(3):
        s = 0.0
        for j in range(4):
            s += M_u[i, j] * d[j]
        u_ref_out[i] = u_ref[i] + s_u[i] * s
        inside = inside and INPUT_LOWER[i] <= u_ref_out[i] <= INPUT_UPPER[i]
    return inside


class DisturbanceObserver:
    """Stateful offset-free observer of one controller (the Python loop's counterpart of
    :func:`estimate_step`, same arithmetic).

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
        self.design = offset_free_design(A, B, option)
        self.s_x = np.ascontiguousarray(scale_x, dtype=np.float64)
        self.s_u = np.ascontiguousarray(scale_u, dtype=np.float64)
        self.reset()

    def reset(self) -> None:
        """Forget the estimate and the last input."""
        self.estimate = np.zeros(8)
        self._u_prev = np.zeros(3)
        self._has_prev = False

    @property
    def d(self) -> FloatArray:
        """The disturbance estimate d̂ (scaled, (4,))."""
        return self.estimate[4:].copy()

    def take_over(self, other: DisturbanceObserver) -> None:
        """Continue from ``other``'s estimate and last input (a region switch)."""
        self.estimate = other.estimate.copy()
        self._u_prev, self._has_prev = other._u_prev.copy(), other._has_prev

    def point(
        self, x: FloatArray, x_ref: FloatArray, u_ref: FloatArray
    ) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Update with the measurement ``x``; return (x̂, shifted x_ref, shifted u_ref)."""
        x_hat, x_out, u_out = np.empty(4), np.empty(4), np.empty(3)
        g = self.design
        estimate_step(
            np.ascontiguousarray(x, dtype=np.float64), self._u_prev, self._has_prev,
            np.ascontiguousarray(x_ref, dtype=np.float64),
            np.ascontiguousarray(u_ref, dtype=np.float64), self.s_x, self.s_u,
            g.A, g.B, g.L, g.M_x, g.M_u, self.estimate, x_hat, x_out, u_out,
        )  # fmt: skip
        return x_hat, x_out, u_out

    def applied(self, u: FloatArray) -> None:
        """Record the input applied after the last :meth:`point` [% open]."""
        self._u_prev = np.array(u, dtype=np.float64)
        self._has_prev = True
