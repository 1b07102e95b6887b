"""A controller set as an ASAM DCM 2.0 file (the text format INCA and CANape import).

Per region ``k`` (two-digit index), three value blocks ``FESTWERTEBLOCK <name> <nx> @ <ny>``
with one ``WERT`` line per matrix row, and the region's operating point as a two-value block:

============================ ======= ===========================================
name                         size    meaning
============================ ======= ===========================================
``MPCTUNE_P_R<k>``           4 @ 4   terminal state weight P (p_im p_em W_c F_egr)
``MPCTUNE_Q_R<k>``           4 @ 4   state weight Q
``MPCTUNE_R_R<k>``           3 @ 3   input-rate weight R (u_thr u_egr u_vgt)
``MPCTUNE_THETA_R<k>``       2       operating point: n_e [rpm], u_delta [mg]
============================ ======= ===========================================

Weights are dimensionless (``EINHEIT_W "-"``: they act on the MPC's scaled variables).
Numbers are written with 17 significant digits, so reading the file back gives the stored
float64 matrices exactly.
"""

from __future__ import annotations

from collections.abc import Sequence

from mpctune.features import INPUTS
from mpctune.plant.envelope import STATE_NAMES as PLANT_STATES
from mpctune.store import ControllerSetRecord

#: The MPC's four states and three inputs, in matrix order (named in each LANGNAME).
STATE_NAMES = tuple(name.split(" ")[0] for name in PLANT_STATES)
INPUT_NAMES = INPUTS
_MATRICES = (
    ("P", "terminal state weight", STATE_NAMES),
    ("Q", "state weight", STATE_NAMES),
    ("R", "input-rate weight", INPUT_NAMES),
)


def dcm_name(matrix: str, region: int) -> str:
    """The DCM label of one matrix of one region, e.g. ``MPCTUNE_Q_R03``."""
    return f"MPCTUNE_{matrix}_R{region:02d}"


def _number(value: float) -> str:
    return format(float(value), ".17g")


def _quote(text: str) -> str:
    # DCM strings are double-quoted; a quote inside is not representable, so it is replaced.
    return '"' + text.replace('"', "'") + '"'


def _block(name: str, rows: Sequence[Sequence[float]], long_name: str, unit: str) -> list[str]:
    nx = len(rows[0])
    head = f"FESTWERTEBLOCK {name} {nx}" + (f" @ {len(rows)}" if len(rows) > 1 else "")
    lines = [
        head,
        f"   LANGNAME {_quote(long_name)}",
        "   FUNKTION MPCTUNE",
        f"   EINHEIT_W {_quote(unit)}",
    ]
    lines += ["   WERT " + " ".join(_number(v) for v in row) for row in rows]
    return [*lines, "END", ""]


def controller_dcm(record: ControllerSetRecord) -> str:
    """The DCM text of a controller set (blocks as in the module docstring)."""
    entries = sorted(record.regions, key=lambda e: int(e["region"]))
    lines = [
        f"* mpctune controller set {record.id}: switched-MPC weights per operating region",
        f"* provenance: {', '.join(f'{k}={v}' for k, v in sorted(record.provenance.items()))}",
        "KONSERVIERUNG_FORMAT 2.0",
        "",
        "FUNKTIONEN",
        f'   FKT MPCTUNE "" {_quote(f"mpctune controller set {record.id}")}',
        "END",
        "",
    ]
    for entry in entries:
        region = int(entry["region"])
        for matrix, meaning, names in _MATRICES:
            text = f"{matrix} ({meaning}), region {region}, order {' '.join(names)}"
            lines += _block(dcm_name(matrix, region), entry[matrix], text, "-")
        n_e, u_delta = (float(v) for v in entry["theta"])
        lines += _block(
            dcm_name("THETA", region),
            [[n_e, u_delta]],
            f"operating point of region {region}: n_e [rpm], u_delta [mg]",
            "rpm, mg",
        )
    return "\n".join(lines)
