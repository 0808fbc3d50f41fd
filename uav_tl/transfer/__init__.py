"""Transfer learning between cities (docs/method.md §4): the command line's config, similarity of
cities, the strategies that pick a source model, fine-tuning, and a run recorded in the library."""

from uav_tl.transfer.config import STRATEGIES, ExperimentConfig, FineTuneConfig, LibraryConfig, StrategyConfig
from uav_tl.transfer.finetune import FineTune, finetune_dip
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
from uav_tl.transfer.strategies import StartingPoint, StartRequest, resolve_start, run_experiment

__all__ = [
    "STRATEGIES",
    "ExperimentConfig",
    "FineTune",
    "FineTuneConfig",
    "LibraryConfig",
    "StartRequest",
    "StartingPoint",
    "StrategyConfig",
    "finetune_dip",
    "resolve_start",
    "run_experiment",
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
