"""One region's MPC: configure → ``setup()`` → ``make_step(x)``."""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Literal, Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from mpctune.errors import InvalidInputError
from mpctune.mpc.condensed import CondensedQP, QPBounds, build_condensed_qp, qp_bounds
from mpctune.mpc.fastpath import (
    FAST_BOX,
    FAST_CYCLED,
    FAST_STATE_QP,
    FAST_UNCONSTRAINED,
    fast_qp_solve,
)
from mpctune.mpc.offsetfree import DisturbanceObserver, OffsetFree
from mpctune.mpc.osqp_qp import OsqpQP, OsqpSettings
from mpctune.mpc.scaling import INPUT_LOWER, INPUT_UPPER, SCALING, Scaling, StateBounds
from mpctune.mpc.scaling import spec_state_bounds as _spec_state_bounds
from mpctune.mpc.weights import Weights

FloatArray = NDArray[np.float64]
SolverName = Literal["auto", "osqp"]


class DiscreteModel(Protocol):
    """A discrete LTI model in physical deviation units (``x⁺ = A x + B u``)."""

    @property
    def A(self) -> FloatArray: ...  # noqa: N802 (control notation)

    @property
    def B(self) -> FloatArray: ...  # noqa: N802 (control notation)


class RegionLike(Protocol):
    """What the controller needs of a :class:`mpctune.plant.Region`."""

    @property
    def index(self) -> int: ...

    @property
    def x_ss(self) -> FloatArray: ...

    @property
    def u_ss(self) -> FloatArray: ...

    @property
    def model(self) -> DiscreteModel: ...


@dataclass
class QPStats:
    """Counts of how each sample's QP was solved.

    Attributes
    ----------
    n_solves : int
        QPs solved.
    n_unconstrained : int
        Unconstrained optimum feasible (exact closed form).
    n_box : int
        Exact box active-set solution (only input bounds bind).
    n_state_qp : int
        State bounds bind; solved exactly by the compiled dual active set (the hard QP was
        feasible with multipliers below the slack penalty, so it is the soft QP's optimum).
    n_osqp : int
        Solved by OSQP (the soft QP differs from the hard one, a cap was hit, or
        ``solver="osqp"``).
    n_osqp_inaccurate : int
        OSQP returned "solved inaccurate" (its solution was used).
    n_failed : int
        OSQP failed (max iterations, numerical trouble): the input-feasible fast-path
        solution was applied instead.
    n_cycled : int
        The box active set hit its iteration cap (then the dual active set or OSQP).
    active_set_iterations, osqp_iterations : int
        Totals.
    max_slack : float
        Largest state-bound slack of any OSQP solution (scaled units; > 0 means a state
        bound could not be met over the horizon).
    """

    n_solves: int = 0
    n_unconstrained: int = 0
    n_box: int = 0
    n_state_qp: int = 0
    n_osqp: int = 0
    n_osqp_inaccurate: int = 0
    n_failed: int = 0
    n_cycled: int = 0
    active_set_iterations: int = 0
    osqp_iterations: int = 0
    max_slack: float = 0.0

    def merge(self, other: QPStats) -> None:
        """Add ``other``'s counts into this one."""
        for key, value in asdict(other).items():
            if key == "max_slack":
                self.max_slack = max(self.max_slack, value)
            else:
                setattr(self, key, getattr(self, key) + value)

    def add_fast_path(
        self,
        *,
        n_unconstrained: int,
        n_box: int,
        active_set_iterations: int,
        n_state_qp: int = 0,
    ) -> None:
        """Count QPs that a compiled loop settled on the fast path."""
        self.n_solves += n_unconstrained + n_box + n_state_qp
        self.n_unconstrained += n_unconstrained
        self.n_box += n_box
        self.n_state_qp += n_state_qp
        self.active_set_iterations += active_set_iterations

    def to_dict(self) -> dict[str, float]:
        """JSON-ready counts."""
        return {k: float(v) if k == "max_slack" else int(v) for k, v in asdict(self).items()}


