"""Algebraic sub-models of the Wahlström–Eriksson air path, as numba kernels.

Every function takes scalars in SI units (Pa, K, kg/s, rad/s; engine speed ``n_e`` in rpm,
fuel ``u_delta`` in mg/cycle/cylinder, actuators in % open) and the packed parameter vector
``p`` of :func:`mpctune.plant.parameters.params_vector`.  They are shared by both plants and
by the root solve for the compressor flow W_c*.  Pressures are floored at
:data:`PRESSURE_FLOOR` so a diverging trajectory yields finite (if meaningless) rates instead
of NaN; inside the validated envelope the floor never binds.
"""

from __future__ import annotations

import math

from numba import njit

from mpctune.plant.parameters import (
    A_EGRMAX,
    A_THMAX,
    A_VGTMAX,
    BSR_OPT,
    C_D,
    C_EGR1,
    C_EGR2,
    C_EGR3,
    C_F1,
    C_F2,
    C_M1,
    C_M2,
    C_M3,
    C_MLIN,
    C_PA,
    C_PE,
    C_PHI2,
    C_PI,
    C_PSI2,
    C_VA,
    C_VGT1,
    C_VGT2,
    C_VOL1,
    C_VOL2,
    C_VOL3,
    C_WPHI1,
    C_WPHI2,
    C_WPHI3,
    C_WPSI1,
    C_WPSI2,
    C_WPSI3,
    D_PIPE,
    ETA_CMAX,
    ETA_SC,
    ETA_TMMAX,
    GAMMA_A,
    GAMMA_E,
    H_TOT,
    K_T,
    L_PIPE,
    N_CYL,
    N_PIPE,
    OMEGA_TLIN,
    P_AMB,
    PI_COPT,
    PI_EGROPT,
    Q_C11,
    Q_C12,
    Q_C22,
    Q_HV,
    R_A,
    R_C,
    R_C_RATIO,
    R_E,
    R_T,
    T_AMB,
    T_IM,
    T_W,
    V_D,
    W_COPT,
    X_CV,
    FloatArray,
)

PRESSURE_FLOOR = 1.0e4  # Pa; robustness floor, far below any state in the envelope.


@njit(cache=True)
def cylinder_flows(p_im: float, n_e: float, u_delta: float, p: FloatArray) -> tuple[float, float]:
    """Air flow into and fuel flow of the cylinders, ``(W_ei, W_f)`` [kg/s].

    W_ei vanishes with p_im (no floor here), so a starved intake settles at a low positive
    pressure instead of being drained below zero.
    """
    p_im = max(p_im, 0.0)
    eta_vol = p[C_VOL1] * math.sqrt(p_im) + p[C_VOL2] * math.sqrt(n_e) + p[C_VOL3]
    w_ei = eta_vol * p_im * n_e * p[V_D] / (120.0 * p[R_A] * p[T_IM])
    w_f = 1e-6 * u_delta * n_e * p[N_CYL] / 120.0
    return w_ei, w_f


@njit(cache=True)
def _near_one_power(base: float, exponent: float) -> float:
    """base**exponent, by a second-order series when base is within 1e-7 of 1.

    The published x_cv ≈ 2e-14 puts the pressure ratio x_p within 1e-10 of 1, where the
    series is exact to rounding and avoids two transcendental calls per pass.
    """
    eps = base - 1.0
    if abs(eps) < 1e-7:
        return 1.0 + exponent * eps + 0.5 * exponent * (exponent - 1.0) * eps * eps
    return float(base**exponent)


@njit(cache=True)
def _charge_cycle(
    x_r: float,
    t_1: float,
    w_f: float,
    w_eo: float,
    pi_e_a: float,
    pi_e_b: float,
    rc_pow: float,
    p: FloatArray,
) -> tuple[float, float, float]:
    """One pass of the (x_r, T_1) map; returns (x_r new, T_1 new [K], T_e [K]).

    ``pi_e_a`` = Π_e^(1/γa), ``pi_e_b`` = Π_e^(1−1/γa), ``rc_pow`` = r_c^(γa−1) are
    precomputed.
    """
    ga = p[GAMMA_A]
    q_in = w_f * p[Q_HV] * (1.0 - x_r) / w_eo
    t_ref = t_1 * rc_pow
    x_p = 1.0 + q_in * p[X_CV] / (p[C_VA] * t_ref)
    x_v = 1.0 + q_in * (1.0 - p[X_CV]) / (p[C_PA] * (q_in * p[X_CV] / p[C_VA] + t_ref))
    x_r_new = min(max(pi_e_a * _near_one_power(x_p, -1.0 / ga) / (p[R_C_RATIO] * x_v), 0.0), 1.0)
    heat = q_in * ((1.0 - p[X_CV]) / p[C_PA] + p[X_CV] / p[C_VA]) + t_ref
    t_e = p[ETA_SC] * pi_e_b / rc_pow * _near_one_power(x_p, 1.0 / ga - 1.0) * heat
    t_e = min(1500.0, t_e)
    return x_r_new, max(273.0, x_r_new * t_e + (1.0 - x_r_new) * p[T_IM]), t_e


