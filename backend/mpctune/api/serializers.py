"""Records → response bodies (kept apart from the routes)."""

from __future__ import annotations

from functools import lru_cache
from typing import Any

import numpy as np

from mpctune.api import schemas
from mpctune.errors import InvalidInputError
from mpctune.labelling import LabellingProgress
from mpctune.store import (
    ComparisonRecord,
    ControllerSetRecord,
    CostModelRecord,
    JobRecord,
    LabelRecord,
    TrajectoryRecord,
    UserRecord,
    ValidationRecord,
)

_SERIES_KEYS = ("t", "boost", "boost_ref", "egr", "egr_ref")


def me(user: UserRecord) -> schemas.Me:
    return schemas.Me(id=user.id, name=user.name, role=user.role.value)


@lru_cache(maxsize=32)
def feature_labels(name: str, version: int, n: int) -> tuple[tuple[str, ...], tuple[str, ...]]:
    """Names and units of a stored feature vector (generic ``f<i>`` if the set is unknown)."""
    from mpctune.features import feature_set_by_name

    try:
        fs = feature_set_by_name(name, version)
    except InvalidInputError:
        fs = None
    if fs is None or len(fs.names) != n:
        return tuple(f"f{i}" for i in range(n)), ("",) * n
    return tuple(fs.names), tuple(fs.units)


def _floats(values: np.ndarray[Any, Any]) -> list[float]:
    return [float(v) for v in values.tolist()]


def item(trajectory: TrajectoryRecord, *, probe: bool, progress: LabellingProgress) -> schemas.Item:
    """The ``Item`` a calibrator grades.

    Built with ``model_construct`` (no validation): every field comes from a stored record
    whose arrays were checked on the way in, and this is the grading hot path.
    """
    tr = trajectory
    names, units = feature_labels(tr.feature_set, tr.feature_version, len(tr.features))
    series = schemas.Series.model_construct(
        t=tr.t.tolist(),
        y1=tr.y_norm[:, 0].tolist(),
        y2=tr.y_norm[:, 1].tolist(),
        y1_phys=tr.y_phys[:, 0].tolist(),
        y2_phys=tr.y_phys[:, 1].tolist(),
        r_phys=tr.reference.tolist(),
        y0_phys=tr.y0.tolist(),
        u=None if tr.u is None else tr.u.T.tolist(),
    )
    return schemas.Item.model_construct(
        trajectory_id=tr.id,
        region=tr.region,
        source=tr.source.value,
        probe=probe,
        series=series,
        features=schemas.FeatureValues.model_construct(
            names=list(names), values=_floats(tr.features), units=list(units)
        ),
        progress=schemas.Progress.model_construct(
            graded_by_me=progress.graded_by_me,
            graded_total=progress.graded_total,
            needed_for_model=progress.needed_for_model,
        ),
    )


def label(record: LabelRecord) -> schemas.Label:
    return schemas.Label(
        id=record.id,
        trajectory_id=record.trajectory_id,
        user_id=record.user_id,
        grade=record.grade,
        kind=record.kind.value,
        client_key=record.client_key,
        time_taken_ms=record.time_taken_ms,
        created_at=record.created_at,
    )


LABEL_COLUMNS = (
    "id",
    "trajectory_id",
    "user_id",
    "grade",
    "kind",
    "client_key",
    "time_taken_ms",
    "created_at",
)


def labels_csv(records: list[LabelRecord]) -> str:
    """CSV export of labels, one row each, header :data:`LABEL_COLUMNS`."""
    import csv
    import io

    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(LABEL_COLUMNS)
    for r in records:
        writer.writerow(
            [
                r.id,
                r.trajectory_id,
                "" if r.user_id is None else r.user_id,
                repr(r.grade),
                r.kind.value,
                r.client_key,
                "" if r.time_taken_ms is None else r.time_taken_ms,
                r.created_at.isoformat(),
            ]
        )
    return buffer.getvalue()


def comparison(record: ComparisonRecord) -> schemas.ComparisonOut:
    return schemas.ComparisonOut(
        id=record.id,
        a_id=record.a_id,
        b_id=record.b_id,
        user_id=record.user_id,
        outcome=record.outcome.value,
        client_key=record.client_key,
        created_at=record.created_at,
    )


