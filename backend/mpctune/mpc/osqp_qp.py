"""The soft-constrained condensed QP on OSQP: set up once, vector-updated, warm-started.

Variables ``z = (U, s)`` with one slack ``s ≥ 0`` per finite state-bound row; the cost adds
``ρ_q‖s‖² / 2 + ρ_l Σ s`` so the QP is always feasible (the input box alone is never empty)
and, the linear term being an exact penalty, the slack is zero whenever the hard bounds
can be met with multipliers below ρ_l.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import osqp
import scipy.sparse as sp
from numpy.typing import NDArray

from mpctune.errors import ConvergenceError
from mpctune.mpc.condensed import CondensedQP, QPBounds

FloatArray = NDArray[np.float64]

_SOLVED = int(osqp.SolverStatus.OSQP_SOLVED)
_SOLVED_INACCURATE = int(osqp.SolverStatus.OSQP_SOLVED_INACCURATE)


@dataclass(frozen=True)
class OsqpSettings:
    """OSQP settings used by the controller.

    Parameters
    ----------
    eps_abs, eps_rel : float
        Termination tolerances (scaled units).
    max_iter : int
    polishing : bool
        Polish the ADMM solution by an active-set solve (high accuracy when it succeeds).
    slack_quadratic, slack_linear : float
        ρ_q and ρ_l of the slack penalty (dimensionless, scaled states).
    """

    eps_abs: float = 1e-7
    eps_rel: float = 1e-7
    max_iter: int = 20000
    polishing: bool = True
    slack_quadratic: float = 1.0e2
    slack_linear: float = 1.0e3


#: Settings of an independent high-accuracy reference solve.
HIGH_ACCURACY = OsqpSettings(eps_abs=1e-10, eps_rel=1e-10, max_iter=100000, polishing=True)


@dataclass(frozen=True)
class OsqpSolution:
    """One OSQP solve: ``U`` (N·nu,), max slack, status text and value, iterations."""

    U: FloatArray
    slack_max: float
    status: str
    status_val: int
    iterations: int

    @property
    def usable(self) -> bool:
        """Solved (possibly inaccurately) with a finite solution."""
        ok = self.status_val in (_SOLVED, _SOLVED_INACCURATE)
        return ok and bool(np.all(np.isfinite(self.U)))

    @property
    def accurate(self) -> bool:
        """Solved to the requested tolerances."""
        return self.status_val == _SOLVED


class OsqpQP:
    """OSQP workspace of one condensed QP with soft state bounds.

    Parameters
    ----------
    qp : CondensedQP
    bounds : QPBounds
        Initial bounds (their finiteness pattern fixes the slack rows; later bounds must
        have the same pattern).
    settings : OsqpSettings, optional
    """

    def __init__(
        self, qp: CondensedQP, bounds: QPBounds, settings: OsqpSettings | None = None
    ) -> None:
        self.qp = qp
        self.settings = settings if settings is not None else OsqpSettings()
        self._hi_rows = np.flatnonzero(np.isfinite(bounds.x_hi))
        self._lo_rows = np.flatnonzero(np.isfinite(bounds.x_lo))
        self._n_slack = len(self._hi_rows) + len(self._lo_rows)
        self._solver = osqp.OSQP()
        self._setup(bounds)

    def _matrices(self) -> tuple[sp.csc_matrix, sp.csc_matrix]:
        qp, ns, st = self.qp, self._n_slack, self.settings
        n = qp.n_u
        P = sp.block_diag([sp.csc_matrix(qp.H), st.slack_quadratic * sp.eye(ns)], format="csc")
        n_hi = len(self._hi_rows)
        s_hi = sp.hstack([-sp.eye(n_hi), sp.csc_matrix((n_hi, ns - n_hi))])
        s_lo = sp.hstack([sp.csc_matrix((ns - n_hi, n_hi)), sp.eye(ns - n_hi)])
        A = sp.vstack(
            [
                sp.hstack([sp.eye(n), sp.csc_matrix((n, ns))]),
                sp.hstack([sp.csc_matrix(qp.Gamma_c[self._hi_rows]), s_hi]),
                sp.hstack([sp.csc_matrix(qp.Gamma_c[self._lo_rows]), s_lo]),
                sp.hstack([sp.csc_matrix((ns, n)), sp.eye(ns)]),
            ],
            format="csc",
        )
        return sp.triu(P, format="csc"), A

    def _vectors(
        self, x0: FloatArray, bounds: QPBounds
    ) -> tuple[FloatArray, FloatArray, FloatArray]:
        qp, ns = self.qp, self._n_slack
        free = qp.Phi_c @ x0
        q = np.concatenate([qp.F @ x0, np.full(ns, self.settings.slack_linear)])
        n_hi, n_lo = len(self._hi_rows), len(self._lo_rows)
        lo = np.concatenate(
            [
                bounds.u_lo,
                np.full(n_hi, -np.inf),
                bounds.x_lo[self._lo_rows] - free[self._lo_rows],
                np.zeros(ns),
            ]
        )
        hi = np.concatenate(
            [
                bounds.u_hi,
                bounds.x_hi[self._hi_rows] - free[self._hi_rows],
                np.full(n_lo, np.inf),
                np.full(ns, np.inf),
            ]
        )
        return q, lo, hi

    def _setup(self, bounds: QPBounds) -> None:
        P, A = self._matrices()
        q, lo, hi = self._vectors(np.zeros(self.qp.A.shape[0]), bounds)
        st = self.settings
        try:
            self._solver.setup(
                P,
                q,
                A,
                lo,
                hi,
                verbose=False,
                eps_abs=st.eps_abs,
                eps_rel=st.eps_rel,
                max_iter=st.max_iter,
                polishing=st.polishing,
                warm_starting=True,
            )
        except Exception as exc:  # osqp raises its own OSQPException / ValueError
            raise ConvergenceError(f"OSQP setup failed: {exc}") from exc

    def solve(self, x0: FloatArray, bounds: QPBounds) -> OsqpSolution:
        """Update the vectors for ``x̃_0`` and the bounds, solve warm-started.

        Parameters
        ----------
        x0 : ndarray, shape (nx,)
            Scaled deviation state.
        bounds : QPBounds
            Same finiteness pattern as at construction.
        """
        q, lo, hi = self._vectors(x0, bounds)
        self._solver.update(q=q, l=lo, u=hi)
        res = self._solver.solve(raise_error=False)
        n = self.qp.n_u
        z = np.asarray(res.x, dtype=np.float64)
        U = z[:n].copy() if z.shape == (n + self._n_slack,) else np.full(n, np.nan)
        slack = float(np.max(z[n:], initial=0.0)) if z.shape[0] > n else 0.0
        return OsqpSolution(
            U=U,
            slack_max=slack,
            status=str(res.info.status),
            status_val=int(res.info.status_val),
            iterations=int(res.info.iter),
        )


def solve_once(
    qp: CondensedQP,
    x0: FloatArray,
    bounds: QPBounds,
    settings: OsqpSettings | None = None,
) -> OsqpSolution:
    """Set up OSQP from scratch and solve a single QP (the naive per-sample baseline and the
    high-accuracy reference with ``settings=HIGH_ACCURACY``)."""
    return OsqpQP(qp, bounds, settings).solve(x0, bounds)