@njit(cache=True)
def exhaust_temperature(p_im: float, p_em: float, w_f: float, w_eo: float, p: FloatArray) -> float:
    """Exhaust-manifold temperature T_em [K] after pipe cooling.

    The residual-gas fraction x_r and the charge temperature T_1 form a fixed point; it is
    iterated from (0, T_im) — a strong contraction (factor ≈ x_r < 0.1) — with Aitken
    extrapolation after every two passes, to |ΔT_1| < 1e-9 K and |Δx_r| < 1e-12.
    """
    p_im = max(p_im, PRESSURE_FLOOR)
    p_em = max(p_em, PRESSURE_FLOOR)
    pi_e = p_em / p_im
    pi_e_a = pi_e ** (1.0 / p[GAMMA_A])
    pi_e_b = pi_e / pi_e_a
    rc_pow = p[R_C_RATIO] ** (p[GAMMA_A] - 1.0)
    args = (w_f, w_eo, pi_e_a, pi_e_b, rc_pow, p)
    x_r, t_1 = 0.0, p[T_IM]
    t_e = t_1
    for _ in range(20):
        x_r1, t_11, t_e = _charge_cycle(x_r, t_1, *args)
        if abs(t_11 - t_1) < 1e-9 and abs(x_r1 - x_r) < 1e-12:
            break
        x_r2, t_12, t_e = _charge_cycle(x_r1, t_11, *args)
        if abs(t_12 - t_11) < 1e-9 and abs(x_r2 - x_r1) < 1e-12:
            break
        # Aitken Δ² on both components (the map is nearly linear with one dominant rate).
        d_t = t_12 - 2.0 * t_11 + t_1
        d_x = x_r2 - 2.0 * x_r1 + x_r
        x_r, t_1 = x_r2, t_12
        if d_t != 0.0 and d_x != 0.0:
            t_acc = t_12 - (t_12 - t_11) ** 2 / d_t
            x_acc = x_r2 - (x_r2 - x_r1) ** 2 / d_x
            if 273.0 <= t_acc <= 1500.0 and 0.0 <= x_acc <= 1.0:
                x_r, t_1 = x_acc, t_acc
    cooling = math.exp(-p[H_TOT] * math.pi * p[D_PIPE] * p[L_PIPE] * p[N_PIPE] / (w_eo * p[C_PE]))
    return float(p[T_W] + (t_e - p[T_W]) * cooling)


@njit(cache=True)
def egr_flow(p_im: float, p_em: float, t_em: float, u_egr: float, p: FloatArray) -> float:
    """EGR mass flow W_egr [kg/s]; zero when p_im ≥ p_em (no back-flow)."""
    p_im = max(p_im, PRESSURE_FLOOR)
    p_em = max(p_em, PRESSURE_FLOOR)
    u_eff = min(u_egr, -p[C_EGR2] / (2.0 * p[C_EGR1]))
    f_egr = p[C_EGR1] * u_eff * u_eff + p[C_EGR2] * u_eff + p[C_EGR3]
    ratio = min(max(p_im / p_em, p[PI_EGROPT]), 1.0)
    shape = (1.0 - ratio) / (1.0 - p[PI_EGROPT]) - 1.0
    psi = 1.0 - shape * shape
    return float(p[A_EGRMAX] * f_egr * p_em * psi / math.sqrt(t_em * p[R_E]))


@njit(cache=True)
def turbine_flow(p_em: float, t_em: float, u_vgt: float, p: FloatArray) -> tuple[float, float]:
    """Turbine mass flow W_t [kg/s] and the expansion term 1 − Π_t^(1−1/γe) [-]."""
    p_em = max(p_em, PRESSURE_FLOOR)
    pi_t = min(p[P_AMB] / p_em, 0.9999)
    arg = (u_vgt - p[C_VGT2]) / p[C_VGT1]
    f_vgt = p[C_F2] + p[C_F1] * math.sqrt(max(0.0, 1.0 - arg * arg))
    w_t = p[A_VGTMAX] * p_em * f_vgt * math.sqrt(1.0 - pi_t ** p[K_T]) / math.sqrt(t_em * p[R_E])
    expansion = 1.0 - pi_t ** (1.0 - 1.0 / p[GAMMA_E])
    return w_t, expansion


@njit(cache=True)
def blade_speed_scale(t_em: float, expansion: float, p: FloatArray) -> float:
    """BSR per unit turbo speed, R_t/√(2·c_pe·T_em·(1 − Π_t^(1−1/γe))) [s/rad]."""
    return float(p[R_T] / math.sqrt(2.0 * p[C_PE] * t_em * expansion))


