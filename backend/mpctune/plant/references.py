"""The reference map r(θ) = (p_im,ref, F_egr,ref): data on an (n_e, u_δ) grid, bilinear.

The packaged default (``data/reference-map.json``) holds the steady-state outputs at the
nominal inputs u_nom(θ) on the dense envelope grid (21 × 21) with the region grid lines
added, so every default reference is reachable and, at the 12 region points, exact.  Users
override it with any table of their own (:meth:`ReferenceMap.load`, or the constructor).
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from functools import lru_cache
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
from numba import njit

from mpctune.errors import InvalidInputError
from mpctune.plant.airpath4 import AirPath4
from mpctune.plant.envelope import FUEL_RANGE, SPEED_RANGE, check_theta
from mpctune.plant.nominal import u_nominal
from mpctune.plant.parameters import FloatArray
from mpctune.plant.steady import steady_state

REGION_SPEEDS: tuple[float, ...] = (1000.0, 1400.0, 1800.0)
"""Engine speeds n_e [rpm] of the 12-region grid."""
REGION_FUELS: tuple[float, ...] = (40.0, 80.0, 120.0, 160.0)
"""Fuel levels u_δ [mg/cycle] of the 12-region grid."""


@njit(cache=True)
def bilinear_weights(
    grid_a: FloatArray, grid_b: FloatArray, a: float, b: float
) -> tuple[int, int, float, float]:
    """Cell (i, j) and fractions (s, t) of point (a, b) on a rectilinear grid, clamped.

    Compiled, so that Python callers and compiled closed loops share one definition.
    """
    a = min(max(a, grid_a[0]), grid_a[-1])
    b = min(max(b, grid_b[0]), grid_b[-1])
    i = min(max(int(np.searchsorted(grid_a, a, side="right")) - 1, 0), grid_a.size - 2)
    j = min(max(int(np.searchsorted(grid_b, b, side="right")) - 1, 0), grid_b.size - 2)
    s = (a - grid_a[i]) / (grid_a[i + 1] - grid_a[i])
    t = (b - grid_b[j]) / (grid_b[j + 1] - grid_b[j])
    return i, j, float(s), float(t)


def bilinear(table: FloatArray, i: int, j: int, s: float, t: float) -> FloatArray:
    """Interpolate ``table`` (m, n, ...) in cell (i, j) at fractions (s, t); shape (...)."""
    value: FloatArray = (
        (1 - s) * (1 - t) * table[i, j]
        + s * (1 - t) * table[i + 1, j]
        + (1 - s) * t * table[i, j + 1]
        + s * t * table[i + 1, j + 1]
    )
    return value


def dense_grid(n_speed: int = 21, n_fuel: int = 21) -> tuple[FloatArray, FloatArray]:
    """Evenly spaced (n_e, u_δ) grid over the validated envelope with the region lines added.

    Returns
    -------
    n_e : ndarray, shape (n_speed + k,)
        [rpm], sorted; ``k`` ≤ 3 region speeds not already on the even grid.
    u_delta : ndarray, shape (n_fuel + l,)
        [mg/cycle], sorted.
    """
    if n_speed < 2 or n_fuel < 2:
        raise InvalidInputError(f"a grid needs at least 2 × 2 points, got {n_speed} × {n_fuel}")
    speeds = np.union1d(np.linspace(*SPEED_RANGE, n_speed), REGION_SPEEDS)
    fuels = np.union1d(np.linspace(*FUEL_RANGE, n_fuel), REGION_FUELS)
    return speeds, fuels


@dataclass(frozen=True)
class ReferenceMap:
    """References (p_im,ref [Pa], F_egr,ref [-]) tabulated on an (n_e, u_δ) grid.

    Attributes
    ----------
    n_e : ndarray, shape (m,)
        Strictly increasing engine speeds [rpm].
    u_delta : ndarray, shape (n,)
        Strictly increasing fuel levels [mg/cycle].
    p_im : ndarray, shape (m, n)
        Boost references [Pa].
    F_egr : ndarray, shape (m, n)
        EGR-rate references [-].
    """

    n_e: FloatArray
    u_delta: FloatArray
    p_im: FloatArray
    F_egr: FloatArray

    def __post_init__(self) -> None:
        m, n = self.n_e.size, self.u_delta.size
        if m < 2 or n < 2 or self.p_im.shape != (m, n) or self.F_egr.shape != (m, n):
            raise InvalidInputError(
                f"reference map needs grids of ≥ 2 points and tables of shape ({m}, {n})"
            )
        for name, grid in (("n_e", self.n_e), ("u_delta", self.u_delta)):
            if not np.all(np.diff(grid) > 0):
                raise InvalidInputError(f"reference-map grid {name} must be strictly increasing")
        if not (np.all(np.isfinite(self.p_im)) and np.all(np.isfinite(self.F_egr))):
            raise InvalidInputError("reference-map tables must be finite")

    def at(self, theta: object) -> FloatArray:
        """Reference r(θ) = (p_im [Pa], F_egr [-]) by bilinear interpolation, shape (2,)."""
        tv = check_theta(theta)
        i, j, s, t = bilinear_weights(self.n_e, self.u_delta, float(tv[0]), float(tv[1]))
        table = np.stack([self.p_im, self.F_egr], axis=-1)
        return bilinear(table, i, j, s, t)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form (lists; p_im in Pa)."""
        return {
            "n_e_rpm": self.n_e.tolist(),
            "u_delta_mg": self.u_delta.tolist(),
            "p_im_Pa": self.p_im.tolist(),
            "F_egr": self.F_egr.tolist(),
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> ReferenceMap:
        """Inverse of :meth:`to_dict`; raises InvalidInputError on a malformed table."""
        try:
            return cls(
                np.asarray(data["n_e_rpm"], dtype=np.float64),
                np.asarray(data["u_delta_mg"], dtype=np.float64),
                np.asarray(data["p_im_Pa"], dtype=np.float64),
                np.asarray(data["F_egr"], dtype=np.float64),
            )
        except (KeyError, TypeError, ValueError) as exc:
            raise InvalidInputError(f"malformed reference map: {exc}") from exc

    def save(self, path: str | Path) -> None:
        """Write the map as JSON."""
        Path(path).write_text(json.dumps(self.to_dict(), indent=1), encoding="utf-8")

    @classmethod
    def load(cls, path: str | Path) -> ReferenceMap:
        """Read a map written by :meth:`save` (or by hand in the same layout)."""
        return cls.from_dict(json.loads(Path(path).read_text(encoding="utf-8")))

    def fingerprint(self) -> str:
        """SHA-256 hex digest of grids and tables (a cache key)."""
        digest = hashlib.sha256()
        for arr in (self.n_e, self.u_delta, self.p_im, self.F_egr):
            digest.update(np.ascontiguousarray(arr, dtype=np.float64).tobytes())
        return digest.hexdigest()


def nominal_reference_map(
    n_e: FloatArray | None = None,
    u_delta: FloatArray | None = None,
    *,
    plant: AirPath4 | None = None,
) -> ReferenceMap:
    """Steady-state outputs at u_nom(θ) on a grid (default :func:`dense_grid`).

    This regenerates the packaged default; it takes a few seconds (one steady state per
    grid point).
    """
    plant = AirPath4() if plant is None else plant
    if n_e is None or u_delta is None:
        n_e, u_delta = dense_grid()
    p_im = np.empty((n_e.size, u_delta.size))
    f_egr = np.empty_like(p_im)
    for i, speed in enumerate(n_e):
        for j, fuel in enumerate(u_delta):
            ss = steady_state(plant, u_nominal((speed, fuel)), (speed, fuel))
            p_im[i, j], f_egr[i, j] = ss.y
    return ReferenceMap(np.asarray(n_e, float), np.asarray(u_delta, float), p_im, f_egr)


@lru_cache(maxsize=1)
def default_reference_map() -> ReferenceMap:
    """The packaged default reference map (steady state at nominal inputs)."""
    text = (
        resources.files("mpctune.plant")
        .joinpath("data/reference-map.json")
        .read_text(encoding="utf-8")
    )
    return ReferenceMap.from_dict(json.loads(text))
