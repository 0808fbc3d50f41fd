"""Scratch training to convergence, per city and per variant, several seeds.

What it compares: the oracle task's double DQN (``default``: ``env=task agent=ddqn``, the fenced
map edge, the ``patch`` observation of the true map, lr 3e-4) trained from scratch in each built-in
city, against variants that change one thing (the ``twin`` and ``mapping*`` variants: the twin
task, the training runs' default since 2026-12-22, with the DDQN or the mapping learner):
  * ``relative``   the position-only observation (no radio information in the input),
  * ``exit``       the paper's map edge (leaving ends the episode with the exit penalty),
  * ``lr1e-3``     the previous learning rate,
  * ``n30``        the paper's multi-step return length n = 30 instead of 5,
  * ``paper``      the paper's world as written (absolute observations, its reward, w_r = 0.8).
T_adapt is read from each run's evaluation curve with the library's criterion: success >= 95 %
and captured gain share G >= 0.5 (G = (C_blind - C) / (C_blind - C_opt), see docs/task.md) at
every evaluation over a window of 150 episodes, on 256 launch/target pairs drawn per city.
"G at convergence" is the mean G of the evaluations in that window.
Runs are single-threaded, two side by side (``--jobs 2`` on 2 cores): wall seconds are what one
run takes on a 2-core machine that trains two seeds at once. A run stops when it converges
(``--keep-training`` runs out the budget instead) or at ``--max-wall-s``.

Figures per city and variant: how many seeds converged, the median (and min/max) episodes and
wall seconds to convergence, and the median G at convergence. Every run's config, seed, curve
and results are written under ``--out`` so each number can be traced and re-run.

    python benchmarks/converge.py --cities york,ottawa --seeds 5
    python benchmarks/converge.py --protocol          # every city the reproduction uses (~1 h)
    python benchmarks/converge.py --quick             # 2 seeds of the default on york, 120 s each
    python benchmarks/converge.py --cities york --variants default,relative,exit --seeds 3
"""

from __future__ import annotations

import argparse
import json
import statistics
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from multiprocessing import get_context
from pathlib import Path

# dotted overrides on top of the oracle task's double DQN (env=task agent=ddqn: what every variant but
# the twin task's was measured on; the training runs' default is now the twin task's mapping learner)
VARIANTS: dict[str, dict] = {
    "default": {},
    "relative": {"env.obs_mode": "relative"},
    "exit": {"env.reward.edge": "exit"},
    "lr1e-3": {"agent.lr": 1e-3},
    "n30": {"agent.n_steps": 30},
    "n5": {"agent.n_steps": 5},
    "paper": {"env": "paper"},
    # the twin task (env=twin): shown the prior, measuring the truth; with the DDQN, or with the
    # model-based per-city learner (agent=mapping) that learns the map from its measurements
    "twin": {"env": "twin"},
    "twin_position": {"env": "twin", "env.position_features": 8},
    "mapping": {"env": "twin", "agent": "mapping"},
    "mapping_no_optimism": {"env": "twin", "agent": "mapping", "agent.map_optimism": 0.0},
    "mapping_no_correction": {"env": "twin", "agent": "mapping", "agent.map_length_m": 0.0},
    "mapping_no_refit": {"env": "twin", "agent": "mapping", "agent.map_refit": False},
    "explore25": {"env.explore_starts": 0.25},
    "tau0.002": {"agent.tau": 0.002},
    "lr1e-4": {"agent.lr": 1e-4},
    "batch32": {"agent.batch_size": 32},
    "no_explore": {"env.explore_starts": 0.0},
    "average0.001": {"agent.policy_average": 0.001},
    "no_average": {"agent.policy_average": 0.0},
}


def overrides(variant: str) -> dict:
    """A variant's overrides; ``a+b`` composes variants (later ones win)."""
    out: dict = {}
    for part in variant.split("+"):
        if part not in VARIANTS:
            raise SystemExit(f"unknown variant {part!r}; choose from {', '.join(VARIANTS)} (compose with +)")
        out.update(VARIANTS[part])
    return out


