"""One factory for what every training caller builds: the batched world of a city (or of several),
the agent, the evaluator on each city's fixed launch/target pairs, and the collector that flies the
agent's policy in the world. :class:`~uav_tl.training.Experiment` and the federated clients of continual
learning both start here."""

from __future__ import annotations

from dataclasses import dataclass

import torch
from tensordict import TensorDictBase
from torchrl.collectors import Collector

from uav_tl.agent import Agent, make_agent
from uav_tl.env import MultiCityWorld, UAVWorld, WorldConfig
from uav_tl.radio import CityMap
from uav_tl.training.evaluation import CitiesEvaluator, EvalConfig, Evaluator


@dataclass
class RunParts:
    env: UAVWorld
    agent: Agent
    evaluator: Evaluator | CitiesEvaluator
    collector: Collector

    def close(self) -> None:
        self.collector.shutdown()


class TrainingLoop:
    """The training step every training caller shares: collect a batch with the agent's policy,
    count its frames and finished episodes, then learn from it (the agent's per-episode schedule,
    the batch into the replay buffer, the gradient steps it pays for). :class:`~uav_tl.training.Experiment`
    runs it with its evaluation, callbacks and checkpoints around each step; a federated client of
    continual learning (:class:`uav_tl.continual.Client`) runs it for a round's local episodes.

    ``counters``: the dict it counts ``frames``, ``episodes`` and ``updates`` in (the caller's own,
    shared: a resumed run restores it in place)."""

    def __init__(self, agent: Agent, collector: Collector, frames_per_update: int, counters: dict | None = None):
        self.agent, self.collector, self.frames_per_update = agent, collector, frames_per_update
        self.counters = counters if counters is not None else {}
        for key in ("frames", "episodes", "updates"):
            self.counters.setdefault(key, 0)
        self._batches = None  # iterated from the first collection on (after a resume has set the carrier)

    def collect(self) -> TensorDictBase:
        if self._batches is None:
            self._batches = iter(self.collector)
        batch = next(self._batches)
        self.counters["frames"] += batch.numel()
        self.counters["episodes"] += int(batch["next", "done"].sum())
        return batch

    def learn(self, batch: TensorDictBase, updates: bool = True) -> list[float]:
        """The agent's schedule at the episodes counted so far, then the batch learnt from (stored
        only, with ``updates=False``); returns the losses of its gradient steps."""
        self.agent.on_episodes(self.counters["episodes"])
        losses = self.agent.learn(batch, self.frames_per_update, updates=updates)
        self.counters["updates"] += len(losses)
        return losses

    def train_episodes(self, n: int) -> None:
        """Collect and learn until ``n`` more episodes have finished."""
        goal = self.counters["episodes"] + n
        while self.counters["episodes"] < goal:
            self.learn(self.collect())


def make_run(
    city_map: CityMap | dict[str, CityMap],
    env_cfg: WorldConfig,
    agent_cfg,
    eval_cfg: EvalConfig,
    *,
    num_envs: int,
    frames_per_env: int,
    seed: int,
    device: str | torch.device = "cpu",
) -> RunParts:
    """World (``num_envs`` UAVs), agent (``agent.algorithm`` with ``agent.network``), evaluator and a
    collector of ``num_envs * frames_per_env`` frames per batch, for ``city_map``; for several cities
    (``{name: CityMap}``) one :class:`~uav_tl.env.MultiCityWorld` and a :class:`CitiesEvaluator`."""
    if isinstance(city_map, dict):
        maps = list(city_map.values())
        env = MultiCityWorld(
            [(m.radio_map, m.launch_area, m.target_area, m.prior) for m in maps],
            env_cfg,
            num_envs=num_envs,
            seed=seed,
            device=device,
        )
        evaluator = CitiesEvaluator(
            {
                name: Evaluator(m.radio_map, env_cfg, m.launch_area, m.target_area, eval_cfg, prior_map=m.prior)
                for name, m in city_map.items()
            }
        )
    else:
        launch, target = city_map.launch_area, city_map.target_area
        env = UAVWorld(
            city_map.radio_map,
            env_cfg,
            launch,
            target,
            num_envs=num_envs,
            seed=seed,
            device=device,
            prior_map=city_map.prior,
        )
        evaluator = Evaluator(city_map.radio_map, env_cfg, launch, target, eval_cfg, prior_map=city_map.prior)
    # the maps the UAV is shown and the geometry, for a learner that plans on them (one per city)
    if isinstance(city_map, dict):
        observed = [m.observed_map for m in city_map.values()]
        heights = [m.heights for m in city_map.values()]
    else:
        observed, heights = city_map.observed_map, city_map.heights
    agent = make_agent(
        agent_cfg, env_cfg, env.action_spec_unbatched, device=device, observed_map=observed, heights=heights
    )
    collector = Collector(
        env,
        agent.policy,
        frames_per_batch=num_envs * frames_per_env,
        total_frames=-1,
        auto_register_policy_transforms=False,
    )
    return RunParts(env, agent, evaluator, collector)
