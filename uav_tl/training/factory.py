"""One factory for what every training caller builds: the batched world of a city (or of several),
the agent, the evaluator on each city's fixed launch/target pairs, and the collector that flies the
agent's policy in the world. :class:`~uav_tl.training.Experiment` and the federated clients of continual
learning both start here."""

from __future__ import annotations

from dataclasses import dataclass

import torch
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
    observed = None
    if not isinstance(city_map, dict):  # the map the UAV is shown, for a learner that plans on it
        observed = city_map.prior if city_map.prior is not None else city_map.radio_map
    agent = make_agent(agent_cfg, env_cfg, env.action_spec_unbatched, device=device, observed_map=observed)
    collector = Collector(
        env,
        agent.policy,
        frames_per_batch=num_envs * frames_per_env,
        total_frames=-1,
        auto_register_policy_transforms=False,
    )
    return RunParts(env, agent, evaluator, collector)
