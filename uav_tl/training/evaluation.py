"""Greedy evaluation on a fixed, seeded set of launch/target pairs, scored against the optimum
and against the map-blind reference, and the convergence criterion built on that score.

Per pair i, with O_i the optimal cost (Dijkstra) and B_i the map-blind reference (the exact mean
cost of a uniformly random fewest-steps path, :func:`~uav_tl.env.planner.blind_costs`), a policy
whose flight cost C_i captures the **gain share** g_i = (B_i - C_i) / (B_i - O_i) of what reading
the map can gain: 1 is the optimum, 0 is no better than flying blind. A pair the policy does not
reach counts as g_i = -1 (as much lost as the map could have gained); g_i is clipped to [-1, 1],
and pairs where the map can gain less than 1 % of the optimal cost are left out of the mean (no
gain at stake). G is the mean over the remaining pairs.

Converged: success rate >= ``success_threshold`` and G >= ``gain_threshold`` at every
evaluation over a window of ``window_episodes`` episodes (evaluations every ``every_episodes``,
so ``window_episodes // every_episodes + 1`` evaluations in a row); T_adapt is the first of them.
The window is in episodes, not in evaluations, so a finer evaluation schedule does not make a
shorter streak count. The regret ratio (C / O over the pairs reached) is kept in every result.
"""

from __future__ import annotations

import copy
import dataclasses
from typing import Callable

import numpy as np
import torch
from tensordict import TensorDict
from torchrl.envs.utils import ExplorationType, set_exploration_type, step_mdp

from uav_tl.agent.correction import corrected_prior
from uav_tl.agent.network import crop_planner
from uav_tl.env.baselines import (
    BLIND_POLICIES,
    BlindPolicy,
    LookaheadPolicy,
    OptimalPolicy,
    PriorDijkstraPolicy,
    ReplanningPolicy,
    route_costs,
)
from uav_tl.env.dynamics import cell_index
from uav_tl.env.planner import OptimalPlanner, blind_costs, evaluation_pairs
from uav_tl.env.users import Area
from uav_tl.env.world import UAVWorld, WorldConfig
from uav_tl.radio.radio_map import RadioMap
from uav_tl.radio.twin import twin_report
from uav_tl.ranges import check_ranges
from uav_tl.training.config import EvalConfig

MIN_GAP = 0.01  # pairs where B - O is below this share of O carry no gain and are left out of G


ROLLOUT_KEYS = ("success", "cost", "episode_steps", "outage_count", "psi_sum")  # what an episode's end records


@torch.no_grad()
def greedy_rollout(env: UAVWorld, actor: Callable, launches, targets, keep_path: bool = False) -> dict:
    """Fly ``actor`` greedily (deterministic exploration) from each launch to its target, one pair per
    UAV of ``env`` (``env.batch_size == [len(launches)]``), until every episode has ended (at most the
    world's ``max_steps``): the one rollout of evaluation, of the figures' paths and of the planner's
    optimal path (its greedy policy flown through the world).

    Returns, per pair, what its last step recorded (:data:`ROLLOUT_KEYS`, float tensors ``[P]``), its
    ``return`` (the sum of its rewards), ``left`` (it ended off the map without reaching the target)
    and with ``keep_path`` the positions it flew (``paths``: one ``[K + 1, 2]`` array per pair, the
    launch first)."""
    n = len(launches)
    td = env.reset(
        TensorDict(
            init_position=torch.as_tensor(np.asarray(launches), dtype=torch.float32),
            init_target=torch.as_tensor(np.asarray(targets), dtype=torch.float32),
            batch_size=[n],
        )
    )
    finished = torch.zeros(n, dtype=torch.bool)
    out = {k: torch.zeros(n) for k in (*ROLLOUT_KEYS, "return", "left")}
    paths = [[td["position"][i].numpy().astype(float)] for i in range(n)] if keep_path else None
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        for _ in range(env.cfg.max_steps):
            td = env.step(actor(td))
            nxt = td["next"]
            done = nxt["done"].reshape(n)
            out["return"] += nxt["reward"].reshape(n) * (~finished)
            new = done & ~finished
            for k in ROLLOUT_KEYS:
                out[k][new] = nxt[k].reshape(n)[new].float()
            out["left"][new] = (nxt["terminated"].reshape(n) & ~nxt["success"].reshape(n))[new].float()
            if paths is not None:
                pos = nxt["position"].numpy()
                for i in torch.nonzero(~finished).flatten().tolist():
                    paths[i].append(pos[i].astype(float))
            finished |= done
            if finished.all():
                break
            td = step_mdp(td)
    if paths is not None:
        out["paths"] = [np.asarray(p) for p in paths]
    return out


