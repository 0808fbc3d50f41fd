"""How good is each reward's exact optimum at the trajectory problem? (no learning involved)

For each reward variant (the shaped default, and the paper's formula as written), solve the
world exactly by value iteration on every cell (same transitions, same reward, the world's
discount), fly the greedy policy from each of the first ``--pairs`` evaluation pairs of
``synthetic_a``, and score it like a learned policy: success rate and regret ratio (its cost
sum(1 + w_r psi) over the Dijkstra optimum of the trajectory problem). A learner can at best
reach these figures, so a reward whose optimum is not the planner's caps every learner.

    python benchmarks/reward_optimum.py [--pairs 256]
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from uav_tl.cities.catalog import CityConfig
from uav_tl.env import WorldConfig
from uav_tl.env.planner import OptimalPlanner, evaluation_pairs, reward_optimal_episode
from uav_tl.radio import city_map_for
from uav_tl.training import EvalConfig


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--pairs", type=int, default=256)
    args = ap.parse_args()
    city, ev = CityConfig(), EvalConfig()
    city_map = city_map_for(city)
    radio_map = city_map.radio_map
    start = time.perf_counter()
    figures: dict = {"pairs": args.pairs, "city": city.name}
    for kind in ("shaped", "paper"):
        cfg = WorldConfig()
        cfg.reward.kind = kind
        launches, targets = evaluation_pairs(
            city_map.launch_area,
            city_map.target_area,
            ev.n_pairs,
            ev.seed,
            radio_map.origin,
            radio_map.cell_size,
            cfg.step_length,
        )
        launches, targets = launches[: args.pairs], targets[: args.pairs]
        optimum = OptimalPlanner(radio_map, cfg.step_length, cfg.reward.w_r).optimal_costs(launches, targets)
        reached, ratio = [], []
        for launch, target, best in zip(launches, targets, optimum):
            ok, cost = reward_optimal_episode(radio_map, cfg, launch, target)
            reached.append(ok)
            if ok:
                ratio.append(cost / best)
        figures[f"{kind}_optimum_success_rate"] = round(float(np.mean(reached)), 4)
        figures[f"{kind}_optimum_regret_ratio_mean"] = round(float(np.mean(ratio)), 5) if ratio else None
        figures[f"{kind}_optimum_regret_ratio_max"] = round(float(np.max(ratio)), 5) if ratio else None
        print(f"{kind}: {figures}", flush=True)
    figures["wall_s"] = round(time.perf_counter() - start, 1)
    print(json.dumps(figures))


if __name__ == "__main__":
    main()
