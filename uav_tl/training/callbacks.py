"""Callbacks: extension points of :class:`~uav_tl.training.experiment.Experiment`."""

from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from tensordict import TensorDictBase

    from uav_tl.training.experiment import Experiment


class Callback:
    """Override any hook; each receives the experiment first. In the order they are called:

    * ``on_setup``: everything is built (world, agent, collector; a resumed run restored);
    * ``on_run_start``: before the first collection of :meth:`Experiment.run`;
    * ``on_collected``: a batch was collected and counted, epsilon set by the schedule, before the
      agent stores it and learns (may change epsilon, or set ``experiment.learning_paused``);
    * ``on_batch``: after the agent learned from the batch;
    * ``on_evaluation``, ``on_checkpoint``: after each;
    * ``on_end``: with the results, before they are written (may add to them);
    * ``on_saved``: once the results and the final checkpoint are written, for what is kept
      outside the run folder (the model library): a failure there loses neither, and what it adds
      to the results is written again.
    """

    def on_setup(self, experiment: "Experiment") -> None: ...

    def on_run_start(self, experiment: "Experiment") -> None: ...

    def on_collected(self, experiment: "Experiment", batch: "TensorDictBase") -> None: ...

    def on_batch(self, experiment: "Experiment", batch: "TensorDictBase") -> None: ...

    def on_evaluation(self, experiment: "Experiment", metrics: dict) -> None: ...

    def on_checkpoint(self, experiment: "Experiment", path) -> None: ...

    def on_end(self, experiment: "Experiment", results: dict) -> None: ...

    def on_saved(self, experiment: "Experiment", results: dict) -> None: ...


class StopAfterEpisodes(Callback):
    """Stop training once ``episodes`` have finished (tests use it to cut a run short)."""

    def __init__(self, episodes: int):
        self.episodes = episodes

    def on_batch(self, experiment, batch):
        if experiment.counters["episodes"] >= self.episodes:
            experiment.request_stop()
