"""Switched-LTI MPC: one :class:`RegionController` per region, chosen by the operating point."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from mpctune.errors import InvalidInputError
from mpctune.mpc.controller import QPStats, RegionController, RegionLike, SolverName
from mpctune.mpc.offsetfree import OffsetFree
from mpctune.mpc.weights import Weights

FloatArray = NDArray[np.float64]


class RegionSetLike(Protocol):
    """What the switched MPC needs of a :class:`mpctune.plant.RegionSet`."""

    @property
    def regions(self) -> Sequence[RegionLike]: ...

    def nearest(self, theta: FloatArray) -> RegionLike: ...


class FeedforwardMapLike(Protocol):
    """A dense feedforward map: ``at(θ) -> (x_r* (4,), u_r* (3,), r (2,))``."""

    def at(self, theta: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]: ...


class SwitchedMPC:
    """The switched MPC over all regions.

    At each sample the active region is the nearest grid point to the current θ (the
    region set's rule); its controller, with its own A, B and tuning, computes the input
    deviation around the feedforward point (x_r*, u_r*), which comes from the dense map at
    θ when one is given and from the region's grid point otherwise.  The command is
    clipped to the actuator bounds.

    Parameters
    ----------
    regions : RegionSet
    weights_by_region : mapping of region index to Weights, or sequence indexed by region
    feedforward_map : FeedforwardMap, optional
    horizon : int, default 20
    solver : {"auto", "osqp"}
    offset_free : OffsetFree, optional
        Offset-free controllers; the disturbance estimate carries over a region switch.

    Attributes
    ----------
    active_index : int
        Index of the region used at the last sample (−1 before the first).
    reference : ndarray, shape (2,)
        The output reference r(θ) at the last sample.
    """

    def __init__(
        self,
        regions: RegionSetLike,
        weights_by_region: Mapping[int, Weights] | Sequence[Weights],
        *,
        feedforward_map: FeedforwardMapLike | None = None,
        horizon: int = 20,
        solver: SolverName = "auto",
        offset_free: OffsetFree | None = None,
    ) -> None:
        self.regions = regions
        self.feedforward_map = feedforward_map
        self.controllers: dict[int, RegionController] = {}
        for region in regions.regions:
            idx = int(region.index)
            try:
                w = weights_by_region[idx]
            except (KeyError, IndexError) as exc:
                raise InvalidInputError(f"no weights for region {idx}") from exc
            self.controllers[idx] = RegionController(
                region, w, horizon=horizon, solver=solver, offset_free=offset_free
            )
        self.active_index = -1
        self.reference = np.full(2, np.nan)
        self._ready = False

    def setup(self) -> SwitchedMPC:
        """Set every region's controller up; returns ``self``."""
        for ctrl in self.controllers.values():
            ctrl.setup()
        self._ready = True
        return self

    def make_step(self, x: ArrayLike, theta: ArrayLike) -> FloatArray:
        """One sample: the active region's MPC command [% open], shape (3,).

        Parameters
        ----------
        x : array_like, shape (4,)
            Measured state (physical units).
        theta : array_like, shape (2,)
            Current operating point (n_e [rpm], u_δ [mg/cycle]).
        """
        if not self._ready:
            self.setup()
        th = np.asarray(theta, dtype=np.float64)
        region = self.regions.nearest(th)
        ctrl = self.controllers[int(region.index)]
        previous = self.controllers.get(self.active_index)
        if previous is not ctrl and previous is not None and previous.observer is not None:
            assert ctrl.observer is not None  # all controllers share the option
            ctrl.observer.take_over(previous.observer)
        self.active_index = int(region.index)
        if self.feedforward_map is None:
            self.reference = np.asarray(getattr(region, "reference", self.reference))
            return ctrl.make_step(x)
        x_r, u_r, r = self.feedforward_map.at(th)
        self.reference = np.asarray(r, dtype=np.float64)
        return ctrl.make_step(x, x_ref=x_r, u_ref=u_r)

    @property
    def stats(self) -> QPStats:
        """QP statistics summed over the regions' controllers."""
        total = QPStats()
        for ctrl in self.controllers.values():
            total.merge(ctrl.stats)
        return total
