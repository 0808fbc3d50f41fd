"""Scratch training to convergence on the paper-sized map (960 m x 630 m at 5 m), several seeds.

What it compares: the DDQN from scratch on ``synthetic_a`` with
  * multi-step return length n = 5 against the paper's n = 30, and
  * the shaped reward (the default) against the paper's reward as written,
with everything else at the library defaults (relative observations, 20 m steps, 64 UAVs).
Every run trains for the same wall-clock budget (``--max-wall-s``, 150 s by default).
T_adapt is read from its evaluation curve: the first evaluation from which the greedy policy
meets the criterion (success >= 90 % and regret ratio <= 1.10 on 256 fixed launch/target
pairs) for 2 evaluations in a row. The final regret ratio is the last evaluation's, at the end
of the budget. ``shaped_n5_k1`` repeats the default with one gradient step per prioritized
sample (textbook PER) instead of 8.
Runs are single-threaded, two side by side (``--jobs 2`` on 2 cores): wall seconds are what
one run takes on a 2-core machine that trains two seeds at once.

Figures per variant: how many seeds converged, the median (and min/max) episodes and wall
seconds to convergence (T_adapt), and the median final regret ratio. Every run's config,
seed, curve and results are written under ``--out`` so each number can be traced and re-run.

    python benchmarks/converge.py                 # 5 seeds, 5 variants (about 40 min)
    python benchmarks/converge.py --quick         # 2 seeds of the default variant
    python benchmarks/converge.py --cities york,ottawa,beijing --variants shaped_n5 --seeds 3

``--cities`` trains on built-in cities (their shipped ray-traced maps) instead of
``synthetic_a``; figures are then prefixed with the city.
"""

from __future__ import annotations

import argparse
import json
import statistics
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context
from pathlib import Path

VARIANTS = {
    "shaped_n5": {"reward": "shaped", "n_steps": 5},
    "shaped_n5_k1": {"reward": "shaped", "n_steps": 5, "updates_per_sample": 1},
    "shaped_n30": {"reward": "shaped", "n_steps": 30},
    "paper_n5": {"reward": "paper", "n_steps": 5},
    "paper_n30": {"reward": "paper", "n_steps": 30},
    # the shaped reward with the exit penalty the first probe used (10 instead of 30)
    "shaped_n5_exit10": {"reward": "shaped", "n_steps": 5, "exit_penalty": 10.0},
    "shaped_n30_exit10": {"reward": "shaped", "n_steps": 30, "exit_penalty": 10.0},
    # the paper exactly as written: absolute observations (position + target), its reward, n = 30
    "paper_as_written": {"reward": "paper", "n_steps": 30, "obs_mode": "paper"},
}
DEFAULT_VARIANTS = "shaped_n5,shaped_n5_k1,shaped_n30,paper_n5,paper_n30"
DEFAULT_CITY = "synthetic_a"


def run_one(variant: str, seed: int, out: str, max_episodes: int, max_wall_s: float, city: str = DEFAULT_CITY) -> dict:
    from uav_tl.cities.catalog import CityConfig
    from uav_tl.training import Experiment, ExperimentConfig

    v = VARIANTS[variant]
    cfg = ExperimentConfig(seed=seed)
    if city != DEFAULT_CITY:
        cfg.city = CityConfig(name=city, source="builtin")
    cfg.env.reward.kind = v["reward"]
    cfg.env.obs_mode = v.get("obs_mode", cfg.env.obs_mode)
    cfg.env.reward.exit_penalty = v.get("exit_penalty", cfg.env.reward.exit_penalty)
    cfg.agent.n_steps = v["n_steps"]
    cfg.agent.updates_per_sample = v.get("updates_per_sample", cfg.agent.updates_per_sample)
    cfg.train.max_episodes = max_episodes
    cfg.train.max_wall_s = max_wall_s
    cfg.train.stop_on_convergence = False  # keep training for the whole budget: "final" is at its end
    cfg.train.progress = False
    run_dir = Path(out) / (variant if city == DEFAULT_CITY else f"{city}-{variant}") / f"seed{seed}"
    if run_dir.exists():
        raise SystemExit(f"{run_dir} exists: choose another --out")
    r = Experiment(cfg, run_dir).run()
    last = r["final"] or {}
    return {"city": city, "variant": variant, "seed": seed, "converged": r["converged"], "t_adapt_episodes": r["t_adapt_episodes"],
            "t_adapt_wall_s": r["t_adapt_wall_s"], "final_success": last.get("success_rate"),
            "final_regret": last.get("regret_ratio"), "episodes": r["counters"]["episodes"],
            "wall_s": r["counters"]["wall_s"]}


