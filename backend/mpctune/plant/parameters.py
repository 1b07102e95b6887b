"""The Wahlström–Eriksson parameter set and its packed float64 vector for compiled kernels.

:class:`Parameters` holds the published mean-value-model constants (SI units, actuator
positions in % open) plus the project's own additions marked *(ours)* in the plant spec
(throttle orifice, compressor-flow time constant, integration sub-step).  Numba kernels take
the flat vector :func:`params_vector` returns; the position of every constant in it is the
module constant of the same name in upper case (``C_PA``, ``R_A``, ...), fixed by
:data:`VECTOR_NAMES`.

The kernels read these indices as compile-time constants; numba's own cache would not notice
a layout change here, so :mod:`mpctune._numba_cache` keys every kernel's cache on the sources
of the modules it imports, this one included.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
from dataclasses import dataclass
from functools import lru_cache
from importlib import resources
from typing import Any

import numpy as np
import numpy.typing as npt

from mpctune.errors import InvalidInputError

FloatArray = npt.NDArray[np.float64]

# Layout of the packed parameter vector; the constants below index into it.
VECTOR_NAMES: tuple[str, ...] = (
    "c_pa", "c_pe", "R_a", "R_e", "c_va", "gamma_a", "gamma_e", "gamma_cyl",
    "T_amb", "p_amb", "V_im", "T_im", "V_em", "r_c", "V_d", "q_HV", "AFs", "n_cyl",
    "T_w", "d_pipe", "l_pipe", "n_pipe", "R_c", "c_psi2", "c_phi2",
    "c_wpsi1", "c_wpsi2", "c_wpsi3", "c_wphi1", "c_wphi2", "c_wphi3",
    "Q_c11", "Q_c12", "Q_c22", "eta_cmax", "W_copt", "pi_copt", "c_pi",
    "c_vol1", "c_vol2", "c_vol3", "eta_sc", "x_cv", "h_tot", "eta_igch",
    "A_egrmax", "Pi_egropt", "c_egr1", "c_egr2", "c_egr3", "tau_degr",
    "tau_egr1", "tau_egr2", "K_egr",
    "A_vgtmax", "R_t", "BSR_opt", "c_m1", "c_m2", "c_m3", "omega_tlin", "c_mlin",
    "eta_tmmax", "K_t", "c_f1", "c_f2", "c_vgt1", "c_vgt2", "tau_vgt", "tau_dvgt",
    "J_t", "X_Oc", "c_fr1", "c_fr2", "c_fr3",
    "A_thmax", "C_d", "tau_tc", "omega_lo", "omega_hi", "max_substep",
)  # fmt: skip

(
    C_PA, C_PE, R_A, R_E, C_VA, GAMMA_A, GAMMA_E, GAMMA_CYL,
    T_AMB, P_AMB, V_IM, T_IM, V_EM, R_C_RATIO, V_D, Q_HV, AFS, N_CYL,
    T_W, D_PIPE, L_PIPE, N_PIPE, R_C, C_PSI2, C_PHI2,
    C_WPSI1, C_WPSI2, C_WPSI3, C_WPHI1, C_WPHI2, C_WPHI3,
    Q_C11, Q_C12, Q_C22, ETA_CMAX, W_COPT, PI_COPT, C_PI,
    C_VOL1, C_VOL2, C_VOL3, ETA_SC, X_CV, H_TOT, ETA_IGCH,
    A_EGRMAX, PI_EGROPT, C_EGR1, C_EGR2, C_EGR3, TAU_DEGR,
    TAU_EGR1, TAU_EGR2, K_EGR,
    A_VGTMAX, R_T, BSR_OPT, C_M1, C_M2, C_M3, OMEGA_TLIN, C_MLIN,
    ETA_TMMAX, K_T, C_F1, C_F2, C_VGT1, C_VGT2, TAU_VGT, TAU_DVGT,
    J_T, X_OC, C_FR1, C_FR2, C_FR3,
    A_THMAX, C_D, TAU_TC, OMEGA_LO, OMEGA_HI, MAX_SUBSTEP,
) = range(len(VECTOR_NAMES))  # fmt: skip

N_PARAMS = len(VECTOR_NAMES)


@dataclass(frozen=True)
class Parameters:
    """Constants of the air-path model, SI units (Pa, K, m³, kg/s, rad/s, J/(kg K), s).

    Field names follow the plant spec (``r_c`` is the compression ratio, ``R_c`` the
    compressor radius [m]).  The last six fields are the project's additions: throttle
    maximum area ``A_thmax`` [m²] and discharge coefficient ``C_d``, compressor-flow time
    constant ``tau_tc`` [s], the turbo-speed bracket ``omega_lo``/``omega_hi`` [rad/s] of the
    W_c* root solve and the largest RK4 sub-step ``max_substep`` [s].
    """

    c_pa: float
    c_pe: float
    R_a: float
    R_e: float
    c_va: float
    gamma_a: float
    gamma_e: float
    gamma_cyl: float
    T_amb: float
    p_amb: float
    V_im: float
    T_im: float
    V_em: float
    r_c: float
    V_d: float
    q_HV: float  # noqa: N815 - the spec's name
    AFs: float
    n_cyl: float
    T_w: float
    d_pipe: float
    l_pipe: float
    n_pipe: float
    R_c: float
    c_psi2: float
    c_phi2: float
    c_wpsi1: float
    c_wpsi2: float
    c_wpsi3: float
    c_wphi1: float
    c_wphi2: float
    c_wphi3: float
    Q_c11: float
    Q_c12: float
    Q_c22: float
    eta_cmax: float
    W_copt: float
    pi_copt: float
    c_pi: float
    c_vol1: float
    c_vol2: float
    c_vol3: float
    eta_sc: float
    x_cv: float
    h_tot: float
    eta_igch: float
    A_egrmax: float
    Pi_egropt: float
    c_egr1: float
    c_egr2: float
    c_egr3: float
    tau_degr: float
    tau_egr1: float
    tau_egr2: float
    K_egr: float
    A_vgtmax: float
    R_t: float
    BSR_opt: float
    c_m1: float
    c_m2: float
    c_m3: float
    omega_tlin: float
    c_mlin: float
    eta_tmmax: float
    K_t: float
    c_f1: float
    c_f2: float
    c_vgt1: float
    c_vgt2: float
    tau_vgt: float
    tau_dvgt: float
    J_t: float
    X_Oc: float
    c_fr1: float
    c_fr2: float
    c_fr3: float
    A_thmax: float = 3.0e-3
    C_d: float = 0.9
    tau_tc: float = 0.15
    omega_lo: float = 300.0
    omega_hi: float = 16000.0
    max_substep: float = 0.01

    def __post_init__(self) -> None:
        for field in dataclasses.fields(self):
            value = getattr(self, field.name)
            if not math.isfinite(value):
                raise InvalidInputError(f"parameter {field.name} must be finite, got {value}")

    def replace(self, **changes: float) -> Parameters:
        """A copy with some constants changed (e.g. ``params.replace(tau_tc=0.2)``)."""
        return dataclasses.replace(self, **changes)

    def fingerprint(self) -> str:
        """SHA-256 hex digest of the packed vector: a cache key for derived data."""
        return hashlib.sha256(params_vector(self).tobytes()).hexdigest()


def _from_json(raw: dict[str, Any]) -> Parameters:
    """Map the published JSON layout (vectors, the Q_c matrix) onto :class:`Parameters`."""
    flat: dict[str, float] = {}
    for key, value in raw.items():
        if key.startswith("_") or isinstance(value, list):
            continue
        flat[key] = float(value)
    renames = {"w_copt": "W_copt", "PI_egropt": "Pi_egropt", "w_tlin": "omega_tlin"}
    for old, new in renames.items():
        flat[new] = flat.pop(old)
    flat["gamma_cyl"] = flat.pop("gamma_c")
    vectors = {
        "c_wpsi": raw["c_wpsiVec"],
        "c_wphi": raw["c_wphiVec"],
        "c_vol": raw["c_volVec"],
        "c_egr": raw["c_egr"],
        "c_m": raw["c_mVec"],
        "c_fr": raw["c_fricVec"],
    }
    for stem, values in vectors.items():
        for i, value in enumerate(values, start=1):
            flat[f"{stem}{i}"] = float(value)
    q_c = raw["Q_c"]
    flat.update(Q_c11=float(q_c[0][0]), Q_c12=float(q_c[0][1]), Q_c22=float(q_c[1][1]))
    names = {f.name for f in dataclasses.fields(Parameters)}
    return Parameters(**{k: v for k, v in flat.items() if k in names})


@lru_cache(maxsize=1)
def load_parameters() -> Parameters:
    """The packaged Wahlström–Eriksson parameter set with the project's additions.

    Returns
    -------
    Parameters
        Frozen; use :meth:`Parameters.replace` for variants.

    Examples
    --------
    >>> p = load_parameters()
    >>> round(p.p_amb)
    101111
    """
    text = (
        resources.files("mpctune.plant")
        .joinpath("data/wahlstrom-eriksson-parameters.json")
        .read_text(encoding="utf-8")
    )
    return _from_json(json.loads(text))


def params_vector(params: Parameters | None = None) -> FloatArray:
    """Pack ``params`` (default: :func:`load_parameters`) into the kernels' float64 vector.

    Returns
    -------
    ndarray, shape (N_PARAMS,)
        Entry ``k`` is the constant ``VECTOR_NAMES[k]``; a fresh copy on each call.
    """
    params = load_parameters() if params is None else params
    return np.array([getattr(params, name) for name in VECTOR_NAMES], dtype=np.float64)