@njit(cache=True)
def turbine_power(
    omega: float, w_t: float, t_em: float, expansion: float, bsr_scale: float, p: FloatArray
) -> float:
    """Turbine power times mechanical efficiency, P_tη_m [W], at turbo speed ``omega``.

    ``bsr_scale`` is :func:`blade_speed_scale` (t_em, expansion).
    """
    bsr = min(max(bsr_scale * omega, 0.0), 2.0 * p[BSR_OPT])
    if omega >= p[OMEGA_TLIN]:
        c_m = p[C_M1] * (omega - p[C_M2]) ** p[C_M3]
    else:
        c_m = p[C_MLIN] * (max(omega, p[C_M2]) - p[C_M2]) / (p[OMEGA_TLIN] - p[C_M2])
    dev = bsr - p[BSR_OPT]
    eta_tm = min(max(p[ETA_TMMAX] - c_m * dev * dev, 0.2), 1.0)
    return float(w_t * p[C_PE] * eta_tm * t_em * expansion)


@njit(cache=True)
def compressor_head(pi_c: float, p: FloatArray) -> tuple[float, float]:
    """Speed-independent compressor terms at ratio ``pi_c`` ≥ 1.

    Returns
    -------
    head : float
        Π_c^(1−1/γa) − 1 [-].
    chi2 : float
        Second efficiency coordinate (Π_c − 1)^c_π − π_copt [-].
    """
    head = pi_c ** (1.0 - 1.0 / p[GAMMA_A]) - 1.0
    chi2 = (pi_c - 1.0) ** p[C_PI] - p[PI_COPT]
    return float(head), float(chi2)


@njit(cache=True)
def compressor_map_flow(omega: float, head: float, p: FloatArray) -> float:
    """Compressor-map mass flow W_c,map [kg/s] at speed ``omega`` for a given ``head``."""
    psi_c = 2.0 * p[C_PA] * p[T_AMB] * head / (p[R_C] * p[R_C] * omega * omega)
    c_psi1 = max(0.0, (p[C_WPSI1] * omega + p[C_WPSI2]) * omega + p[C_WPSI3])
    c_phi1 = max(0.1, (p[C_WPHI1] * omega + p[C_WPHI2]) * omega + p[C_WPHI3])
    dev = psi_c - p[C_PSI2]
    phi_c = math.sqrt(max(0.0, 1.0 - c_psi1 * dev * dev) / c_phi1) + p[C_PHI2]
    flow = p[P_AMB] * math.pi * p[R_C] ** 3 * omega * phi_c / (p[R_A] * p[T_AMB])
    return float(max(1e-4, flow))


@njit(cache=True)
def compressor_map_power(w_c: float, head: float, chi2: float, p: FloatArray) -> float:
    """Compressor power P_c [W] for flow ``w_c`` [kg/s] given :func:`compressor_head` terms."""
    chi1 = w_c - p[W_COPT]
    quad = p[Q_C11] * chi1 * chi1 + 2.0 * p[Q_C12] * chi1 * chi2 + p[Q_C22] * chi2 * chi2
    eta_c = max(0.2, p[ETA_CMAX] - quad)
    return float(w_c * p[C_PA] * p[T_AMB] * head / eta_c)


@njit(cache=True)
def compressor_flow(omega: float, pi_c: float, p: FloatArray) -> float:
    """Compressor-map mass flow W_c,map [kg/s] at speed ``omega`` and ratio ``pi_c`` ≥ 1."""
    head, _ = compressor_head(pi_c, p)
    return compressor_map_flow(omega, head, p)


@njit(cache=True)
def compressor_power(w_c: float, pi_c: float, p: FloatArray) -> float:
    """Compressor power P_c [W] for flow ``w_c`` [kg/s] at ratio ``pi_c`` ≥ 1."""
    head, chi2 = compressor_head(pi_c, p)
    return compressor_map_power(w_c, head, chi2, p)


@njit(cache=True)
def compressor_ratio(p_im: float, w_c: float, u_thr: float, p: FloatArray) -> float:
    """Compressor pressure ratio Π_c = max(p_c/p_amb, 1) behind the throttle orifice.

    p_c solves the incompressible orifice W_c = C_d·A_th·√(2·ρ_c·(p_c − p_im)) with
    ρ_c = p_c/(R_a·T_im).
    """
    p_im = max(p_im, PRESSURE_FLOOR)
    area = p[A_THMAX] * max(1e-3, 1.0 - math.cos(math.pi * u_thr / 200.0))
    ca = p[C_D] * area
    p_c = 0.5 * (p_im + math.sqrt(p_im * p_im + 2.0 * p[R_A] * p[T_IM] * w_c * w_c / (ca * ca)))
    return float(max(p_c / p[P_AMB], 1.0))
