"""Turbocharger power balance: the speed at which turbine and compressor powers match.

The quasi-static compressor flow W_c* of :class:`~mpctune.plant.airpath4.AirPath4` is the
compressor-map flow at the turbo speed ω* solving P_tη_m(ω) = P_c(ω) on the bracket
[ω_lo, ω_hi] (300–16 000 rad/s), turbine side at the manifold pressures and compressor side
at the throttle-inlet pressure.  The solve is a warm-started Illinois (modified regula falsi)
iteration; when the balance has no sign change the spec's no-root rule takes the end that
dω/dt drives toward (surplus turbine power everywhere → upper end, deficit → lower end).
"""

from __future__ import annotations

from numba import njit

from mpctune.plant.parameters import OMEGA_HI, OMEGA_LO, FloatArray
from mpctune.plant.submodels import compressor_map_flow, compressor_map_power, turbine_power

_REL_TOL = 1e-12  # relative bracket width at which the root is accepted
_WARM_WIDTH = 0.005  # half-width of the warm-start bracket, relative to the guess
_WIDEN = 1.15  # second, wider bracket when the root lies outside the first


@njit(cache=True)
def power_surplus(
    omega: float,
    w_t: float,
    t_em: float,
    expansion: float,
    bsr_scale: float,
    head: float,
    chi2: float,
    p: FloatArray,
) -> float:
    """P_tη_m(ω) − P_c(ω) [W]; positive means the turbo accelerates."""
    w_c = compressor_map_flow(omega, head, p)
    p_t = turbine_power(omega, w_t, t_em, expansion, bsr_scale, p)
    return p_t - compressor_map_power(w_c, head, chi2, p)


@njit(cache=True)
def _illinois(
    a: float,
    b: float,
    fa: float,
    fb: float,
    w_t: float,
    t_em: float,
    expansion: float,
    bsr_scale: float,
    head: float,
    chi2: float,
    p: FloatArray,
) -> float:
    """Root of :func:`power_surplus` in a bracket [a, b] with fa·fb < 0."""
    for _ in range(200):
        c = b - fb * (b - a) / (fb - fa)
        fc = power_surplus(c, w_t, t_em, expansion, bsr_scale, head, chi2, p)
        if fc == 0.0:
            return c
        if fc * fb < 0.0:
            a, fa = b, fb
        else:
            fa *= 0.5
        b, fb = c, fc
        if abs(b - a) <= _REL_TOL * abs(b):
            break
    return b


@njit(cache=True)
def _solve_on(
    a: float,
    b: float,
    fa: float,
    fb: float,
    w_t: float,
    t_em: float,
    expansion: float,
    bsr_scale: float,
    head: float,
    chi2: float,
    p: FloatArray,
) -> float:
    """Root in [a, b] if the surplus changes sign there, else the no-root rule's end."""
    if fa == 0.0:
        return a
    if fb == 0.0:
        return b
    if fa > 0.0 and fb > 0.0:
        return b
    if fa < 0.0 and fb < 0.0:
        return a
    return _illinois(a, b, fa, fb, w_t, t_em, expansion, bsr_scale, head, chi2, p)


@njit(cache=True)
def balance_speed(
    w_t: float,
    t_em: float,
    expansion: float,
    bsr_scale: float,
    head: float,
    chi2: float,
    p: FloatArray,
    guess: float,
) -> float:
    """Turbo speed ω* [rad/s] where turbine power equals compressor power.

    Parameters
    ----------
    w_t, t_em, expansion : float
        Turbine flow [kg/s], exhaust temperature [K] and 1 − Π_t^(1−1/γe) from
        :func:`~mpctune.plant.submodels.turbine_flow`.
    bsr_scale : float
        :func:`~mpctune.plant.submodels.blade_speed_scale` (t_em, expansion) [s/rad].
    head, chi2 : float
        Compressor terms from :func:`~mpctune.plant.submodels.compressor_head`.
    p : ndarray, shape (N_PARAMS,)
        Packed parameters.
    guess : float
        Warm start [rad/s], e.g. the previous solution; anything outside the bracket
        (0, NaN) means a cold start over the full bracket.

    Returns
    -------
    float
        ω* in [ω_lo, ω_hi].
    """
    lo = p[OMEGA_LO]
    hi = p[OMEGA_HI]
    args = (w_t, t_em, expansion, bsr_scale, head, chi2, p)
    if lo < guess < hi:
        a = max(lo, guess * (1.0 - _WARM_WIDTH))
        b = min(hi, guess * (1.0 + _WARM_WIDTH))
        fa = power_surplus(a, *args)
        fb = power_surplus(b, *args)
        if fa * fb <= 0.0:
            return _solve_on(a, b, fa, fb, *args)
        if fa > 0.0:  # surplus at both ends: the turbo speeds up, search above
            c = min(hi, b * _WIDEN)
            fc = power_surplus(c, *args)
            if fc <= 0.0:
                return _solve_on(b, c, fb, fc, *args)
            return _solve_on(c, hi, fc, power_surplus(hi, *args), *args)
        c = max(lo, a / _WIDEN)
        fc = power_surplus(c, *args)
        if fc >= 0.0:
            return _solve_on(c, a, fc, fa, *args)
        return _solve_on(lo, c, power_surplus(lo, *args), fc, *args)
    return _solve_on(lo, hi, power_surplus(lo, *args), power_surplus(hi, *args), *args)
