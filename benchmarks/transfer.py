"""Transfer with model selection on one new city: T_adapt per strategy and source, zero-shot
success of each source, and the fine-tuning dip with the paper's recipe and with the remedy.

Protocol (SPEC §4, §7): a library of scratch models of the paper's library cities
(birmingham, manchester, london, rosslyn; twins on their ray-traced maps) plus M_G trained in
``synthetic_average``, all seed 0. Then, on the target city (default york), for each seed:
scratch; transfer from each library model (``source=<city>``); M_G; and selection. Transfer
runs use the paper's fine-tuning recipe (epsilon 0.5) and the remedy (``finetune=guarded``).
Every run trains until convergence (T_adapt: success >= 90 % and regret <= 1.10 on 256 pairs,
twice in a row) or its budget (with ``--dip-episodes N`` transfer runs fly N episodes whatever
happens, so the dip is measured over the same stretch for every recipe); all runs' results land under ``--out`` and in the library's
transfer history. The baseline of every ratio is scratch on the same city, same seeds, same run.

    python benchmarks/transfer.py --target york --seeds 3 --out /tmp/transfer-york
    python benchmarks/transfer.py --target york --strategies mg --library <out>/library \
        --recipes paper,low_eps,prefill,freeze,small_lr,guarded      # the remedies, one by one, on M_G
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

LIBRARY = ("birmingham", "manchester", "london", "rosslyn")
MG_CITY = "synthetic_average"
RECIPES = {  # fine-tuning recipes (FineTuneConfig fields); "guarded" is conf/finetune/guarded.yaml
    "paper": {"eps_init": 0.5, "prefill_frames": 0, "freeze_episodes": 0, "lr_scale": 1.0, "lr_scale_episodes": 0},
    "low_eps": {"eps_init": 0.1, "prefill_frames": 0},
    "prefill": {"prefill_frames": 8192, "prefill_epsilon": 0.05},
    "freeze": {"freeze_episodes": 300, "prefill_frames": 0},
    "small_lr": {"lr_scale": 0.3, "lr_scale_episodes": 300, "prefill_frames": 0},
    "prefill_long": {"prefill_frames": 16384, "prefill_epsilon": 0.05},
    "prefill_small_lr": {"prefill_frames": 8192, "prefill_epsilon": 0.05, "lr_scale": 0.3, "lr_scale_episodes": 300},
    "combined": {"eps_init": 0.1, "prefill_frames": 8192, "prefill_epsilon": 0.05, "lr_scale": 0.3,
                 "lr_scale_episodes": 300},
    "guarded": {"prefill_frames": 8192, "prefill_epsilon": 0.05},

}


def run_one(job: dict) -> dict:
    from uav_tl.cities.catalog import CityConfig
    from uav_tl.training import ExperimentConfig
    from uav_tl.transfer.strategies import run_experiment

    cfg = ExperimentConfig(seed=job["seed"])
    cfg.city = CityConfig(name=job["city"], source="builtin")
    cfg.strategy.name = job["strategy"]
    cfg.source = job.get("source")
    cfg.strategy.selectable = job.get("selectable", "converged")
    cfg.library.path = job["library"]
    cfg.library.register = job.get("register", "none")
    cfg.train.progress = False
    cfg.train.max_episodes = job["max_episodes"]
    cfg.train.max_wall_s = job["max_wall_s"]
    if job.get("dip_episodes") and job["strategy"] != "scratch":
        cfg.train.max_episodes, cfg.train.stop_on_convergence = job["dip_episodes"], False
    if job["strategy"] == "scratch":
        cfg.agent.eps_init = 1.0
    for k, v in RECIPES[job.get("recipe", "paper")].items():
        setattr(cfg.finetune, k, v)
    r = run_experiment(cfg, Path(job["out"]) / job["name"])
    dip = r.get("finetune_dip") or {}
    src = r.get("source") or {}
    return {**{k: job.get(k) for k in ("name", "city", "strategy", "source", "recipe", "seed")},
            "picked": src.get("city"), "picked_kind": src.get("kind"), "similarity": src.get("similarity"),
            "t_adapt_episodes": r["t_adapt_episodes"], "t_adapt_wall_s": r["t_adapt_wall_s"],
            "episodes": r["counters"]["episodes"], "zero_shot_success": dip.get("zero_shot_success"),
            "min_success": dip.get("min_success"), "dip": dip.get("dip"),
            "final_success": (r["final"] or {}).get("success_rate"), "final_regret": (r["final"] or {}).get("regret_ratio")}


def summary(rows: list[dict]) -> dict:
    t = [r["t_adapt_episodes"] if r["t_adapt_episodes"] is not None else r["episodes"] for r in rows]
    out = {"n": len(rows), "converged": sum(r["t_adapt_episodes"] is not None for r in rows),
           "t_adapt_mean": round(statistics.mean(t), 1), "t_adapt_std": round(statistics.stdev(t), 1) if len(t) > 1 else 0.0,
           "t_adapt_runs": t}
    for key in ("zero_shot_success", "dip", "min_success"):
        vals = [r[key] for r in rows if r[key] is not None]
        if vals:
            out[f"{key}_mean"] = round(statistics.mean(vals), 3)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--target", default="york")
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--out", default=None)
    ap.add_argument("--max-wall-s", type=float, default=120.0, help="per run")
    ap.add_argument("--recipes", default="paper,guarded", help=f"from {', '.join(RECIPES)}")
    ap.add_argument("--sources", default=",".join(LIBRARY), help="library models to transfer from")
    ap.add_argument("--strategies", default="scratch,sources,mg,selection", help="which runs to make")
    ap.add_argument("--selectable", default="converged", help="strategy.selectable for selection runs")
    ap.add_argument("--tag", default="", help="suffix of the selection/mg run names")
    ap.add_argument("--dip-episodes", type=int, default=0,
                    help="fly transfer runs this many episodes without stopping at convergence (dip measurement)")
    ap.add_argument("--library", default=None, help="reuse a built library (skips building one)")
    args = ap.parse_args()
    out = Path(args.out or tempfile.mkdtemp(prefix="uav-tl-transfer-"))
    lib = args.library or str(out / "library")
    print(f"run folders and library: {out}", flush=True)
    start = time.perf_counter()
    base = {"library": lib, "out": str(out), "max_wall_s": args.max_wall_s, "dip_episodes": args.dip_episodes}
    build = [{**base, "name": f"library/{c}", "city": c, "strategy": "scratch", "seed": 0, "register": "city",
              "max_episodes": 5000} for c in LIBRARY]
    build.append({**base, "name": "library/mg", "city": MG_CITY, "strategy": "scratch", "seed": 0,
                  "register": "fallback", "max_episodes": 5000})
    if args.library:
        build = []
    wanted = set(args.strategies.split(","))
    jobs = []
    for s in range(args.seeds):
        if "scratch" in wanted:
            jobs.append({**base, "name": f"scratch/seed{s}", "city": args.target, "strategy": "scratch", "seed": s,
                         "max_episodes": 5000})
        for recipe in args.recipes.split(","):
            if "sources" in wanted:
                for c in args.sources.split(","):
                    jobs.append({**base, "name": f"{recipe}/from-{c}/seed{s}", "city": args.target,
                                 "strategy": "naive", "source": c, "recipe": recipe, "seed": s, "max_episodes": 2000})
            for strategy in ("mg", "selection"):
                if strategy in wanted:
                    jobs.append({**base, "name": f"{recipe}/{strategy}{args.tag}/seed{s}", "city": args.target,
                                 "strategy": strategy, "recipe": recipe, "seed": s, "max_episodes": 2000,
                                 "selectable": args.selectable})
    rows = []
    with ProcessPoolExecutor(args.jobs, mp_context=get_context("spawn")) as pool:
        for phase in (build, jobs):
            for r in pool.map(run_one, phase):
                rows.append(r)
                print(json.dumps(r), flush=True)
    runs = [r for r in rows if not r["name"].startswith("library/")]

    def group(r):
        if r["strategy"] == "scratch":
            return "scratch"
        what = f"from_{r['source']}" if r["source"] else r["name"].split("/")[1]
        return f"{r['recipe']}_{what}"

    groups: dict[str, list] = {}
    for r in runs:
        groups.setdefault(group(r), []).append(r)
    table = {g: summary(rs) for g, rs in groups.items()}
    (out / "summary.json").write_text(json.dumps({"runs": rows, "table": table}, indent=2))
    scratch = table["scratch"]["t_adapt_mean"] if "scratch" in table else float("nan")
    figures = {"target": args.target, "seeds": args.seeds, "total_wall_s": round(time.perf_counter() - start, 1),
               "scratch_t_adapt_mean_episodes": scratch}
    for g, s in table.items():
        if g == "scratch":
            continue
        figures[f"{g}_t_adapt_mean_episodes"] = s["t_adapt_mean"]
        figures[f"{g}_vs_scratch"] = round(s["t_adapt_mean"] / scratch, 3)
        if "dip_mean" in s:
            figures[f"{g}_dip_mean"] = s["dip_mean"]
    picked = {r["picked"] for r in runs if r["strategy"] == "selection"}
    figures["selection_picked"] = sorted(p for p in picked if p)
    print(json.dumps(figures))


if __name__ == "__main__":
    main()
