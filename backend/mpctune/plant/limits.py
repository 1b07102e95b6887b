"""Which saturations of the Wahlström–Eriksson sub-models are active at a state.

The published model clips several quantities (turbo speed 100–200 000 rpm, the compressor
map at its zero-flow line with the 1e-4 kg/s floor, Π_c ≥ 1, the EGR pressure ratio to
[Π_egropt, 1] — no back-flow —, BSR, η_tm and η_c).  The plants keep these clips (they are
the published model), but a result that relies on one must not pass unnoticed:
:func:`active_limits` reports them for one state, and
:class:`~mpctune.plant.wahlstrom.WahlstromEriksson` collects them along a simulation.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

from numba import njit

from mpctune.plant.parameters import BSR_OPT, C_PA, C_PE, PI_EGROPT, T_AMB, FloatArray
from mpctune.plant.submodels import (
    blade_speed_scale,
    compressor_flow,
    compressor_head,
    compressor_power,
    cylinder_flows,
    exhaust_temperature,
    turbine_flow,
    turbine_power,
)

#: Turbo-speed limits of the higher-fidelity plant [rad/s] (100 and 200 000 rpm).
OMEGA_MIN = 100.0 * 2.0 * math.pi / 60.0
OMEGA_MAX = 200_000.0 * 2.0 * math.pi / 60.0
_W_C_FLOOR = 1e-4  # kg/s: the map's flow floor
_ETA_FLOOR = 0.2  # the efficiency floor of both turbo maps


@dataclass(frozen=True)
class ActiveLimits:
    """Saturations active at one state (True: the clipped value is in use).

    Attributes
    ----------
    egr_backflow_blocked : bool
        p_im ≥ p_em with the EGR valve open: Π_egr is clipped to 1 and W_egr = 0, where
        the pressure difference would drive exhaust the other way.
    egr_choked : bool
        p_im/p_em ≤ Π_egropt: Ψ_egr held at its maximum (the model's choking; physical).
    turbo_speed_limit : bool
        ω_t at 100 or 200 000 rpm.
    compressor_flow_floor : bool
        W_c,map at its 1e-4 kg/s floor: the head is at or beyond the map's zero-flow line
        (1 − c_ψ1·(Ψ_c − c_ψ2)² clipped to 0; with c_φ2 = 0 that is zero flow), i.e. the
        compressor is at or beyond surge.
    compressor_ratio_floor : bool
        p_c ≤ p_amb: Π_c clipped to 1 (the compressor windmills; no head).
    bsr_limit : bool
        BSR clipped to [0, 2·BSR_opt].
    turbine_efficiency_floor : bool
        η_tm at its 0.2 floor.
    compressor_efficiency_floor : bool
        η_c at its 0.2 floor.
    """

    egr_backflow_blocked: bool = False
    egr_choked: bool = False
    turbo_speed_limit: bool = False
    compressor_flow_floor: bool = False
    compressor_ratio_floor: bool = False
    bsr_limit: bool = False
    turbine_efficiency_floor: bool = False
    compressor_efficiency_floor: bool = False

    def names(self) -> tuple[str, ...]:
        """Names of the active limits."""
        return tuple(f.name for f in fields(self) if getattr(self, f.name))

    def __bool__(self) -> bool:
        return bool(self.names())


def active_limits(
    p_im: float,
    p_em: float,
    omega: float,
    w_c: float,
    pi_c: float,
    u_valve: float,
    u_vgt: float,
    theta: FloatArray,
    p: FloatArray,
) -> ActiveLimits:
    """The saturations active at a state of the higher-fidelity plant.

    Parameters
    ----------
    p_im, p_em : float
        Manifold pressures [Pa].
    omega : float
        Turbo speed [rad/s].
    w_c : float
        Compressor flow [kg/s].
    pi_c : float
        Compressor pressure ratio as the model uses it, max(p_c/p_amb, 1) [-].
    u_valve, u_vgt : float
        Effective EGR-valve and VGT positions [%].
    theta : ndarray, shape (2,)
        (n_e [rpm], u_δ [mg/cycle]).
    p : ndarray
        Packed parameters.
    """
    flags = _limit_flags(p_im, p_em, omega, w_c, pi_c, u_valve, u_vgt, theta[0], theta[1], p)
    return ActiveLimits(*flags)


@njit(cache=True)
def _limit_flags(
    p_im: float,
    p_em: float,
    omega: float,
    w_c: float,
    pi_c: float,
    u_valve: float,
    u_vgt: float,
    n_e: float,
    u_delta: float,
    p: FloatArray,
) -> tuple[bool, bool, bool, bool, bool, bool, bool, bool]:
    """The flags of :class:`ActiveLimits`, in field order (compiled: one call per sample)."""
    w_ei, w_f = cylinder_flows(p_im, n_e, u_delta, p)
    t_em = exhaust_temperature(p_im, p_em, w_f, w_ei + w_f, p)
    head, _ = compressor_head(pi_c, p)
    w_t, expansion = turbine_flow(p_em, t_em, u_vgt, p)
    bsr_scale = blade_speed_scale(t_em, expansion, p)
    # Efficiencies recovered from the sub-models' powers, so the clips are the models' own.
    eta_tm = turbine_power(omega, w_t, t_em, expansion, bsr_scale, p) / (
        w_t * p[C_PE] * t_em * expansion
    )
    p_comp = compressor_power(w_c, pi_c, p)
    eta_c = w_c * p[C_PA] * p[T_AMB] * head / p_comp if p_comp > 0.0 else 1.0
    bsr = bsr_scale * omega
    return (
        p_im >= p_em and u_valve > 0.0,
        p_im / p_em <= p[PI_EGROPT] and u_valve > 0.0,
        omega <= OMEGA_MIN * (1 + 1e-9) or omega >= OMEGA_MAX * (1 - 1e-9),
        compressor_flow(omega, pi_c, p) <= _W_C_FLOOR,
        pi_c <= 1.0,
        bsr < 0.0 or bsr > 2.0 * p[BSR_OPT],
        eta_tm <= _ETA_FLOOR * (1 + 1e-12),
        head > 0.0 and eta_c <= _ETA_FLOOR * (1 + 1e-12),
    )
