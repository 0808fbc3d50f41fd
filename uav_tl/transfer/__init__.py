"""Transfer learning between cities (docs/method.md §4): the command line's config, similarity of
cities, the strategies that pick a source model, fine-tuning, a run recorded in the library, and a
model's zero-shot evaluation in a city.

Names load on first use (:mod:`uav_tl.lazy`): the command line's schema
(:mod:`uav_tl.transfer.config`) is read without torch."""

from uav_tl.lazy import lazy_exports

__getattr__, __dir__, __all__ = lazy_exports(
    __name__,
    {
        "uav_tl.transfer.config": [
            "STRATEGIES",
            "ExperimentConfig",
            "FineTuneConfig",
            "LibraryConfig",
            "StrategyConfig",
        ],
        "uav_tl.transfer.finetune": ["FineTune", "finetune_dip"],
        "uav_tl.transfer.similarity": [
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
        ],
        "uav_tl.transfer.strategies": ["StartRequest", "StartingPoint", "resolve_start", "run_experiment"],
        "uav_tl.transfer.zero_shot": ["entry_run_config", "evaluate_zero_shot"],
    },
)
