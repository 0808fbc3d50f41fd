"""Similarity-weighted federated averaging of M_G with a new city's model (the paper's Algorithm 1,
docs/method.md §5).

Two clients train locally, each in its own city with its own replay buffer: M_G in its
synthetic city, M_new in the new city. Every ``aggregate_every`` rounds their Q-networks are
averaged, M_G' = w0 M_G + w_new M_new with w0 = S / (S + 1) and w_new = 1 / (S + 1), S the
similarity of the new city to M_G's city, and both clients continue from M_G'.

At aggregation each client's **target network is reset** to M_G' (its TD targets then start
from the shared values), while its **optimiser state (Adam moments) and replay buffer are
kept**: they describe its own city's data, which the next local round continues with.
Epsilon decays per round: eps = max(eps_min, eps_init * decay ** round). A run killed midway
resumes from its last checkpoint (both agents with their buffers, the round, the log); the
worlds start new episodes.

A learner of one city's map (``agent=mapping``, the twin task) averages its model of where the
prior errs (:mod:`uav_tl.agent.correction`) the same way. Its model is not its policy: each client
plans on what it has measured in its own city, so M_G is evaluated in a city as a fresh learner of
that city started from M_G's weights, with nothing measured (the model flown zero-shot), and the
clients keep their own exploration (a few random moves) rather than the rounds' epsilon.
"""

from __future__ import annotations

import math
import random
from dataclasses import asdict
from pathlib import Path
from typing import Callable, Optional

import numpy as np
import torch

from uav_tl.agent import AgentConfig, make_agent
from uav_tl.agent.config import learns_maps
from uav_tl.continual.config import WEIGHTINGS, CLConfig
from uav_tl.env import WorldConfig
from uav_tl.radio import CityMap
from uav_tl.ranges import check_ranges
from uav_tl.training.checkpoint import load_checkpoint, save_checkpoint
from uav_tl.training.evaluation import EvalConfig, Evaluator
from uav_tl.training.factory import TrainingLoop, make_run

# what a continual-learning checkpoint holds (key -> the types its value may have), checked on resume
CL_LAYOUT = {
    "round": (int,),
    "log": (list,),
    "mg": (dict,),
    "new": (dict,),
    "episodes": (list, tuple),
    "rng": (torch.Tensor,),
    "cl": (dict,),
}


class AggregationError(ValueError):
    """Models that cannot be averaged, or weights that make no sense."""


def aggregation_weights(similarity: float, weighting: str = "similarity") -> tuple[float, float]:
    """(w0 for M_G, w_new for M_new)."""
    if weighting not in WEIGHTINGS:
        raise AggregationError(f"cl.weighting {weighting!r} is not one of {', '.join(WEIGHTINGS)}")
    if not (isinstance(similarity, (int, float)) and math.isfinite(similarity) and 0.0 <= similarity <= 1.0):
        raise AggregationError(f"similarity must lie in [0, 1], got {similarity!r}")
    if weighting == "equal":
        return 0.5, 0.5
    if weighting == "none":
        return 1.0, 0.0
    return similarity / (similarity + 1.0), 1.0 / (similarity + 1.0)


def aggregate(
    a: dict[str, torch.Tensor], b: dict[str, torch.Tensor], w_a: float, w_b: float
) -> dict[str, torch.Tensor]:
    """w_a * a + w_b * b, tensor by tensor; the two state dicts must have the same keys and shapes."""
    if set(a) != set(b):
        raise AggregationError(f"models differ in their layers: {sorted(set(a) ^ set(b))[:4]}")
    wrong = [k for k in a if a[k].shape != b[k].shape]
    if wrong:
        k = wrong[0]
        raise AggregationError(f"models differ in shape at {k}: {tuple(a[k].shape)} vs {tuple(b[k].shape)}")
    if not math.isclose(w_a + w_b, 1.0, abs_tol=1e-9) or min(w_a, w_b) < 0:
        raise AggregationError(f"aggregation weights must be >= 0 and sum to 1, got {w_a}, {w_b}")
    return {k: w_a * a[k].detach() + w_b * b[k].detach() for k in a}