# the cities the reproduction trains in: library, new cities, M_G's city and the real scenes;
# york, ottawa and beijing (the new cities) get more seeds
PROTOCOL = (
    "birmingham",
    "manchester",
    "london",
    "rosslyn",
    "york",
    "ottawa",
    "beijing",
    "synthetic_average",
    "munich",
    "etoile",
    "san_francisco",
    "florence",
    "real_average",
)
PROTOCOL_EXTRA_SEEDS = ("york", "ottawa", "beijing")


def configure(city: str, variant: str, seed: int):
    from uav_tl.agent import AgentConfig
    from uav_tl.agent.config import mapping_agent
    from uav_tl.cities.catalog import CityConfig
    from uav_tl.env.config import WorldConfig, paper_world, twin_world
    from uav_tl.transfer import ExperimentConfig

    # whole config groups a variant may name: their Python twins (tests/test_task.py checks each
    # equals its Hydra option)
    groups = {("env", "paper"): paper_world, ("env", "twin"): twin_world, ("agent", "mapping"): mapping_agent}
    cfg = ExperimentConfig(seed=seed, env=WorldConfig(), agent=AgentConfig())
    cfg.city = CityConfig(name=city, source="builtin")
    for path, value in overrides(variant).items():
        if (path, value) in groups:
            setattr(cfg, path, groups[path, value]())
            continue
        *parents, leaf = path.split(".")
        node = cfg
        for p in parents:
            node = getattr(node, p)
        if not hasattr(node, leaf):
            raise SystemExit(f"variant {variant}: no config field {path}")
        setattr(node, leaf, value)
    return cfg


def run_one(
    city: str, variant: str, seed: int, out: str, max_episodes: int, max_wall_s: float, keep_training: bool
) -> dict:
    from uav_tl.training import Experiment

    cfg = configure(city, variant, seed)
    cfg.train.max_episodes = max_episodes
    cfg.train.max_wall_s = max_wall_s
    cfg.train.stop_on_convergence = not keep_training
    cfg.train.progress = False
    cfg.library.register = "none"
    cfg.library.history = False
    run_dir = Path(out) / f"{city}-{variant}" / f"seed{seed}"
    if run_dir.exists():
        raise SystemExit(f"{run_dir} exists: choose another --out")
    r = Experiment(cfg, run_dir).run()
    last = r["final"] or {}
    g_conv = None
    if r["converged"]:
        window = [p for p in r["curve"] if r["t_adapt_episodes"] <= p["episodes"] <= r["t_adapt_confirmed_episodes"]]
        g_conv = statistics.fmean(p["gain_share"] for p in window)
    return {
        "city": city,
        "variant": variant,
        "seed": seed,
        "converged": r["converged"],
        "t_adapt_episodes": r["t_adapt_episodes"],
        "t_adapt_wall_s": r["t_adapt_wall_s"],
        "gain_share_at_convergence": g_conv,
        "final_success": last.get("success_rate"),
        "final_gain_share": last.get("gain_share"),
        "final_regret": last.get("regret_ratio"),
        "episodes": r["counters"]["episodes"],
        "wall_s": round(r["counters"]["wall_s"], 1),
        "run_dir": str(run_dir),
    }


