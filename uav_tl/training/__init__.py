"""Training runs: the `Experiment` (one run, from setup to results), its config, the factory of
world + agent + evaluator + collector, evaluation against the optimum, checkpoints, loggers, callbacks.

Names load on first use (:mod:`uav_tl.lazy`): the typed config (:mod:`uav_tl.training.config`)
is read without torch."""

from uav_tl.lazy import lazy_exports

__getattr__, __dir__, __all__ = lazy_exports(
    __name__,
    {
        "uav_tl.training.callbacks": ["Callback", "StopAfterEpisodes"],
        "uav_tl.training.checkpoint": ["CheckpointError"],
        "uav_tl.training.config": ["LOGGERS", "EvalConfig", "LoggerConfig", "RunConfig", "TrainConfig"],
        "uav_tl.training.evaluation": ["Evaluator"],
        "uav_tl.training.experiment": ["Experiment"],
        "uav_tl.training.factory": ["RunParts", "TrainingLoop", "make_run"],
    },
)