def summarise(runs: list[dict]) -> dict:
    conv = [r for r in runs if r["converged"]]
    out = {"converged": f"{len(conv)}/{len(runs)}"}
    if conv:
        eps = [r["t_adapt_episodes"] for r in conv]
        wall = [r["t_adapt_wall_s"] for r in conv]
        regret = [r["final_regret"] for r in conv if r["final_regret"] is not None] or [float("nan")]
        out.update(median_episodes=statistics.median(eps), min_episodes=min(eps), max_episodes=max(eps),
                   median_wall_s=round(statistics.median(wall), 1), min_wall_s=round(min(wall), 1),
                   max_wall_s=round(max(wall), 1), median_final_regret=round(statistics.median(regret), 4))
    out["median_final_success"] = round(statistics.median(r["final_success"] or 0.0 for r in runs), 3)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--variants", default=DEFAULT_VARIANTS, help=f"from {', '.join(VARIANTS)}")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--max-episodes", type=int, default=100000)
    ap.add_argument("--max-wall-s", type=float, default=150.0, help="training budget per run")
    ap.add_argument("--out", default=None, help="where run folders go (default: a new temp folder)")
    ap.add_argument("--quick", action="store_true", help="2 seeds of shaped_n5, 40 s each")
    ap.add_argument("--cities", default=DEFAULT_CITY, help="comma-separated built-in cities")
    args = ap.parse_args()
    if args.quick:
        args.seeds, args.variants, args.max_wall_s = 2, "shaped_n5", 40.0
    variants = args.variants.split(",")
    unknown = [v for v in variants if v not in VARIANTS]
    if unknown:
        raise SystemExit(f"unknown variant(s) {unknown}; choose from {', '.join(VARIANTS)}")
    out = args.out or tempfile.mkdtemp(prefix="uav-tl-converge-")
    print(f"run folders: {out}", flush=True)
    cities = args.cities.split(",")
    jobs = [(c, v, s) for c in cities for v in variants for s in range(args.seeds)]
    start = time.perf_counter()
    runs: list[dict] = []
    with ProcessPoolExecutor(args.jobs, mp_context=get_context("spawn")) as pool:
        futures = [pool.submit(run_one, v, s, out, args.max_episodes, args.max_wall_s, c) for c, v, s in jobs]
        for fut in futures:
            r = fut.result()
            runs.append(r)
            print(json.dumps(r), flush=True)
    def label(c: str, v: str) -> str:
        return v if c == DEFAULT_CITY else f"{c}_{v}"

    summary = {label(c, v): summarise([r for r in runs if r["variant"] == v and r["city"] == c])
               for c in cities for v in variants}
    (Path(out) / "summary.json").write_text(json.dumps({"runs": runs, "summary": summary}, indent=2))
    figures = {"total_wall_s": round(time.perf_counter() - start, 1), "seeds": args.seeds}
    for v, s in summary.items():
        figures[f"{v}_converged"] = s["converged"]
        for key in ("median_episodes", "median_wall_s", "min_wall_s", "max_wall_s", "median_final_regret"):
            if key in s:
                figures[f"{v}_{key}"] = s[key]
    print(json.dumps(figures))


if __name__ == "__main__":
    main()