def job(record: JobRecord) -> schemas.Job:
    return schemas.Job(
        id=record.id,
        kind=record.kind,
        params=record.params,
        status=record.status.value,
        progress=record.progress,
        message=record.message,
        error=record.error,
        result=record.result,
        created_at=record.created_at,
        started_at=record.started_at,
        finished_at=record.finished_at,
        submitted_by=record.submitted_by,
    )


def job_detail(record: JobRecord) -> schemas.Job:
    """A job as its own routes show it: with its client key and who cancelled it."""
    return job(record).model_copy(
        update={
            "client_key": record.client_key,
            "cancel_requested": record.cancel_requested,
            "cancelled_by": record.cancelled_by,
        }
    )


def cost_model_summary(record: CostModelRecord) -> schemas.CostModelSummary:
    return schemas.CostModelSummary(
        id=record.id,
        name=record.name,
        version=record.version,
        feature_set=record.feature_set,
        metrics=record.metrics,
        created_at=record.created_at,
        n_labels=record.n_labels,
    )


def _provenance(record: ControllerSetRecord) -> schemas.ControllerProvenance:
    data = dict(record.provenance)
    data.setdefault("cost_model_id", record.cost_model_id)
    return schemas.ControllerProvenance.model_validate(data)


def controller_summary(
    record: ControllerSetRecord, latest: ValidationRecord | None = None
) -> schemas.ControllerSummary:
    """A set in the list; ``latest`` its newest validation, if any."""
    verdict = None if latest is None else latest.summary.get("verdict")
    return schemas.ControllerSummary(
        id=record.id,
        created_at=record.created_at,
        job_id=record.job_id,
        cost_model_id=record.cost_model_id,
        provenance=_provenance(record),
        n_regions=len(record.regions),
        validated=record.validation is not None or latest is not None,
        fit_to_deploy=None if verdict is None else verdict.get("fit_to_deploy"),
    )


def validation_summary(record: ValidationRecord) -> schemas.ValidationSummary:
    """A validation in a list: its plants and verdict."""
    verdict = record.summary.get("verdict") or {}
    return schemas.ValidationSummary(
        id=record.id,
        controller_set_id=record.controller_set_id,
        job_id=record.job_id,
        created_at=record.created_at,
        plants=record.plants,
        legacy=bool(record.summary.get("legacy", False)),
        fit_to_deploy=verdict.get("fit_to_deploy"),
        reasons=list(verdict.get("reasons", [])),
    )


def validation_detail(
    record: ValidationRecord, *, include_series: bool = False
) -> schemas.ValidationDetail:
    """A validation's figures (and plot series if asked and stored)."""
    s = record.summary
    verdict = s.get("verdict")
    return schemas.ValidationDetail(
        **validation_summary(record).model_dump(),
        verdict=None if verdict is None else schemas.Verdict.model_validate(verdict),
        regions=list(s.get("regions", [])),
        eudc=bool(s.get("eudc", True)),
        weight_sets=list(s.get("weight_sets", ["tuned"])),
        cost_model_id=s.get("cost_model_id"),
        previous_controller_set_id=s.get("previous_controller_set_id"),
        features=dict(s.get("features", {})),
        per_plant=dict(s.get("per_plant", {})),
        notes=list(s.get("notes", [])),
        series=record.series if include_series else None,
    )


def _eigenvalues(entry: dict[str, Any]) -> schemas.Eigenvalues:
    given = entry.get("eigenvalues") or {}
    return schemas.Eigenvalues(
        **{
            name: given.get(name)
            or np.linalg.eigvalsh(np.asarray(entry[name], dtype=np.float64)).tolist()
            for name in ("P", "Q", "R")
        }
    )


def _region(entry: dict[str, Any]) -> schemas.RegionController:
    return schemas.RegionController(
        region=int(entry["region"]),
        theta=[float(v) for v in entry["theta"]],
        P=entry["P"],
        Q=entry["Q"],
        R=entry["R"],
        eigenvalues=_eigenvalues(entry),
        score_default=entry.get("score_default"),
        score_tuned=entry.get("score_tuned"),
    )


