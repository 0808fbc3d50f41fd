"""Does the task need the radio map? Map-blind policies and the optimum against the criterion.

What it compares, per built-in city (its shipped ray-traced map, its own launch and target
areas, the 256 evaluation pairs and the default world and criterion):
  * the **map gap**: mean over the pairs of the map-blind reference cost (the exact mean cost of a
    uniformly random fewest-steps path) over the optimal cost (Dijkstra);
  * four map-blind policies (axis-greedy, x-then-y, y-then-x, random staircase over 3 seeds) and the
    optimal policy, flown by the library's own `Evaluator`: success, G (share of the possible gain
    captured), regret, and whether they meet the convergence criterion (success >= 0.95, G >= 0.5);
  * the outage share (cells with psi > 0.5).
A task the map does not decide would show a map gap near 1 and map-blind policies that pass.

    python benchmarks/map_blind.py                       # every built-in task city
    python benchmarks/map_blind.py --cities york,ottawa --w-r 5
    python benchmarks/map_blind.py --env paper           # the paper's reward and w_r = 0.8

Last line: one JSON object with per-city entries and the top-level figures ``min_map_gap``,
``cities_map_gap_ge_1_25``, ``blind_policies_passing``, ``optimum_failing``, ``min_outage_share``,
``max_outage_share``.
"""

from __future__ import annotations

import argparse
import json
import time
import warnings


def main(argv=None) -> dict:
    from uav_tl.cities.catalog import CityConfig, task_city_names
    from uav_tl.env import WorldConfig
    from uav_tl.env.world import paper_world
    from uav_tl.radio import RadioConfig, city_map_for
    from uav_tl.training.evaluation import EvalConfig, task_report

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--cities", default=",".join(task_city_names()))
    ap.add_argument("--w-r", type=float, default=None, help="outage weight (default: the world's)")
    ap.add_argument("--env", choices=("default", "paper"), default="default")
    ap.add_argument("--out", default=None, help="also write the JSON here")
    args = ap.parse_args(argv)

    world = paper_world() if args.env == "paper" else WorldConfig()
    if args.w_r is not None:
        world.reward.w_r = args.w_r
    cities, t0 = {}, time.perf_counter()
    for name in args.cities.split(","):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            cm = city_map_for(CityConfig(name=name, source="builtin"), RadioConfig())
        rep = task_report(cm.radio_map, world, cm.launch_area, cm.target_area, EvalConfig())
        rep["channel_model"] = cm.radio_map.provenance.channel_model
        cities[name] = rep
        pol = rep["policies"]
        print(
            f"{name:18s} outage {rep['outage_share']:.2f}  map gap {rep['map_gap']:.3f}  "
            + "  ".join(f"{k} G {v['gain_share']:+.2f}{'*' if v['passes'] else ''}" for k, v in pol.items()),
            flush=True,
        )
    gaps = [c["map_gap"] for c in cities.values()]
    summary = {
        "w_r": world.reward.w_r,
        "env": args.env,
        "min_map_gap": min(gaps),
        "cities_map_gap_ge_1_25": sum(g >= 1.25 for g in gaps),
        "n_cities": len(cities),
        "blind_policies_passing": sum(c["blind_policies_passing"] for c in cities.values()),
        "optimum_failing": sum(not c["policies"]["optimum"]["passes"] for c in cities.values()),
        "max_blind_gain_share": max(c["best_blind_gain_share"] for c in cities.values()),
        "min_outage_share": min(c["outage_share"] for c in cities.values()),
        "max_outage_share": max(c["outage_share"] for c in cities.values()),
        "wall_s": round(time.perf_counter() - t0, 1),
        "cities": cities,
    }
    if args.out:
        with open(args.out, "w") as fh:
            json.dump(summary, fh, indent=2)
    print(json.dumps(summary))
    return summary


if __name__ == "__main__":
    main()
