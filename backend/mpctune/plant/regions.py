"""The 12 operating regions of the switched-LTI MPC and the nearest-region rule.

Regions sit on the grid n_e ∈ {1000, 1400, 1800} rpm × u_δ ∈ {40, 80, 120, 160} mg/cycle,
indexed speed-major (index = 4·i_speed + i_fuel).  Each carries its reference r(θ), the
feedforward (x_r*, u_r*) and the zero-order-hold linear model at T_s = 20 ms in physical
deviation units.  The active region is the nearest grid point in (n_e/400 rpm, u_δ/40 mg);
ties go to the lower speed, then the lower fuel.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from mpctune.compilation import compile_notice
from mpctune.errors import InvalidInputError
from mpctune.plant.airpath4 import AirPath4
from mpctune.plant.envelope import check_theta
from mpctune.plant.ffsolve import feedforward
from mpctune.plant.linear import LinearModel, linearise
from mpctune.plant.parameters import FloatArray
from mpctune.plant.references import (
    REGION_FUELS,
    REGION_SPEEDS,
    ReferenceMap,
    default_reference_map,
)

SAMPLE_TIME = 0.02
"""MPC sample time T_s [s]."""
REGION_SCALE = np.array([400.0, 40.0])
"""Distance scale (n_e [rpm], u_δ [mg/cycle]) of the nearest-region rule."""
_TIE_TOL = 1e-12  # scaled squared distances closer than this count as a tie


@dataclass(frozen=True)
class Region:
    """One operating region of the switched MPC.

    Attributes
    ----------
    index : int
        0..11, speed-major.
    theta : ndarray, shape (2,)
        Grid point (n_e [rpm], u_δ [mg/cycle]).
    reference : ndarray, shape (2,)
        r = (p_im,ref [Pa], F_egr,ref [-]).
    x_ss : ndarray, shape (4,)
        Feedforward state x_r* (Pa, Pa, kg/s, -).
    u_ss : ndarray, shape (3,)
        Feedforward inputs u_r* [% open].
    model : LinearModel
        Discrete (Ts = :data:`SAMPLE_TIME`) deviation model about (x_ss, u_ss).
    continuous : LinearModel
        The continuous-time Jacobians the discrete model came from.
    """

    index: int
    theta: FloatArray
    reference: FloatArray
    x_ss: FloatArray
    u_ss: FloatArray
    model: LinearModel
    continuous: LinearModel


@dataclass(frozen=True)
class RegionSet:
    """The regions of a switched MPC with the nearest-region rule.

    Attributes
    ----------
    regions : tuple of Region
        Ordered by index.
    reference_map : ReferenceMap
        The map the references were taken from.
    """

    regions: tuple[Region, ...]
    reference_map: ReferenceMap

    def __len__(self) -> int:
        return len(self.regions)

    def __iter__(self) -> Iterator[Region]:
        return iter(self.regions)

    def __getitem__(self, index: int) -> Region:
        return self.regions[index]

    @property
    def thetas(self) -> FloatArray:
        """Grid points of all regions, shape (n_regions, 2)."""
        return np.array([r.theta for r in self.regions])

    def nearest_index(self, theta: object) -> int:
        """Index of the region nearest θ in (n_e/400, u_δ/40); ties → lower speed, fuel."""
        tv = check_theta(theta)
        d2 = np.sum(((self.thetas - tv) / REGION_SCALE) ** 2, axis=1)
        ties = np.flatnonzero(d2 <= d2.min() + _TIE_TOL)
        # Lexicographic (speed, fuel) order among the tied candidates.
        order = np.lexsort((self.thetas[ties, 1], self.thetas[ties, 0]))
        return int(self.regions[int(ties[order[0]])].index)

    def nearest(self, theta: object) -> Region:
        """The active :class:`Region` at θ (see :meth:`nearest_index`)."""
        return self.regions[self.nearest_index(theta)]


def region_thetas() -> FloatArray:
    """The 12 grid points (n_e [rpm], u_δ [mg/cycle]), speed-major, shape (12, 2)."""
    return np.array([(n, f) for n in REGION_SPEEDS for f in REGION_FUELS], dtype=np.float64)


def build_region(
    index: int,
    theta: object,
    reference: object,
    *,
    plant: AirPath4 | None = None,
    Ts: float = SAMPLE_TIME,
) -> Region:
    """Feedforward and linear model of one region at ``theta`` for ``reference``."""
    plant = AirPath4() if plant is None else plant
    ff = feedforward(reference, theta, plant=plant)
    cont = linearise(plant, ff.x, ff.u, ff.theta)
    return Region(
        index=index,
        theta=ff.theta,
        reference=ff.y.copy(),
        x_ss=ff.x,
        u_ss=ff.u,
        model=cont.discretise(Ts),
        continuous=cont,
    )


def build_regions(
    reference_map: ReferenceMap | None = None,
    *,
    plant: AirPath4 | None = None,
    Ts: float = SAMPLE_TIME,
) -> RegionSet:
    """The 12 regions for ``reference_map`` (default: the packaged map).

    Raises
    ------
    UnreachableReferenceError
        A region's reference cannot be produced within the input bounds.
    """
    ref_map = default_reference_map() if reference_map is None else reference_map
    if not isinstance(ref_map, ReferenceMap):
        raise InvalidInputError("reference_map must be a ReferenceMap")
    plant = AirPath4() if plant is None else plant
    regions = tuple(
        build_region(k, theta, ref_map.at(theta), plant=plant, Ts=Ts)
        for k, theta in enumerate(region_thetas())
    )
    return RegionSet(regions=regions, reference_map=ref_map)


@lru_cache(maxsize=1)
def default_regions() -> RegionSet:
    """The 12 regions of the default reference map and parameters (computed once).

    Examples
    --------
    >>> regions = default_regions()
    >>> regions.nearest([1200, 100]).index  # four-way tie → 1000 rpm, 80 mg
    1
    """
    with compile_notice():  # the first call in a fresh environment compiles the plant
        return build_regions()