class Evaluator:
    def __init__(
        self,
        radio_map: RadioMap,
        world: WorldConfig,
        launch: Area,
        target: Area,
        cfg: EvalConfig,
        keep_costs_to_go: bool = False,
        prior_map: RadioMap | None = None,
    ):
        """``keep_costs_to_go``: keep every pair's whole cost-to-go map (``costs_to_go [P, cells]``,
        for :class:`~uav_tl.env.baselines.OptimalPolicy`) instead of only the launch cell's cost.
        ``prior_map``: the map the policy observes (``env.prior``); the costs, the optimum and the
        map-blind reference are always the true map's (``radio_map``)."""
        check_ranges(cfg, "eval.")
        self.cfg, self.world = cfg, world
        self.radio_map, self.prior_map = radio_map, prior_map
        self.env = UAVWorld(radio_map, world, launch, target, num_envs=cfg.n_pairs, seed=cfg.seed, prior_map=prior_map)
        self.launches, self.targets = evaluation_pairs(
            launch, target, cfg.n_pairs, cfg.seed, radio_map.origin, radio_map.cell_size, world.step_length
        )
        self.planner = OptimalPlanner(radio_map, world.step_length, world.reward.w_r)
        self.costs_to_go = None
        if keep_costs_to_go:
            self.costs_to_go = np.stack([self.planner.cost_to_go(t) for t in self.targets])
            cells = cell_index(np, self.planner.geo, self.launches)
            self.optimal_cost = self.costs_to_go[np.arange(len(cells)), cells]
        else:
            self.optimal_cost = self.planner.optimal_costs(self.launches, self.targets)
        if not np.isfinite(self.optimal_cost).all():
            raise ValueError("some evaluation targets cannot be reached on this map")
        self.blind_cost = blind_costs(radio_map, world.step_length, world.reward.w_r, self.launches, self.targets)
        self.gap = self.blind_cost - self.optimal_cost  # what reading the map can gain, per pair
        self.scored = self.gap >= MIN_GAP * self.optimal_cost  # pairs with a gain at stake

    @property
    def map_gap(self) -> float:
        """Mean over the pairs of the map-blind reference over the optimum (>= 1)."""
        return float(np.mean(self.blind_cost / self.optimal_cost))

    def gain_share(self, cost: np.ndarray, success: np.ndarray) -> float:
        """G of flight costs ``cost [P]`` (ignored where ``success`` is False)."""
        with np.errstate(divide="ignore", invalid="ignore"):
            g = np.where(success, (self.blind_cost - cost) / self.gap, -1.0)
        g = np.clip(g, -1.0, 1.0)[self.scored]
        return float(g.mean()) if g.size else float("nan")

    def evaluate(self, actor: Callable) -> dict:
        flown = greedy_rollout(self.env, actor, self.launches, self.targets)
        success = flown["success"].bool().numpy()
        cost = flown["cost"].numpy().astype(np.float64)
        regret = cost / self.optimal_cost
        return {
            "success_rate": float(success.mean()),
            "gain_share": self.gain_share(cost, success),
            # over the pairs reached; None (JSON null) when none was
            "regret_ratio": float(regret[success].mean()) if success.any() else None,
            "steps": float(flown["episode_steps"].mean()),
            "outage_count": float(flown["outage_count"].mean()),
            "psi_sum": float(flown["psi_sum"].mean()),
            "reward": float(flown["return"].mean()),  # mean episode return
        }

    def meets_criterion(self, metrics: dict) -> bool:
        g = metrics.get("gain_share")
        return (
            metrics["success_rate"] >= self.cfg.success_threshold
            and g is not None
            and np.isfinite(g)
            and g >= self.cfg.gain_threshold
        )


