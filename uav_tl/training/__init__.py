"""Training runs: the `Experiment` (one run, from setup to results), its config, the factory of
world + agent + evaluator + collector, evaluation against the optimum, checkpoints, loggers, callbacks."""

from uav_tl.training.callbacks import Callback, StopAfterEpisodes
from uav_tl.training.checkpoint import CheckpointError
from uav_tl.training.evaluation import EvalConfig, Evaluator
from uav_tl.training.experiment import Experiment, RunConfig, TrainConfig
from uav_tl.training.factory import RunParts, make_run
from uav_tl.training.logging import LOGGERS, LoggerConfig

__all__ = [
    "LOGGERS",
    "Callback",
    "CheckpointError",
    "EvalConfig",
    "Evaluator",
    "Experiment",
    "LoggerConfig",
    "RunConfig",
    "RunParts",
    "StopAfterEpisodes",
    "TrainConfig",
    "make_run",
]
