"""Step-response features (the paper's Sec. III-C-1): named, versioned, continuous, robust.

Public API: :class:`FeatureSet`, :data:`PAPER_8`, :data:`EXTENDED` (default),
:func:`step_features`, :func:`series_features` (physical series),
:func:`response_features`, :func:`feature_matrix`,
:class:`Features`, :class:`Failure`.  Definitions and units are documented in
:mod:`mpctune.features.extract`; failure rules in :mod:`mpctune.features.failure`.
"""

import mpctune._numba_cache  # noqa: F401  (before any kernel is decorated: keys their caches)
from mpctune.features.definitions import (
    EXTENDED,
    FEATURE_SETS,
    INPUTS,
    OUTPUTS,
    PAPER_8,
    FeatureParams,
    FeatureSet,
    feature_set_by_name,
    make_feature_set,
)
from mpctune.features.extract import (
    EFFORT_SCALE,
    Features,
    ResponseLike,
    feature_matrix,
    features_from_mapping,
    response_features,
    series_features,
    step_features,
)
from mpctune.features.failure import Failure, detect_failure

__all__ = [
    "EFFORT_SCALE",
    "EXTENDED",
    "FEATURE_SETS",
    "INPUTS",
    "OUTPUTS",
    "PAPER_8",
    "Failure",
    "FeatureParams",
    "FeatureSet",
    "Features",
    "ResponseLike",
    "detect_failure",
    "feature_matrix",
    "feature_set_by_name",
    "features_from_mapping",
    "make_feature_set",
    "response_features",
    "series_features",
    "step_features",
]
