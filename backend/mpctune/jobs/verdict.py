"""Whether a validated controller set is fit to deploy, with the reasons why not.

The rule looks at the higher-fidelity plant (:data:`HIGH_FIDELITY_PLANT`, the engine's
stand-in): a set tuned on the design model that does worse there than the default weights,
or whose responses there oscillate or chatter, is **not fit to deploy**.  Precisely, on that
plant, for every validated region:

- the tuned set's learned cost (the set's own cost model; validations stored before it
  existed: the predicted grade) is worse than the default weights' by more than
  :data:`GRADE_MARGIN` grade points (the cost keeps ordering responses beyond anything
  graded, where every predicted grade is about 0), or
- the tuned response carries a failure flag of a kind in :data:`UNFIT_FLAG_KINDS`
  (``"<output>:<kind>"``, as :attr:`mpctune.features.Failure.flags` labels them), or
- the tuned response could not be simulated;

and over the EUDC: the tuned set's EGR-rate RMS tracking error exceeds the default weights'
(ratio tuned/default > :data:`MAX_EGR_RMS_RATIO`).

Any of these makes the set unfit; each becomes one reason naming plant, region and measure.
Without the higher-fidelity plant among the validated plants there is no verdict
(``fit_to_deploy`` None).  A verdict over a subset of regions, or without the EUDC, is
marked ``complete: False``: an unfit finding still stands, a fit one covers only what ran.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

JSON = dict[str, Any]

HIGH_FIDELITY_PLANT = "wahlstrom"
#: Predicted-grade deficit (grade points on the 0-10 scale) tolerated before a region counts
#: as worse than the default weights: about the spread of one calibrator's repeated grades,
#: so model noise alone does not condemn a set.
GRADE_MARGIN = 0.5
#: Largest tolerated EUDC EGR-rate RMS error of the tuned set relative to the default's.
MAX_EGR_RMS_RATIO = 1.0
#: Failure kinds that make a response unusable on the engine.
UNFIT_FLAG_KINDS = ("oscillating", "chattering")


def unfit_flags(flags: Sequence[str]) -> list[str]:
    """The flags among ``flags`` (``"y2:chattering"`` ...) whose kind makes a set unfit.

    Examples
    --------
    >>> unfit_flags(["y1:not_settled", "y2:chattering", "y1:oscillating"])
    ['y2:chattering', 'y1:oscillating']
    """
    return [f for f in flags if f.rpartition(":")[2] in UNFIT_FLAG_KINDS]


def _region_reasons(plant: str, region: str, entry: Mapping[str, Any]) -> list[str]:
    tuned, default = entry.get("tuned") or {}, entry.get("default") or {}
    reasons: list[str] = []
    if tuned.get("error"):
        reasons.append(f"{plant}, region {region}: tuned response failed ({tuned['error']})")
        return reasons
    c_tuned, c_default = tuned.get("cost"), default.get("cost")
    g_tuned, g_default = tuned.get("grade"), default.get("grade")
    if c_tuned is not None and c_default is not None:
        if c_tuned > c_default + GRADE_MARGIN:
            reasons.append(
                f"{plant}, region {region}: learned cost {c_tuned:.2f} > default "
                f"{c_default:.2f} (margin {GRADE_MARGIN})"
            )
    elif g_tuned is not None and g_default is not None and g_tuned < g_default - GRADE_MARGIN:
        reasons.append(
            f"{plant}, region {region}: predicted grade {g_tuned:.2f} < default "
            f"{g_default:.2f} (margin {GRADE_MARGIN})"
        )
    bad = unfit_flags(tuned.get("flags") or [])
    if bad:
        reasons.append(f"{plant}, region {region}: tuned response flagged {', '.join(bad)}")
    return reasons


def _eudc_reasons(plant: str, eudc: Mapping[str, Any] | None) -> list[str]:
    if not eudc:
        return []
    if eudc.get("tuned_error"):
        return [f"{plant}, EUDC: tuned run failed ({eudc['tuned_error']})"]
    ratio = eudc.get("egr_rms_ratio")
    if ratio is not None and ratio > MAX_EGR_RMS_RATIO:
        tuned, default = eudc["tuned"]["egr_rms"], eudc["default"]["egr_rms"]
        return [
            f"{plant}, EUDC: EGR-rate RMS error {tuned:.4f} is {ratio:.2f}x the default "
            f"weights' {default:.4f}"
        ]
    return []


def verdict(per_plant: Mapping[str, Mapping[str, Any]], *, regions_complete: bool) -> JSON:
    """The verdict over a validation's per-plant figures.

    Parameters
    ----------
    per_plant : mapping plant name -> figures
        ``{"regions": {"<i>": {"tuned": {"grade", "flags", "error"}, "default": {...}}},
        "eudc": {"tuned": Tracking dict, "default": ..., "egr_rms_ratio": float} or None}``
        as :func:`mpctune.jobs.validate.validate_task` builds it.
    regions_complete : bool
        Whether all twelve regions were validated.

    Returns
    -------
    dict
        ``{"fit_to_deploy": bool | None, "reasons": [str], "complete": bool, "plant": str,
        "rule": {...}}``; ``reasons`` is empty exactly when the set is fit.
    """
    rule = {
        "grade_margin": GRADE_MARGIN,
        "max_egr_rms_ratio": MAX_EGR_RMS_RATIO,
        "unfit_flag_kinds": list(UNFIT_FLAG_KINDS),
    }
    plant = HIGH_FIDELITY_PLANT
    figures = per_plant.get(plant)
    if figures is None:
        return {
            "fit_to_deploy": None,
            "reasons": [f"not validated on the higher-fidelity plant {plant}"],
            "complete": False,
            "plant": plant,
            "rule": rule,
        }
    reasons: list[str] = []
    for region, entry in sorted(figures.get("regions", {}).items(), key=lambda kv: int(kv[0])):
        reasons.extend(_region_reasons(plant, region, entry))
    eudc = figures.get("eudc")
    reasons.extend(_eudc_reasons(plant, eudc))
    return {
        "fit_to_deploy": not reasons,
        "reasons": reasons,
        "complete": regions_complete and eudc is not None,
        "plant": plant,
        "rule": rule,
    }