class Client:
    """One federated client: a batched world of its city, its own agent and replay buffer."""

    def __init__(
        self,
        name: str,
        city_map: CityMap,
        env_cfg: WorldConfig,
        agent_cfg: AgentConfig,
        cl: CLConfig,
        eval_cfg: EvalConfig,
        seed: int,
    ):
        self.name, self.cl = name, cl
        self.own_exploration = learns_maps(agent_cfg.algorithm)  # explores by planning on the unmeasured
        parts = make_run(
            city_map, env_cfg, agent_cfg, eval_cfg, num_envs=cl.num_envs, frames_per_env=cl.frames_per_env, seed=seed
        )
        self.env, self.agent, self.evaluator, self.collector = parts.env, parts.agent, parts.evaluator, parts.collector
        self.loop = TrainingLoop(self.agent, self.collector, cl.frames_per_update)  # single-city training's step

    @property
    def episodes(self) -> int:
        return self.loop.counters["episodes"]

    @episodes.setter
    def episodes(self, n: int) -> None:
        self.loop.counters["episodes"] = int(n)

    def train_episodes(self, n: int, eps: float) -> None:
        """Fly until ``n`` more episodes have finished, updating as in single-city training."""
        if self.own_exploration:
            self.agent.set_epsilon_for(self.episodes)
        else:
            self.agent.set_epsilon(eps)
        self.loop.train_episodes(n)

    def close(self) -> None:
        self.collector.shutdown()


