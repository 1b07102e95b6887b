"""The learned cost: an ensemble MLP from response features to the calibrator's grade.

Public API (see ``docs/interfaces.md``): :class:`LabelSet`, :class:`Comparisons`,
:func:`train_cost_model` with :class:`TrainConfig`, :class:`CostModel` (grade, badness,
uncertainty, metrics, artifact) and :func:`agreement` between and within raters.
"""

from mpctune.costmodel.agreement import Agreement, RaterConsistency, agreement, icc_2_1
from mpctune.costmodel.config import TrainConfig
from mpctune.costmodel.featureset import FeatureSetLike, FeatureSetRecord
from mpctune.costmodel.labels import Comparisons, LabelSet
from mpctune.costmodel.metrics import SplitMetrics
from mpctune.costmodel.model import CostModel, GradedRange, Prediction, TrainingRecord
from mpctune.costmodel.network import HIDDEN
from mpctune.costmodel.training import train_cost_model

__all__ = [
    "HIDDEN",
    "Agreement",
    "Comparisons",
    "CostModel",
    "FeatureSetLike",
    "FeatureSetRecord",
    "GradedRange",
    "LabelSet",
    "Prediction",
    "RaterConsistency",
    "SplitMetrics",
    "TrainConfig",
    "TrainingRecord",
    "agreement",
    "icc_2_1",
    "train_cost_model",
]
