"""Continual learning of M_G, judged on a third city: M_G, M_G^1 (+york) and M_G^2 (+york,
+ottawa), with similarity-weighted against equal-weight aggregation (docs/method.md §5).

Starting from a library that holds M_G (trained in synthetic_average) and city models (e.g. the
one ``benchmarks/transfer.py`` builds), for each weighting: fold york, then ottawa, into M_G
with ``update_fallback`` (``--cl quick`` rounds), recording M_G's success and regret on its own
city, the new city and the earlier cities before and after each update (forgetting). Then
transfer each version to ``--target`` (beijing) over ``--seeds`` seeds with the library's
default fine-tuning and a ``--budget`` of 6 000 episodes (as ``benchmarks/transfer.py
--matrix``), recording zero-shot success and G, and T_adapt. The baseline ("no CL") is M_G
itself, transferred in the same run.

    python benchmarks/continual.py --library /tmp/transfer-matrix/library --seeds 3
    python benchmarks/continual.py --library /tmp/transfer-matrix-twin/library --seeds 3  # the twin task

The task is M_G's: its library entry's stored world and learner (``benchmarks/transfer.py --matrix
--task twin`` builds a library of the twin task's mapping learners).
"""

from __future__ import annotations

import argparse
import json
import shutil
import statistics
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context
from pathlib import Path

from uav_tl.training.config import BUDGETS


def fold(lib_path: str, weighting: str, rounds: int, seed: int, out: str) -> list[dict]:
    from uav_tl.continual import CLConfig
    from uav_tl.continual.rapp import update_fallback
    from uav_tl.library import SQLiteLibrary

    lib = SQLiteLibrary(lib_path)
    steps = []
    for city in ("york", "ottawa"):
        cl = CLConfig(rounds=rounds, eval_every=max(1, rounds // 3), weighting=weighting)
        t0 = time.perf_counter()
        e = update_fallback(city, cl=cl, library=lib, seed=seed, run_dir=Path(out) / f"cl-{weighting}-{city}")
        before, after = e.extra["log"][0], e.extra["log"][-1]
        steps.append(
            {
                "weighting": weighting,
                "version": e.version,
                "id": e.id,
                "added": city,
                "wall_s": round(time.perf_counter() - t0, 1),
                "similarity": e.extra["similarity"],
                "w0": e.extra["w0"],
                "before": {
                    k: (v["success_rate"], v["gain_share"], v["regret_ratio"])
                    for k, v in before.items()
                    if k != "round"
                },
                "after": {
                    k: (v["success_rate"], v["gain_share"], v["regret_ratio"]) for k, v in after.items() if k != "round"
                },
            }
        )
    return steps


def transfer(job: dict) -> dict:
    from uav_tl.cities.catalog import CityConfig
    from uav_tl.continual.rapp import training_setup_of
    from uav_tl.library import SQLiteLibrary
    from uav_tl.training import Experiment
    from uav_tl.transfer import ExperimentConfig
    from uav_tl.transfer.finetune import FineTune

    cfg = ExperimentConfig(seed=job["seed"])
    cfg.city = CityConfig(name=job["target"], source="builtin")
    # the world and learner M_G was trained with (the oracle task's DDQN, or the twin task's mapping learner)
    cfg.env, cfg.agent = training_setup_of(SQLiteLibrary(job["library"]).get(job["id"]))
    cfg.strategy.name = "mg"
    cfg.train.max_episodes, cfg.train.progress, cfg.train.max_wall_s = job["budget"], False, 600.0
    weights = SQLiteLibrary(job["library"]).load_weights(job["id"])
    r = Experiment(
        cfg,
        Path(job["out"]) / job["name"],
        callbacks=[FineTune(cfg.finetune)],  # the library's default fine-tuning, zero-shot evaluation first
        init_weights=weights,
        init_label=job["label"],
    ).run()
    dip = r["finetune_dip"] or {}
    return {
        "name": job["name"],
        "label": job["label"],
        "seed": job["seed"],
        "t_adapt_episodes": r["t_adapt_episodes"],
        "budget_episodes": job["budget"],
        "episodes": r["counters"]["episodes"],
        "zero_shot_success": dip.get("zero_shot_success"),
        "zero_shot_gain_share": dip.get("zero_shot_gain_share"),
        "dip": dip.get("dip"),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--library", required=True, help="a library with M_G (it is copied, never changed)")
    ap.add_argument("--target", default="beijing")
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--rounds", type=int, default=60)
    ap.add_argument("--budget", type=int, default=BUDGETS["transfer"], help="episodes per transfer run")
    ap.add_argument("--out", default=None)
    args = ap.parse_args()
    out = Path(args.out or tempfile.mkdtemp(prefix="uav-tl-continual-"))
    start = time.perf_counter()
    libs = {}
    for w in ("similarity", "equal"):
        libs[w] = str(out / f"library-{w}")
        shutil.copytree(args.library, libs[w])
    with ProcessPoolExecutor(2, mp_context=get_context("spawn")) as pool:
        folds = list(
            pool.map(
                fold,
                [libs["similarity"], libs["equal"]],
                ["similarity", "equal"],
                [args.rounds] * 2,
                [0, 0],
                [str(out)] * 2,
            )
        )
        from uav_tl.library import SQLiteLibrary

        mg0 = SQLiteLibrary(libs["similarity"]).versions("synthetic_average", "fallback")[0]
        models = [("M_G", libs["similarity"], mg0.id)]
        for steps in folds:
            for st in steps:
                models.append((f"M_G^{st['version'] - mg0.version} {st['weighting']}", libs[st["weighting"]], st["id"]))
        jobs = [
            {
                "name": f"{label.replace(' ', '-').replace('^', '')}/seed{s}",
                "label": label,
                "library": lib,
                "id": i,
                "target": args.target,
                "seed": s,
                "out": str(out),
                "budget": args.budget,
            }
            for label, lib, i in models
            for s in range(args.seeds)
        ]
        rows = list(pool.map(transfer, jobs))
    table = {}
    for label, _, _ in models:
        rs = [r for r in rows if r["label"] == label]
        t = [r["t_adapt_episodes"] if r["t_adapt_episodes"] is not None else r["episodes"] for r in rs]
        table[label] = {
            "t_adapt_runs": t,
            "t_adapt_mean": round(statistics.mean(t), 1),
            "t_adapt_std": round(statistics.stdev(t), 1) if len(t) > 1 else 0.0,
            "converged": sum(r["t_adapt_episodes"] is not None for r in rs),
            "n": len(rs),
            "zero_shot_success_mean": round(statistics.mean(r["zero_shot_success"] for r in rs), 3),
            "zero_shot_gain_share_mean": round(statistics.mean(r["zero_shot_gain_share"] for r in rs), 3),
        }
    (out / "summary.json").write_text(json.dumps({"folds": folds, "transfers": rows, "table": table}, indent=2))
    for steps in folds:
        for st in steps:
            print(json.dumps(st))
    figures = {
        "target": args.target,
        "seeds": args.seeds,
        "rounds": args.rounds,
        "total_wall_s": round(time.perf_counter() - start, 1),
    }
    for label, s in table.items():
        key = label.replace(" ", "_").replace("^", "")
        figures[f"{key}_t_adapt_mean_episodes"] = s["t_adapt_mean"]
        figures[f"{key}_zero_shot_success"] = s["zero_shot_success_mean"]
        figures[f"{key}_zero_shot_gain_share"] = s["zero_shot_gain_share_mean"]
        figures[f"{key}_converged_runs"] = s["converged"]
    print(json.dumps(figures))


if __name__ == "__main__":
    main()