class ContinualLearner:
    """Rounds of local training and aggregation; ``run()`` returns M_G' and the evaluation log.

    ``mg_weights`` starts both clients (M_new may start from its own weights, e.g. the model the
    TL rApp fine-tuned). ``extra_cities`` are evaluated too (forgetting of earlier cities).
    """

    def __init__(
        self,
        cl: CLConfig,
        mg_city: CityMap,
        new_city: CityMap,
        similarity: float,
        mg_weights: dict,
        new_weights: Optional[dict] = None,
        env_cfg: Optional[WorldConfig] = None,
        agent_cfg: Optional[AgentConfig] = None,
        eval_cfg: Optional[EvalConfig] = None,
        seed: int = 0,
        run_dir: Optional[str | Path] = None,
        extra_cities: Optional[dict[str, CityMap]] = None,
        on_evaluation: Optional[Callable[[dict], None]] = None,
    ):
        check_ranges(cl, "cl.")
        self.cl, self.seed = cl, seed
        self.on_evaluation = on_evaluation  # called with each evaluation point (progress, logs)
        self.w0, self.w_new = aggregation_weights(similarity, cl.weighting)
        self.similarity = similarity
        env_cfg = env_cfg or WorldConfig()
        agent_cfg = agent_cfg or AgentConfig()
        # the clients' models are the online networks: aggregation is the averaging here, and a
        # running average restarted at every aggregation would lag a round's few updates
        agent_cfg = AgentConfig(
            **{**asdict(agent_cfg), "n_steps": cl.n_steps, "learning_starts": cl.learning_starts, "policy_average": 0.0}
        )
        eval_cfg = eval_cfg or EvalConfig()
        torch.manual_seed(seed)
        random.seed(seed)
        np.random.seed(seed)
        self.mg = Client("mg", mg_city, env_cfg, agent_cfg, cl, eval_cfg, seed)
        self.new = Client("new", new_city, env_cfg, agent_cfg, cl, eval_cfg, seed + 1)
        self.mg.agent.load_network(mg_weights, source="M_G")
        self.new.agent.load_network(new_weights if new_weights is not None else mg_weights, source="M_new")
        self.extra = {
            name: Evaluator(cm.radio_map, env_cfg, cm.launch_area, cm.target_area, eval_cfg, prior_map=cm.prior)
            for name, cm in (extra_cities or {}).items()
        }
        self.env_cfg, self.agent_cfg = env_cfg, agent_cfg
        self._maps = {"mg_city": mg_city, "new_city": new_city, **(extra_cities or {})}
        self._fresh: dict = {}  # per city: a learner of one city's map that M_G's weights are loaded into
        self.round = 0
        self.log: list[dict] = []
        self.checkpoint = Path(run_dir) / "cl_checkpoint.pt" if run_dir else None
        if self.checkpoint and self.checkpoint.exists():
            self._load()

    def model_actor(self, city: str):
        """M_G's greedy policy in ``city`` (``mg_city``, ``new_city`` or an extra city's name): the mg
        client's, or for a learner of one city's map a fresh learner of that city with M_G's weights."""
        if not learns_maps(self.agent_cfg.algorithm):
            return self.mg.agent.greedy_actor
        if city not in self._fresh:
            cm = self._maps[city]
            self._fresh[city] = make_agent(
                self.agent_cfg,
                self.env_cfg,
                self.mg.env.action_spec_unbatched,
                observed_map=cm.observed_map,
                heights=cm.heights,
            )
        self._fresh[city].load_network(self.mg.agent.network_weights(), source="M_G")
        return self._fresh[city].greedy_actor

    def evaluate(self) -> dict:
        """M_G (the mg client's model, which is M_G' right after an aggregation) on every city."""
        point = {
            "round": self.round,
            "mg_city": self.mg.evaluator.evaluate(self.model_actor("mg_city")),
            "new_city": self.new.evaluator.evaluate(self.model_actor("new_city")),
        }
        point.update({name: ev.evaluate(self.model_actor(name)) for name, ev in self.extra.items()})
        self.log.append(point)
        if self.on_evaluation is not None:
            self.on_evaluation(point)
        return point

    def aggregate_now(self) -> None:
        merged = aggregate(self.mg.agent.network_weights(), self.new.agent.network_weights(), self.w0, self.w_new)
        for client in (self.mg, self.new):
            client.agent.load_network(merged, source="M_G'")  # also resets its target network

    def run(self) -> dict:
        cl = self.cl
        if not self.log:
            self.evaluate()  # before any update: the forgetting baseline
        while self.round < cl.rounds:
            eps = max(self.mg.agent.cfg.eps_min, cl.eps_init * cl.eps_decay**self.round)
            self.mg.train_episodes(cl.local_episodes, eps)
            self.new.train_episodes(cl.local_episodes, eps)
            self.round += 1
            if cl.weighting != "none" and self.round % cl.aggregate_every == 0:
                self.aggregate_now()
            if self.round % cl.eval_every == 0 or self.round == cl.rounds:
                self.evaluate()
            if self.checkpoint and self.round % cl.checkpoint_every_rounds == 0:
                self._save()
        if self.checkpoint:
            self._save()
        for client in (self.mg, self.new):
            client.close()
        return {
            "weights": self.mg.agent.network_weights(),
            "log": self.log,
            "w0": self.w0,
            "w_new": self.w_new,
            "similarity": self.similarity,
            "rounds": self.round,
        }

    def _save(self) -> None:
        save_checkpoint(
            {
                "round": self.round,
                "log": self.log,
                "mg": self.mg.agent.state_dict(),
                "new": self.new.agent.state_dict(),
                "episodes": [self.mg.episodes, self.new.episodes],
                "rng": torch.get_rng_state(),
                "cl": asdict(self.cl),
            },
            self.checkpoint,
        )

    def _load(self) -> None:
        state = load_checkpoint(self.checkpoint, layout=CL_LAYOUT)
        if state["mg"]["network"] != self.mg.agent.network_signature():
            raise AggregationError(f"{self.checkpoint} holds another network; use a new run folder")
        if {**state["cl"], "rounds": self.cl.rounds} != asdict(self.cl):  # more rounds: fine
            raise AggregationError(f"{self.checkpoint} was made with another cl config; use a new run folder")
        self.mg.agent.load_state_dict(state["mg"])
        self.new.agent.load_state_dict(state["new"])
        self.mg.episodes, self.new.episodes = state["episodes"]
        self.round, self.log = state["round"], state["log"]
        torch.set_rng_state(state["rng"])
