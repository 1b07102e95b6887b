"""The feedforward's one-dimensional solution curve and its constrained minimum.

Three inputs and two output equations leave a curve of equilibria producing r.  The
feedforward objective ‖(u − u_nom)/10 %‖² is minimised along that curve: either at an
interior point where its derivative along the curve vanishes, or where the curve leaves the
input box (one input on its bound).  :func:`curve_minimum` walks the curve from a feasible
point in the descent direction, brackets the sign change of the derivative (or the box
edge) and solves for it, so the result satisfies the first-order (KKT) conditions instead
of being wherever a local solver stopped.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np
import numpy.typing as npt

from mpctune.errors import ConvergenceError
from mpctune.plant.parameters import FloatArray

_N_STATE = 2  # leading entries of z that are states (p_em, W_c); the inputs follow
_SLOPE_TOL = 1e-7  # |d cost / d s| (scaled units) accepted as stationary
_FIRST_STEP = 0.02  # first continuation step in scaled input units (0.2 %)
_MAX_STEPS = 40
_BRACKET_TOL = 1e-6  # scaled input units: bracket width at which bisection stops
# Where W_c* is only piecewise smooth (Π_c = 1 at ambient boost) Newton may not reach a
# curve point this close to a known one; a bracket narrower than this (0.01 %) is kept.
_LOST_TOL = 1e-3


class CurveProblem(Protocol):
    """What the curve search needs of the feedforward problem (z = states, then u/10)."""

    lower: FloatArray
    upper: FloatArray
    z_nom: FloatArray

    def constraints(self, z: FloatArray) -> FloatArray: ...

    def jacobian(self, z: FloatArray) -> FloatArray: ...

    def acceptable(self, z: FloatArray) -> bool: ...


def cost(problem: CurveProblem, z: FloatArray) -> float:
    """The feedforward objective Σ (z_u − z_nom)² (u in units of 10 %)."""
    return float(np.sum((z[_N_STATE:] - problem.z_nom) ** 2))


def inert_inputs(problem: CurveProblem, z: FloatArray) -> npt.NDArray[np.bool_]:
    """Inputs with no first-order effect on any equation at ``z``, shape (3,).

    The EGR valve is inert where there is no EGR flow (p_im ≥ p_em): the F_egr equation
    then vanishes identically and the valve only moves the objective.
    """
    jac = problem.jacobian(z)
    inert: npt.NDArray[np.bool_] = (
        np.abs(jac[:, _N_STATE:]).max(axis=0) <= 1e-10 * np.abs(jac).max()
    )
    return inert


def tangent(problem: CurveProblem, z: FloatArray) -> FloatArray:
    """Unit tangent of the solution curve at ``z`` (null vector of the Jacobian), (n,).

    Inert inputs (:func:`inert_inputs`) and the equations they leave empty are set aside;
    their tangent component is zero.

    Raises
    ------
    ConvergenceError
        The remaining Jacobian does not have a one-dimensional null space.
    """
    jac = problem.jacobian(z)
    active = np.ones(z.size, dtype=bool)
    active[_N_STATE:] = ~inert_inputs(problem, z)
    rows = np.abs(jac[:, active]).max(axis=1) > 1e-10 * np.abs(jac).max()
    sub = jac[rows][:, active]
    _, sing, vt = np.linalg.svd(sub)
    rank = int(np.sum(sing > 1e-9 * sing[0]))
    if sub.shape[1] - rank != 1:
        raise ConvergenceError("feedforward: solution curve is degenerate (singular Jacobian)")
    t: FloatArray = np.zeros(z.size)
    t[active] = vt[-1]
    return t


def slope(problem: CurveProblem, z: FloatArray, k: int) -> float:
    """d cost / d z_u[k] along the curve (the tangent scaled to unit step in input k)."""
    t = tangent(problem, z)
    tk = t[_N_STATE + k]
    if abs(tk) < 1e-12:
        raise ConvergenceError("feedforward: curve parameter has no component along the curve")
    grad_u = 2.0 * (z[_N_STATE:] - problem.z_nom)
    return float(grad_u @ t[_N_STATE:] / tk)


def point_at(problem: CurveProblem, z_near: FloatArray, k: int, value: float) -> FloatArray | None:
    """The curve point with input ``k`` at ``value`` (scaled), by Newton from ``z_near``.

    The other inputs may come out beyond their bounds (the caller checks); returns None when
    Newton does not reach an acceptable equilibrium.
    """
    z = z_near.copy()
    z[_N_STATE + k] = value
    free = np.ones(z.size, dtype=bool)
    free[_N_STATE + k] = False
    g = problem.constraints(z)
    for _ in range(30):
        if np.max(np.abs(g)) < 1e-11:
            break
        # Least squares: an inert input (zero column) must not make the step singular.
        step = np.linalg.lstsq(problem.jacobian(z)[:, free], -g, rcond=None)[0]
        # Step halving on the residual: the compressor map has kinks (Π_c = 1 near ambient
        # boost) where a full Newton step can overshoot.
        for _halving in range(8):
            z_try = z.copy()
            z_try[free] += step
            z_try[:_N_STATE] = np.clip(
                z_try[:_N_STATE], problem.lower[:_N_STATE], problem.upper[:_N_STATE]
            )
            g_try = problem.constraints(z_try)
            if np.max(np.abs(g_try)) < np.max(np.abs(g)):
                break
            step *= 0.5
        else:
            break
        z, g = z_try, g_try
    return z if problem.acceptable(z) else None


def _inert_to_nominal(problem: CurveProblem, z0: FloatArray) -> FloatArray:
    """``z0`` with its inert inputs at their cost optimum (u_nom within the bounds) when
    that is still an equilibrium producing r."""
    inert = inert_inputs(problem, z0)
    if not inert.any():
        return z0.copy()
    z = z0.copy()
    lo, hi = problem.lower[_N_STATE:], problem.upper[_N_STATE:]
    z[_N_STATE:][inert] = np.clip(problem.z_nom, lo, hi)[inert]
    return z if problem.acceptable(z) else z0.copy()


def _outside(problem: CurveProblem, z: FloatArray) -> int | None:
    """Index of an input beyond its bounds, or None."""
    u, lo, hi = (a[_N_STATE:] for a in (z, problem.lower, problem.upper))
    out = np.flatnonzero((u < lo - 1e-12) | (u > hi + 1e-12))
    return int(out[0]) if out.size else None


def _edge(problem: CurveProblem, z_in: FloatArray, z_out: FloatArray) -> FloatArray:
    """Where the curve between ``z_in`` (inside) and ``z_out`` crosses the box boundary."""
    j = _outside(problem, z_out)
    assert j is not None
    bound = (
        problem.lower[_N_STATE + j]
        if z_out[_N_STATE + j] < problem.lower[_N_STATE + j]
        else problem.upper[_N_STATE + j]
    )
    z = point_at(problem, z_in, j, float(bound))
    if z is None or _outside(problem, z) is not None:
        raise ConvergenceError(
            "feedforward: cannot locate where the solution curve leaves the bounds"
        )
    return z


def curve_minimum(problem: CurveProblem, z0: FloatArray) -> FloatArray:
    """The minimum of the objective along the solution curve through the feasible ``z0``.

    The curve is parametrised by the input that moves most along it at ``z0``.  From ``z0``
    the search steps downhill with doubling steps until the slope changes sign (then
    bisection with a secant guess on the slope) or the curve meets an input bound (the
    constrained minimum is that edge).  An input already on its bound at ``z0`` is kept
    there when the objective would fall only by leaving the box.

    Raises
    ------
    ConvergenceError
        The curve is degenerate or cannot be followed.
    """
    z = _inert_to_nominal(problem, z0)
    t = tangent(problem, z)
    k = int(np.argmax(np.abs(t[_N_STATE:])))
    d0 = slope(problem, z, k)
    if abs(d0) <= _SLOPE_TOL:
        return z
    direction = -np.sign(d0)
    s0 = float(z[_N_STATE + k])
    lo_k, hi_k = problem.lower[_N_STATE + k], problem.upper[_N_STATE + k]
    h = _FIRST_STEP
    for _ in range(_MAX_STEPS):
        s1 = float(np.clip(s0 + direction * h, lo_k, hi_k))
        if s1 == s0:
            return z  # the parameter input itself is on its bound: the edge minimum
        z1 = point_at(problem, z, k, s1)
        if z1 is None:
            h *= 0.25  # Newton lost the curve: smaller continuation step
            if h < 1e-6:
                raise ConvergenceError("feedforward: cannot follow the solution curve")
            continue
        if _outside(problem, z1) is not None:
            return _edge_or_interior(problem, z, _edge(problem, z, z1), k)
        d1 = slope(problem, z1, k)
        if np.sign(d1) != np.sign(d0) or abs(d1) <= _SLOPE_TOL:
            return _bisect(problem, z, z1, k, d0, d1)
        z, s0, d0 = z1, s1, d1
        h *= 2.0
    raise ConvergenceError("feedforward: no minimum found along the solution curve")


def _edge_or_interior(
    problem: CurveProblem, z_in: FloatArray, z_edge: FloatArray, k: int
) -> FloatArray:
    """The edge point unless the slope changes sign before it (then that interior root)."""
    d_in, d_edge = slope(problem, z_in, k), slope(problem, z_edge, k)
    if np.sign(d_in) != np.sign(d_edge):
        return _bisect(problem, z_in, z_edge, k, d_in, d_edge)
    return z_edge


def _bisect(
    problem: CurveProblem, za: FloatArray, zb: FloatArray, k: int, da: float, db: float
) -> FloatArray:
    """Root of the slope between curve points ``za`` and ``zb`` (slopes ``da``, ``db``)."""
    i = _N_STATE + k
    for _ in range(60):
        if abs(db) <= _SLOPE_TOL:
            return zb
        if abs(da) <= _SLOPE_TOL:
            return za
        sa, sb = float(za[i]), float(zb[i])
        s = sb - db * (sb - sa) / (db - da)
        if not min(sa, sb) + 0.05 * abs(sb - sa) < s < max(sa, sb) - 0.05 * abs(sb - sa):
            s = 0.5 * (sa + sb)  # secant guess too close to an end: bisect instead
        zm = point_at(problem, za, k, s)
        if zm is None:
            if abs(sb - sa) > _LOST_TOL:
                raise ConvergenceError("feedforward: lost the solution curve while bisecting")
            break  # the bracket already fixes the minimum to 0.01 %

        dm = slope(problem, zm, k)
        if np.sign(dm) == np.sign(da):
            za, da = zm, dm
        else:
            zb, db = zm, dm
        if abs(float(zb[i]) - float(za[i])) < _BRACKET_TOL:
            break
    return za if cost(problem, za) <= cost(problem, zb) else zb