def task_report(
    radio_map: RadioMap, world: WorldConfig, launch: Area, target: Area, cfg: EvalConfig, staircase_seeds: int = 3
) -> dict:
    """How much the map matters on this task, and whether the criterion rejects flying blind.

    ``outage_share`` (cells with psi > 0.5), ``map_gap`` (mean map-blind reference / optimum),
    and for each map-blind policy of :mod:`uav_tl.env.baselines` and for the optimum: success,
    G, regret and whether one evaluation meets the criterion (``passes``; the random staircase
    is averaged over ``staircase_seeds`` seeds and passes only if its mean does).
    """
    ev = Evaluator(radio_map, world, launch, target, cfg, keep_costs_to_go=True)
    out = {
        "outage_share": float((radio_map.psi > 0.5).mean()),
        "map_gap": ev.map_gap,
        "pairs_scored": int(ev.scored.sum()),
        "policies": {},
    }
    for kind in BLIND_POLICIES:
        seeds = range(staircase_seeds) if kind == "random_staircase" else (0,)
        runs = [ev.evaluate(BlindPolicy(kind, world.step_length, seed=s)) for s in seeds]
        m = {
            k: float(np.mean([r[k] for r in runs if r[k] is not None]))
            for k in ("success_rate", "gain_share", "regret_ratio")
        }
        out["policies"][kind] = {**m, "passes": ev.meets_criterion(m)}
    m = ev.evaluate(OptimalPolicy(ev.planner, ev.costs_to_go))
    out["policies"]["optimum"] = {k: m[k] for k in ("success_rate", "gain_share", "regret_ratio")}
    out["policies"]["optimum"]["passes"] = ev.meets_criterion(m)
    blind = [v for k, v in out["policies"].items() if k != "optimum"]
    out["best_blind_gain_share"] = max(v["gain_share"] for v in blind)
    out["blind_policies_passing"] = sum(v["passes"] for v in blind)
    return out


def prior_planner_report(
    radio_map: RadioMap,
    prior_map: RadioMap,
    world: WorldConfig,
    launch: Area,
    target: Area,
    cfg: EvalConfig,
    lookahead: tuple[int, ...] = (1, 2, 3, 4, 5, 6),
    replan_lengths_m: tuple[float, ...] = (50.0, float("inf")),
    crop_cells: int = 15,
) -> dict:
    """How well planning on the prior does with no learning, flown and scored on the truth: the
    no-learning baselines of the twin task (:data:`~uav_tl.env.baselines.PRIOR_PLANNERS`), each with
    success, G, regret and ``passes`` (one evaluation meets the criterion):

    * ``dijkstra_prior``: the exact optimum of the prior; the mean over the pairs of its whole route's
      cost on the truth (:func:`~uav_tl.env.baselines.route_costs`, with no step limit) over the
      truth's optimum is the city's ``prior_truth_gap``, what learning has to win back;
    * ``lookahead_prior_k{k}``: k-step lookahead on the prior (:class:`~uav_tl.env.baselines.LookaheadPolicy`);
    * ``replan_measured_{length}m`` (``_global`` for an infinite length): replanning each step on the
      prior corrected by the UAV's measurements so far (:class:`~uav_tl.env.baselines.ReplanningPolicy`);
    * ``crop_planner_prior``: the crop planner (:func:`uav_tl.agent.network.crop_planner`) over a
      ``crop_cells`` crop of the prior, one move between points.

    Plus the twin's report (:func:`uav_tl.radio.twin.twin_report`), ``best_prior_planner`` and
    ``prior_planners_passing``."""
    w_r, step = world.reward.w_r, world.step_length
    shown = prior_map.extra.get("prior", "analytic")  # the prior's name, for the world's record
    twin_world = dataclasses.replace(world, prior=shown, measurements=0, obs_mode="patch")
    ev = Evaluator(radio_map, twin_world, launch, target, cfg, prior_map=prior_map)
    policies = {"dijkstra_prior": PriorDijkstraPolicy(prior_map, step, w_r, ev.targets)}
    policies.update({f"lookahead_prior_k{k}": LookaheadPolicy(prior_map, step, w_r, k) for k in lookahead})
    for length in replan_lengths_m:
        name = "global" if np.isinf(length) else f"{length:g}m"
        policies[f"replan_measured_{name}"] = ReplanningPolicy(prior_map, radio_map, step, w_r, ev.targets, length)
    out = {**twin_report(radio_map, prior_map), "policies": {}}
    for name, policy in policies.items():
        m = ev.evaluate(policy)
        out["policies"][name] = {k: m[k] for k in ("success_rate", "gain_share", "regret_ratio")}
        out["policies"][name]["passes"] = ev.meets_criterion(m)
    crop_world = dataclasses.replace(
        twin_world, obs_mode="crop", crop_cells=crop_cells, crop_cell_m=step, crop_coarse_m=0.0
    )
    ev_crop = copy.copy(ev)  # the same pairs, optimum and blind reference, flown in a world that shows the crop
    ev_crop.env = UAVWorld(
        radio_map, crop_world, launch, target, num_envs=cfg.n_pairs, seed=cfg.seed, prior_map=prior_map
    )
    net = crop_planner(crop_world)

    def crop_actor(td):
        td.set("action", net(td["observation"]).argmax(-1))
        return td

    m = ev_crop.evaluate(crop_actor)
    out["policies"]["crop_planner_prior"] = {k: m[k] for k in ("success_rate", "gain_share", "regret_ratio")}
    out["policies"]["crop_planner_prior"]["passes"] = ev_crop.meets_criterion(m)
    flown = route_costs(policies["dijkstra_prior"], radio_map.psi.reshape(-1), w_r, ev.launches, ev.targets)
    out["prior_truth_gap"] = float(np.mean(flown / ev.optimal_cost))  # the whole route, whatever its length
    out["best_prior_planner"] = max(out["policies"], key=lambda k: out["policies"][k]["gain_share"])
    out["best_prior_planner_gain_share"] = out["policies"][out["best_prior_planner"]]["gain_share"]
    out["prior_planners_passing"] = sum(v["passes"] for v in out["policies"].values())
    return out


