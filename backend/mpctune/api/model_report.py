"""Cost-model detail as the API shows it: the stored summary and the labelling service's
report (:func:`mpctune.labelling.model_report`)."""

from __future__ import annotations

from mpctune.api import schemas
from mpctune.api.serializers import cost_model_summary
from mpctune.labelling import ModelReport
from mpctune.store import CostModelRecord


def cost_model_detail(record: CostModelRecord, report: ModelReport) -> schemas.CostModelDetail:
    """Everything the models page shows about one cost model."""
    predictions = report.predictions
    return schemas.CostModelDetail(
        **cost_model_summary(record).model_dump(),
        provenance=record.provenance,
        predictions=schemas.Predictions(
            given=list(predictions.given),
            predicted=list(predictions.predicted),
            split=list(predictions.split),
        ),
        raters=[
            schemas.Rater(
                user_id=r.user_id,
                name=r.name,
                n_labels=r.n_labels,
                self_consistency=r.self_consistency,
            )
            for r in report.raters
        ],
        agreement=report.agreement,
    )
