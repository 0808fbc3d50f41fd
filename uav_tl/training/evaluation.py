"""Greedy evaluation on a fixed, seeded set of launch/target pairs, scored against the optimum."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from tensordict import TensorDict
from torchrl.envs.utils import ExplorationType, set_exploration_type, step_mdp

from uav_tl.env.planner import OptimalPlanner, evaluation_pairs
from uav_tl.env.users import Area
from uav_tl.env.world import UAVWorld, WorldConfig
from uav_tl.radio.radio_map import RadioMap


@dataclass
class EvalConfig:
    every_episodes: int = 100
    n_pairs: int = 256
    seed: int = 12345  # the pairs are the same for every run that shares this seed
    success_threshold: float = 0.9
    regret_bound: float = 1.10
    consecutive: int = 2  # evaluations in a row that must meet the criterion


class Evaluator:
    def __init__(self, radio_map: RadioMap, world: WorldConfig, launch: Area, target: Area, cfg: EvalConfig):
        self.cfg = cfg
        self.env = UAVWorld(radio_map, world, launch, target, num_envs=cfg.n_pairs, seed=cfg.seed)
        self.launches, self.targets = evaluation_pairs(
            launch, target, cfg.n_pairs, cfg.seed, radio_map.origin, radio_map.cell_size, world.step_length
        )
        planner = OptimalPlanner(radio_map, world.step_length, world.reward.w_r)
        self.optimal_cost = planner.optimal_costs(self.launches, self.targets)
        if not np.isfinite(self.optimal_cost).all():
            raise ValueError("some evaluation targets cannot be reached on this map")

    @torch.no_grad()
    def evaluate(self, actor) -> dict:
        env, n = self.env, self.cfg.n_pairs
        td = env.reset(
            TensorDict(
                init_position=torch.as_tensor(self.launches, dtype=torch.float32),
                init_target=torch.as_tensor(self.targets, dtype=torch.float32),
                batch_size=[n],
            )
        )
        finished = torch.zeros(n, dtype=torch.bool)
        record = {k: torch.zeros(n) for k in ("success", "cost", "step_count", "outage_count", "psi_sum")}
        episode_return = torch.zeros(n)
        with set_exploration_type(ExplorationType.DETERMINISTIC):
            for _ in range(env.cfg.max_steps):
                td = env.step(actor(td))
                done = td["next", "done"].reshape(n)
                episode_return += td["next", "reward"].reshape(n) * (~finished)
                new = done & ~finished
                for k in record:
                    record[k][new] = td["next", k].reshape(n)[new].float()
                finished |= done
                if finished.all():
                    break
                td = step_mdp(td)
        success = record["success"].bool().numpy()
        regret = record["cost"].numpy() / self.optimal_cost
        return {
            "success_rate": float(success.mean()),
            # over the pairs reached; None (JSON null) when none was
            "regret_ratio": float(regret[success].mean()) if success.any() else None,
            "steps": float(record["step_count"].mean()),
            "outage_count": float(record["outage_count"].mean()),
            "psi_sum": float(record["psi_sum"].mean()),
            "reward": float(episode_return.mean()),  # mean episode return (SPEC §3 reward)
        }

    def meets_criterion(self, metrics: dict) -> bool:
        regret = metrics["regret_ratio"]
        return metrics["success_rate"] >= self.cfg.success_threshold and regret is not None and (
            regret <= self.cfg.regret_bound
        )