def summarise(runs: list[dict]) -> dict:
    conv = [r for r in runs if r["converged"]]
    out = {"converged": f"{len(conv)}/{len(runs)}"}
    if conv:
        eps = [r["t_adapt_episodes"] for r in conv]
        wall = [r["t_adapt_wall_s"] for r in conv]
        g = [r["gain_share_at_convergence"] for r in conv]
        out.update(
            median_episodes=statistics.median(eps),
            min_episodes=min(eps),
            max_episodes=max(eps),
            median_wall_s=round(statistics.median(wall), 1),
            min_wall_s=round(min(wall), 1),
            max_wall_s=round(max(wall), 1),
            median_gain_share_at_convergence=round(statistics.median(g), 3),
        )
    finals = [r["final_gain_share"] for r in runs if r["final_gain_share"] is not None]
    out["median_final_success"] = round(statistics.median(r["final_success"] or 0.0 for r in runs), 3)
    if finals:
        out["median_final_gain_share"] = round(statistics.median(finals), 3)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--variants", default="default", help=f"from {', '.join(VARIANTS)}; a+b composes two")
    ap.add_argument("--cities", default="york", help="comma-separated built-in cities")
    ap.add_argument(
        "--protocol",
        action="store_true",
        help=f"every city the reproduction uses, --seeds each and 5 on {', '.join(PROTOCOL_EXTRA_SEEDS)}",
    )
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--max-episodes", type=int, default=200000)
    ap.add_argument("--max-wall-s", type=float, default=600.0, help="training budget per run")
    ap.add_argument("--keep-training", action="store_true", help="run out the budget after converging")
    ap.add_argument("--out", default=None, help="where run folders go (default: a new temp folder)")
    ap.add_argument("--quick", action="store_true", help="2 seeds of the default on york, 120 s each")
    args = ap.parse_args()
    if args.quick:
        args.seeds, args.variants, args.cities, args.max_wall_s = 2, "default", "york", 120.0
    variants = args.variants.split(",")
    for v in variants:
        overrides(v)  # fails early on a typo
    cities = list(PROTOCOL) if args.protocol else args.cities.split(",")
    from uav_tl.cities.catalog import builtin_names

    unknown = [c for c in cities if c not in builtin_names()]
    if unknown:
        raise SystemExit(f"unknown city/cities {unknown}; choose from {', '.join(builtin_names())}")
    out = args.out or tempfile.mkdtemp(prefix="uav-tl-converge-")
    print(f"run folders: {out}", flush=True)

    def n_seeds(city: str) -> int:
        return max(args.seeds, 5) if args.protocol and city in PROTOCOL_EXTRA_SEEDS else args.seeds

    # seed-major order: every city's first seed finishes before any city's second
    jobs = [(c, v, s) for s in range(max(map(n_seeds, cities))) for c in cities for v in variants if s < n_seeds(c)]
    start = time.perf_counter()
    runs: list[dict] = []
    with ProcessPoolExecutor(args.jobs, mp_context=get_context("spawn")) as pool:
        futures = [
            pool.submit(run_one, c, v, s, out, args.max_episodes, args.max_wall_s, args.keep_training)
            for c, v, s in jobs
        ]
        for fut in as_completed(futures):
            r = fut.result()
            runs.append(r)
            print(json.dumps(r), flush=True)
    summary = {
        f"{c}_{v}": summarise([r for r in runs if r["variant"] == v and r["city"] == c])
        for c in cities
        for v in variants
    }
    (Path(out) / "summary.json").write_text(json.dumps({"runs": runs, "summary": summary}, indent=2))
    figures: dict = {"total_wall_s": round(time.perf_counter() - start, 1), "max_wall_s_per_run": args.max_wall_s}
    for v in variants:
        vr = [r for r in runs if r["variant"] == v]
        conv = [r for r in vr if r["converged"]]
        figures[f"{v}_runs_converged"] = f"{len(conv)}/{len(vr)}"
        cities_conv = [c for c in cities if all(r["converged"] for r in vr if r["city"] == c)]
        figures[f"{v}_cities_all_seeds_converged"] = f"{len(cities_conv)}/{len(cities)}"
        per_city = [summary[f"{c}_{v}"].get("median_wall_s") for c in cities]
        if all(m is not None for m in per_city):
            figures[f"{v}_max_city_median_wall_s"] = max(per_city)
    for key, s in summary.items():
        figures[f"{key}_converged"] = s["converged"]
        for k in ("median_episodes", "median_wall_s", "median_gain_share_at_convergence"):
            if k in s:
                figures[f"{key}_{k}"] = s[k]
    print(json.dumps(figures))


if __name__ == "__main__":
    main()