def controller_detail(
    record: ControllerSetRecord, validations: list[ValidationRecord]
) -> schemas.ControllerDetail:
    """A controller set with its validations (newest first, series left out); the latest
    one's verdict and figures; the old single slot without its long series."""
    validation = None
    if record.validation is not None:
        validation = {k: v for k, v in record.validation.items() if k not in _SERIES_KEYS}
    latest = validation_detail(validations[0]) if validations else None
    return schemas.ControllerDetail(
        id=record.id,
        created_at=record.created_at,
        provenance=_provenance(record),
        regions=[_region(e) for e in sorted(record.regions, key=lambda e: int(e["region"]))],
        validation=validation,
        verdict=None if latest is None else latest.verdict,
        latest_validation=latest,
        validations=[validation_summary(v) for v in validations],
    )


def _nan(value: Any) -> float:
    return float("nan") if value is None else float(value)


def validation_mat(regions: list[int], latest: ValidationRecord | None) -> dict[str, Any]:
    """The .mat fields of the latest validation (NaN / empty when there is none).

    ``fit_to_deploy`` 1 / 0 / NaN (no verdict); ``verdict_reasons`` cell of strings;
    ``validation`` struct: ``id``, ``plants`` (cell, n_p), ``grades`` k×3×n_p (tuned,
    default, previous predicted grade per region and plant), ``egr_rms`` and
    ``boost_rms_kpa`` n_p×2 (tuned, default EUDC RMS errors), ``egr_rms_ratio`` n_p×1.
    """
    summary = {} if latest is None else latest.summary
    verdict = summary.get("verdict") or {}
    plants = [] if latest is None else latest.plants
    per_plant = summary.get("per_plant", {})
    grades = np.full((len(regions), 3, len(plants)), np.nan)
    egr, boost = np.full((len(plants), 2), np.nan), np.full((len(plants), 2), np.nan)
    ratio = np.full((len(plants), 1), np.nan)
    for j, plant in enumerate(plants):
        figures = per_plant.get(plant) or {}
        for i, region in enumerate(regions):
            entry = (figures.get("regions") or {}).get(str(region)) or {}
            for w, name in enumerate(("tuned", "default", "previous")):
                grades[i, w, j] = _nan((entry.get(name) or {}).get("grade"))
        eudc = figures.get("eudc") or {}
        for w, name in enumerate(("tuned", "default")):
            tracking = eudc.get(name) or {}
            egr[j, w] = _nan(tracking.get("egr_rms"))
            boost[j, w] = _nan(tracking.get("boost_rms_kpa"))
        ratio[j, 0] = _nan(eudc.get("egr_rms_ratio"))
    return {
        "fit_to_deploy": _nan(verdict.get("fit_to_deploy")),
        "verdict_reasons": np.array(list(verdict.get("reasons", [])), dtype=object),
        "validation": {
            "id": _nan(None if latest is None else latest.id),
            "plants": np.array(plants, dtype=object),
            "grades": grades,
            "egr_rms": egr,
            "boost_rms_kpa": boost,
            "egr_rms_ratio": ratio,
        },
    }


def controller_mat(record: ControllerSetRecord, latest: ValidationRecord | None = None) -> bytes:
    """MATLAB v5 file: ``P`` 4×4×k, ``Q`` 4×4×k, ``R`` 3×3×k, ``theta`` k×2, ``scores`` k×2
    (default, tuned; NaN when unknown), ``regions`` k×1, for the k stored regions; plus the
    latest validation's verdict and per-plant figures (:func:`validation_mat`)."""
    import io

    from scipy.io import savemat

    entries = sorted(record.regions, key=lambda e: int(e["region"]))

    def stack(name: str) -> np.ndarray[Any, Any]:
        return np.stack([np.asarray(e[name], dtype=np.float64) for e in entries], axis=-1)

    buffer = io.BytesIO()
    savemat(
        buffer,
        {
            "P": stack("P"),
            "Q": stack("Q"),
            "R": stack("R"),
            "theta": np.array([e["theta"] for e in entries], dtype=np.float64),
            "scores": np.array(
                [[_nan(e.get("score_default")), _nan(e.get("score_tuned"))] for e in entries]
            ),
            "regions": np.array([[int(e["region"])] for e in entries], dtype=np.float64),
            "controller_set_id": float(record.id),
            **validation_mat([int(e["region"]) for e in entries], latest),
        },
        do_compression=True,
    )
    return buffer.getvalue()