def _vector(value: ArrayLike, n: int, name: str) -> FloatArray:
    a = np.asarray(value, dtype=np.float64)
    if a.shape != (n,) or not np.all(np.isfinite(a)):
        raise InvalidInputError(f"{name} must be a finite ({n},) vector, got shape {a.shape}")
    return a


class RegionController:
    """Condensed-QP MPC of one operating region.

    Parameters
    ----------
    region : Region
        Supplies the discrete model (physical deviation units, Ts = 0.02 s) and the
        feedforward point (x_ss, u_ss) used when ``make_step`` gets no other.
    weights : Weights
    horizon : int, default 20
    solver : {"auto", "osqp"}
        ``"auto"``: exact fast path (closed form / box active set), OSQP only when state
        bounds bind; ``"osqp"``: OSQP on every sample (set up once, warm-started).
    scaling : Scaling, default SCALING
    state_bounds : StateBounds, optional
        Default: the spec's bounds (:func:`mpctune.mpc.scaling.spec_state_bounds`).
    osqp_settings : OsqpSettings, optional
    offset_free : OffsetFree, optional
        Estimate a constant state disturbance and steer to the target that tracks the
        reference despite it (:mod:`mpctune.mpc.offsetfree`); ``None`` (default) is the
        paper's controller, unchanged.

    Examples
    --------
    ``ctrl = RegionController(region, Weights.default()); ctrl.setup();
    u = ctrl.make_step(x)`` returns the actuator positions [% open] for the state x.
    """

    def __init__(
        self,
        region: RegionLike,
        weights: Weights,
        *,
        horizon: int = 20,
        solver: SolverName = "auto",
        scaling: Scaling = SCALING,
        state_bounds: StateBounds | None = None,
        osqp_settings: OsqpSettings | None = None,
        offset_free: OffsetFree | None = None,
    ) -> None:
        if solver not in ("auto", "osqp"):
            raise InvalidInputError(f"solver must be 'auto' or 'osqp', got {solver!r}")
        self.region = region
        self.weights = weights
        self.horizon = int(horizon)
        self.solver: SolverName = solver
        self.scaling = scaling
        self.state_bounds = state_bounds if state_bounds is not None else _spec_state_bounds()
        self.osqp_settings = osqp_settings
        #: ρ_l of the soft QP: the dual active set's result stands only below it.
        self.multiplier_cap = (osqp_settings or OsqpSettings()).slack_linear
        self.offset_free = offset_free
        self.observer: DisturbanceObserver | None = None
        self.stats = QPStats()
        self._qp: CondensedQP | None = None
        self._osqp: OsqpQP | None = None
        self._bounds_key: bytes = b""
        self._bounds: QPBounds | None = None
        self._U = np.zeros(0)

    @property
    def qp(self) -> CondensedQP:
        """The condensed QP (after :meth:`setup`)."""
        if self._qp is None:
            raise InvalidInputError("RegionController.setup() has not been called")
        return self._qp

    def setup(self) -> RegionController:
        """Build the QP (and OSQP's workspace for ``solver="osqp"``); returns ``self``."""
        A, B = self.scaling.scale_model(
            np.asarray(self.region.model.A, dtype=np.float64),
            np.asarray(self.region.model.B, dtype=np.float64),
        )
        self._qp = build_condensed_qp(
            A, B, self.weights, horizon=self.horizon, con_states=self.state_bounds.constrained
        )
        self._U = np.zeros(self._qp.n_u)
        self._warm = np.zeros(self._qp.n_u + 1, dtype=np.int64)
        if self.offset_free is not None:
            self.observer = DisturbanceObserver(
                A, B, self.scaling.state, self.scaling.input, self.offset_free
            )
        if self.solver == "osqp":
            self._osqp_workspace(self.bounds(self.region.x_ss, self.region.u_ss))
        return self

    def bounds(self, x_ref: FloatArray, u_ref: FloatArray) -> QPBounds:
        """QP bounds around (x_r*, u_r*), cached while the point does not change."""
        key = x_ref.tobytes() + u_ref.tobytes()
        if self._bounds is None or key != self._bounds_key:
            self._bounds = qp_bounds(
                x_ref,
                u_ref,
                horizon=self.horizon,
                scaling=self.scaling,
                state_bounds=self.state_bounds,
            )
            self._bounds_key = key
        return self._bounds

    def _osqp_workspace(self, bounds: QPBounds) -> OsqpQP:
        if self._osqp is None:
            self._osqp = OsqpQP(self.qp, bounds, self.osqp_settings)
        return self._osqp

    def solve_scaled(self, x0: FloatArray, bounds: QPBounds) -> FloatArray:
        """Optimal scaled input sequence ``U`` (N·nu,) for the scaled deviation state ``x0``."""
        qp, st = self.qp, self.stats
        st.n_solves += 1
        U = self._U
        if self.solver == "auto":
            status, iters = fast_qp_solve(
                x0, qp.gain, qp.state_gain, qp.H_inv, qp.Phi_c, qp.Gamma_c,
                bounds.u_lo, bounds.u_hi, bounds.x_lo, bounds.x_hi, U,
                self.multiplier_cap, qp.Gamma_c_H_inv, self._warm,
            )  # fmt: skip
            st.active_set_iterations += iters
            if status == FAST_UNCONSTRAINED:
                st.n_unconstrained += 1
                return U.copy()
            if status == FAST_BOX:
                st.n_box += 1
                return U.copy()
            if status == FAST_STATE_QP:
                st.n_state_qp += 1
                return U.copy()
            # FAST_STATE_BOUND or FAST_CYCLED: U holds an input-feasible fallback.
            st.n_cycled += int(status == FAST_CYCLED)
        return self._solve_osqp(x0, bounds, U)

    def _solve_osqp(self, x0: FloatArray, bounds: QPBounds, fallback: FloatArray) -> FloatArray:
        st = self.stats
        sol = self._osqp_workspace(bounds).solve(x0, bounds)
        st.n_osqp += 1
        st.osqp_iterations += sol.iterations
        if not sol.usable:
            st.n_failed += 1
            if self.solver == "osqp":
                # No fast-path result to fall back on: clip the unconstrained optimum.
                fallback = np.clip(self.qp.gain @ x0, bounds.u_lo, bounds.u_hi)
            return fallback.copy()
        st.n_osqp_inaccurate += int(not sol.accurate)
        st.max_slack = max(st.max_slack, sol.slack_max)
        return np.clip(sol.U, bounds.u_lo, bounds.u_hi)

    def make_step(
        self,
        x_mpc: ArrayLike,
        *,
        x_ref: ArrayLike | None = None,
        u_ref: ArrayLike | None = None,
    ) -> FloatArray:
        """One MPC sample.

        Parameters
        ----------
        x_mpc : array_like, shape (4,)
            Measured state (p_im [Pa], p_em [Pa], W_c [kg/s], F_egr [-]).
        x_ref, u_ref : array_like, shapes (4,), (3,), optional
            Feedforward point (x_r*, u_r*); default the region's (x_ss, u_ss).

        Returns
        -------
        ndarray, shape (3,)
            Actuator command u_r* + s_u ũ_0 [% open], clipped to the actuator bounds.
        """
        x = _vector(x_mpc, 4, "x_mpc")
        xr = self.region.x_ss if x_ref is None else _vector(x_ref, 4, "x_ref")
        ur = self.region.u_ss if u_ref is None else _vector(u_ref, 3, "u_ref")
        xr = np.asarray(xr, dtype=np.float64)
        ur = np.asarray(ur, dtype=np.float64)
        if self.observer is not None:
            x, xr, ur = self.observer.point(x, xr, ur)
        bounds = self.bounds(xr, ur)
        x0 = (x - xr) / self.scaling.state
        U = self.solve_scaled(x0, bounds)
        u = np.clip(ur + self.scaling.input * U[:3], INPUT_LOWER, INPUT_UPPER)
        if self.observer is not None:
            self.observer.applied(u)
        return u
