"""Transfer learning between cities: similarity of cities and selection of a source model (docs/method.md §4)."""

from uav_tl.transfer.similarity import (
    FACTORS,
    Decision,
    Normalisers,
    SimilarityWeights,
    composite,
    factor_scores,
    feature_matrix,
    fit_weights,
    select,
    similarity,
)

__all__ = [
    "FACTORS",
    "Decision",
    "Normalisers",
    "SimilarityWeights",
    "composite",
    "factor_scores",
    "feature_matrix",
    "fit_weights",
    "select",
    "similarity",
]
