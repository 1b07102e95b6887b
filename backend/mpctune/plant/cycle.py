"""The EUDC drive cycle driven by a 12 t truck: engine speed and fuel over time.

The parameter set is a 13-litre heavy-duty engine, so the plant spec *(ours)* drives the
Extra-Urban Driving Cycle with a truck: mass 12 000 kg (effective 1.05×), C_dA 5 m²,
C_rr 0.007, air density 1.2 kg/m³, wheel radius 0.48 m, gear ratios [16, 9.5, 6.0, 4.2, 2.7],
driveline efficiency 0.9, idle 600 rpm.  Engine speed follows the wheels (idle when
declutched); fuel inverts the engine's brake-torque model for the road-load torque.
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from importlib import resources

import numpy as np
import numpy.typing as npt

from mpctune.errors import InvalidInputError
from mpctune.plant.envelope import FUEL_RANGE, SPEED_RANGE
from mpctune.plant.parameters import FloatArray, Parameters, load_parameters


@dataclass(frozen=True)
class Truck:
    """Vehicle and driveline of the drive-cycle model (SI units)."""

    mass: float = 12_000.0  # kg
    inertia_factor: float = 1.05  # effective mass / mass
    drag_area: float = 5.0  # C_d·A [m²]
    rolling_resistance: float = 0.007  # C_rr [-]
    air_density: float = 1.2  # kg/m³
    wheel_radius: float = 0.48  # m
    gear_ratios: tuple[float, ...] = (16.0, 9.5, 6.0, 4.2, 2.7)  # overall, gears 1–5
    driveline_efficiency: float = 0.9
    idle_speed: float = 600.0  # rpm
    gravity: float = 9.81  # m/s²


@dataclass(frozen=True)
class DriveProfile:
    """Operating-point trajectory of a drive cycle, sampled every ``dt``.

    Attributes
    ----------
    t : ndarray, shape (n,)
        Time [s].
    speed_kmh : ndarray, shape (n,)
        Vehicle speed [km/h].
    gear : ndarray of int, shape (n,)
        Engaged gear, 0 = declutched.
    n_e : ndarray, shape (n,)
        Engine speed [rpm].
    u_delta : ndarray, shape (n,)
        Injected fuel [mg/cycle/cylinder], within the validated envelope.
    torque : ndarray, shape (n,)
        Engine brake-torque demand [N m] (negative: fuel cut).
    """

    t: FloatArray
    speed_kmh: FloatArray
    gear: npt.NDArray[np.int64]
    n_e: FloatArray
    u_delta: FloatArray
    torque: FloatArray

    @property
    def theta(self) -> FloatArray:
        """Operating points (n_e, u_δ), shape (n, 2)."""
        return np.column_stack([self.n_e, self.u_delta])


def _read_eudc() -> tuple[FloatArray, FloatArray, npt.NDArray[np.int64]]:
    text = resources.files("mpctune.plant").joinpath("data/eudc.csv").read_text(encoding="utf-8")
    rows = [r for r in csv.reader(line for line in text.splitlines() if not line.startswith("#"))]
    body = [r for r in rows[1:] if r]
    t = np.array([float(r[0]) for r in body])
    v = np.array([float(r[1]) for r in body])
    gear = np.array([int(r[2]) for r in body], dtype=np.int64)
    return t, v, gear


def fuel_for_torque(torque: FloatArray, n_e: FloatArray, params: Parameters) -> FloatArray:
    """Fuel u_δ [mg/cycle] giving brake torque ``torque`` [N m] at ``n_e`` [rpm] (unclipped).

    Inverts M_e = [η_igch·(1 − r_c^(1−γ_cyl))·u_δ·1e-6·q_HV·n_cyl − V_d·1e5·friction(N)]/(4π),
    friction(N) = c_fr1·N² + c_fr2·N + c_fr3 with N = n_e/1000.
    """
    big_n = n_e / 1000.0
    friction = params.c_fr1 * big_n**2 + params.c_fr2 * big_n + params.c_fr3
    work_per_mg = (
        params.eta_igch * (1.0 - params.r_c ** (1.0 - params.gamma_cyl)) * 1e-6 * params.q_HV
    ) * params.n_cyl
    fuel: FloatArray = (4.0 * math.pi * torque + params.V_d * 1e5 * friction) / work_per_mg
    return fuel


def eudc_profile(
    dt: float = 0.02, *, truck: Truck | None = None, params: Parameters | None = None
) -> DriveProfile:
    """The EUDC (400 s) as engine speed and fuel for the truck, sampled every ``dt`` [s].

    Speed is linear between the cycle's breakpoints, the gear is the one engaged from the
    last breakpoint on.  The engine never runs below idle (clutch slip while pulling away);
    fuel is clipped to the envelope's 1–250 mg/cycle, with fuel cut (1 mg) on negative
    torque demand.

    Examples
    --------
    >>> p = eudc_profile(0.1)
    >>> round(float(p.n_e.min())), round(float(p.n_e.max()))
    (600, 1837)
    """
    if not (math.isfinite(dt) and 0.0 < dt <= 1.0):
        raise InvalidInputError(f"sample time dt must be in (0, 1] s, got {dt}")
    truck = Truck() if truck is None else truck
    params = load_parameters() if params is None else params
    t_pts, v_pts, gear_pts = _read_eudc()
    t = np.arange(0.0, t_pts[-1] + 0.5 * dt, dt)
    speed_kmh = np.interp(t, t_pts, v_pts)
    seg = np.clip(np.searchsorted(t_pts, t, side="right") - 1, 0, t_pts.size - 2)
    accel = (v_pts[seg + 1] - v_pts[seg]) / (t_pts[seg + 1] - t_pts[seg]) / 3.6
    gear = gear_pts[np.searchsorted(t_pts, t, side="right") - 1]
    v = speed_kmh / 3.6
    ratio = np.array([0.0, *truck.gear_ratios])[gear]
    wheel_rpm = v / truck.wheel_radius * 60.0 / (2.0 * math.pi)
    n_e = np.where(gear > 0, np.maximum(truck.idle_speed, wheel_rpm * ratio), truck.idle_speed)
    force = (
        truck.inertia_factor * truck.mass * accel
        + 0.5 * truck.air_density * truck.drag_area * v**2
        + truck.mass * truck.gravity * truck.rolling_resistance * (v > 0)
    )
    wheel_torque = force * truck.wheel_radius
    safe_ratio = np.where(gear > 0, ratio, 1.0)
    torque = np.where(
        gear > 0,
        np.where(
            wheel_torque >= 0,
            wheel_torque / (safe_ratio * truck.driveline_efficiency),
            wheel_torque * truck.driveline_efficiency / safe_ratio,
        ),
        0.0,
    )
    fuel = np.where(torque < 0, FUEL_RANGE[0], fuel_for_torque(torque, n_e, params))
    return DriveProfile(
        t=t,
        speed_kmh=speed_kmh,
        gear=gear,
        n_e=np.clip(n_e, *SPEED_RANGE),
        u_delta=np.clip(fuel, *FUEL_RANGE),
        torque=torque,
    )