def same_model_report(
    radio_map: RadioMap,
    prior_map: RadioMap,
    heights,
    weight: np.ndarray,
    world: WorldConfig,
    launch: Area,
    target: Area,
    cfg: EvalConfig,
) -> dict:
    """ "Always the same model" with no learning: the prior corrected by one correction model
    ``weight`` (:mod:`uav_tl.agent.correction`, e.g. :func:`~uav_tl.agent.correction.fit_on_maps`
    over every task city), flown on the truth by the planners of :func:`prior_planner_report` but
    the lookahead: ``same_model_dijkstra``, ``same_model_replan_measured_{50m,global}`` and
    ``same_model_crop_planner``; plus ``corr_same_model_truth``, ``best_same_model_planner``, its
    ``..._gain_share`` and ``same_model_passing``."""
    fixed = corrected_prior(prior_map, heights, weight)
    rep = prior_planner_report(radio_map, fixed, world, launch, target, cfg, lookahead=())
    policies = {f"same_model_{k.removesuffix('_prior')}": v for k, v in rep["policies"].items()}
    best = max(policies, key=lambda k: policies[k]["gain_share"])
    return {
        "corr_same_model_truth": rep["corr_prior_truth"],
        "policies": policies,
        "best_same_model_planner": best,
        "best_same_model_planner_gain_share": policies[best]["gain_share"],
        "same_model_passing": sum(v["passes"] for v in policies.values()),
    }


class CitiesEvaluator:
    """The evaluation of a run over several cities: each city's own :class:`Evaluator` (its fixed
    pairs, optimum and map-blind reference), the same greedy policy flown in every one.

    ``evaluate`` returns the mean success and G over the cities (``success_rate``, ``gain_share``,
    ...) and each city's metrics under ``cities``; the criterion holds when it holds in **every**
    city, so a policy that has learnt one map and not the others has not converged."""

    def __init__(self, evaluators: dict[str, Evaluator]):
        if not evaluators:
            raise ValueError("a several-city evaluation needs at least one city")
        self.evaluators = evaluators
        self.cfg = next(iter(evaluators.values())).cfg

    @property
    def optimal_cost(self) -> np.ndarray:
        return np.concatenate([e.optimal_cost for e in self.evaluators.values()])

    @property
    def blind_cost(self) -> np.ndarray:
        return np.concatenate([e.blind_cost for e in self.evaluators.values()])

    @property
    def map_gap(self) -> float:
        """The mean over the cities of each one's map gap."""
        return float(np.mean([e.map_gap for e in self.evaluators.values()]))

    def evaluate(self, actor: Callable) -> dict:
        """``actor`` flown in each city; an actor that keeps one state per city (the mapping learner's
        route planner: one learned map per city) is flown as ``actor.for_city(i)`` in the i-th city
        of the world's order."""
        per_city = {
            name: e.evaluate(actor.for_city(i) if hasattr(actor, "for_city") else actor)
            for i, (name, e) in enumerate(self.evaluators.items())
        }
        out = {}
        for key in next(iter(per_city.values())):
            values = [m[key] for m in per_city.values() if m[key] is not None and np.isfinite(m[key])]
            out[key] = float(np.mean(values)) if values else None
        out["min_success_rate"] = min(m["success_rate"] for m in per_city.values())
        gains = [m["gain_share"] for m in per_city.values()]
        out["min_gain_share"] = float(min(gains)) if all(np.isfinite(g) for g in gains) else float("nan")
        out["cities_passing"] = sum(self.evaluators[c].meets_criterion(m) for c, m in per_city.items())
        out["cities"] = per_city
        return out

    def meets_criterion(self, metrics: dict) -> bool:
        per_city = metrics.get("cities")
        if per_city is None:  # one city's metrics
            return next(iter(self.evaluators.values())).meets_criterion(metrics)
        return all(self.evaluators[c].meets_criterion(m) for c, m in per_city.items())
