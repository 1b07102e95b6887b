"""Scaled deviation coordinates and the constraint sets of the MPC (spec values).

The MPC works in ``x̃ = (x − x_r*) / s_x`` and ``ũ = (u − u_r*) / s_u`` with the spec's
scales sized to the typical step: p_im and p_em / 10 kPa, W_c / 0.02 kg/s, F_egr / 0.03,
every input / 10 %.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from mpctune.errors import InvalidInputError
from mpctune.plant import INPUT_LOWER as _INPUT_LOWER
from mpctune.plant import INPUT_UPPER as _INPUT_UPPER
from mpctune.plant import load_parameters

FloatArray = NDArray[np.float64]


def _frozen(values: ArrayLike, n: int, name: str) -> FloatArray:
    a = np.array(values, dtype=np.float64)
    if a.shape != (n,):
        raise InvalidInputError(f"{name} must have shape ({n},), got {a.shape}")
    a.setflags(write=False)
    return a


@dataclass(frozen=True, eq=False)
class Scaling:
    """Per-coordinate scales of states and inputs.

    Parameters
    ----------
    state : array_like, shape (4,)
        Scales of (p_im [Pa], p_em [Pa], W_c [kg/s], F_egr [-]).
    input : array_like, shape (3,)
        Scales of (u_thr, u_egr, u_vgt) [% open].
    """

    state: FloatArray
    input: FloatArray

    def __post_init__(self) -> None:
        s = _frozen(self.state, 4, "state scale")
        u = _frozen(self.input, 3, "input scale")
        if np.any(s <= 0) or np.any(u <= 0):
            raise InvalidInputError("scales must be positive")
        object.__setattr__(self, "state", s)
        object.__setattr__(self, "input", u)

    def scale_model(self, A: FloatArray, B: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Map a discrete physical deviation model to scaled coordinates.

        Parameters
        ----------
        A : ndarray, shape (4, 4)
        B : ndarray, shape (4, 3)

        Returns
        -------
        (Ã, B̃) with ``Ã = S_x⁻¹ A S_x`` and ``B̃ = S_x⁻¹ B S_u``.
        """
        sx, su = self.state, self.input
        return A * sx[None, :] / sx[:, None], B * su[None, :] / sx[:, None]


#: The spec's scaling: p /10 kPa, W_c /0.02 kg/s, F_egr /0.03, u /10 %.
SCALING = Scaling(state=np.array([1.0e4, 1.0e4, 0.02, 0.03]), input=np.array([10.0, 10.0, 10.0]))

# Actuator bounds of the spec [% open] for (throttle, EGR, VGT), owned by the plant.
INPUT_LOWER = np.ascontiguousarray(_INPUT_LOWER, dtype=np.float64)
INPUT_UPPER = np.ascontiguousarray(_INPUT_UPPER, dtype=np.float64)


@dataclass(frozen=True, eq=False)
class StateBounds:
    """Absolute (soft) state bounds of the MPC, ``±inf`` where a state is free.

    Parameters
    ----------
    lower, upper : array_like, shape (4,)
        Bounds on (p_im [Pa], p_em [Pa], W_c [kg/s], F_egr [-]).
    """

    lower: FloatArray
    upper: FloatArray

    def __post_init__(self) -> None:
        lo = _frozen(self.lower, 4, "lower state bound")
        hi = _frozen(self.upper, 4, "upper state bound")
        if np.any(lo > hi) or np.any(np.isnan(lo)) or np.any(np.isnan(hi)):
            raise InvalidInputError("state bounds need lower <= upper")
        object.__setattr__(self, "lower", lo)
        object.__setattr__(self, "upper", hi)

    @property
    def constrained(self) -> NDArray[np.int64]:
        """Indices of the states with at least one finite bound."""
        return np.flatnonzero(np.isfinite(self.lower) | np.isfinite(self.upper))

    @classmethod
    def unbounded(cls) -> StateBounds:
        """No state constraints at all."""
        return cls(np.full(4, -np.inf), np.full(4, np.inf))


def ambient_pressure() -> float:
    """Ambient pressure p_amb [Pa] of the packaged Wahlström–Eriksson parameter set."""
    return float(load_parameters().p_amb)


def spec_state_bounds(p_amb: float | None = None) -> StateBounds:
    """The spec's soft state bounds: p_im ≥ 0.5·p_amb, p_em ≤ 400 kPa, 0 ≤ F_egr ≤ 0.6.

    Parameters
    ----------
    p_amb : float, optional
        Ambient pressure [Pa]; default that of the packaged parameter set.
    """
    pa = ambient_pressure() if p_amb is None else float(p_amb)
    return StateBounds(
        lower=np.array([0.5 * pa, -np.inf, -np.inf, 0.0]),
        upper=np.array([np.inf, 400.0e3, np.inf, 0.6]),
    )
