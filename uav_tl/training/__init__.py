"""Training runs: the `Experiment`, evaluation against the optimum, checkpoints, loggers, callbacks."""

from uav_tl.training.callbacks import Callback, StopAfterEpisodes
from uav_tl.training.checkpoint import CheckpointError
from uav_tl.training.evaluation import EvalConfig, Evaluator
from uav_tl.training.experiment import (
    Experiment,
    ExperimentConfig,
    FineTuneConfig,
    LibraryConfig,
    StrategyConfig,
    TrainConfig,
)
from uav_tl.training.logging import LoggerConfig

__all__ = [
    "Callback",
    "CheckpointError",
    "EvalConfig",
    "Evaluator",
    "Experiment",
    "ExperimentConfig",
    "FineTuneConfig",
    "LibraryConfig",
    "LoggerConfig",
    "StopAfterEpisodes",
    "StrategyConfig",
    "TrainConfig",
]
