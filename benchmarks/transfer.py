"""Transfer with model selection on one new city: T_adapt per strategy and source, zero-shot
success of each source, and the fine-tuning dip with the paper's recipe and with the remedy.

``--matrix``: the source x target T_adapt matrix. One scratch model (seed 0, registered) of every
library city, every new city and M_G's city; then every (source, target) pair over the library
and new cities (source != target) for ``--seeds`` seeds with the library's default fine-tuning
(``finetune=guarded``) and a budget of ``--budget`` episodes (6 000, about the median scratch
T_adapt over these cities), beside scratch on each target over
the same seeds (seed 0 is the library model's own run; ``--library-target-seeds`` runs fewer seeds
where a library city is the target). A cell is the median T_adapt over the
seeds (a run that never converged counts as its whole budget) divided by the target's scratch
median: below 1 the source helps, above 1 it hurts. Also the zero-shot success and G of every
source on every target, and how well two things rank the cells (Spearman's rho against the
ratio): the city-feature similarity that selection uses, and the source's zero-shot G. Finished runs are
kept in ``--out`` and skipped when the command is run again (a killed sweep resumes).

Otherwise, the paper's protocol on one target city: a library of scratch models of the paper's library cities
(birmingham, manchester, london, rosslyn; twins on their ray-traced maps) plus M_G trained in
``synthetic_average``, all seed 0. Then, on the target city (default york), for each seed:
scratch; transfer from each library model (``source=<city>``); M_G; and selection. Transfer
runs use the paper's fine-tuning recipe (epsilon 0.5) and the remedy (``finetune=guarded``).
Every run trains until convergence (T_adapt: success >= 90 % and regret <= 1.10 on 256 pairs,
twice in a row) or its budget (with ``--dip-episodes N`` transfer runs fly N episodes whatever
happens, so the dip is measured over the same stretch for every recipe); all runs' results land
under ``--out`` and in the library's transfer history. The baseline of every ratio is scratch on
the same city, same seeds, same run.

    python benchmarks/transfer.py --matrix --seeds 3 --out /tmp/transfer-matrix   # source x target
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

from uav_tl.training.config import BUDGETS

LIBRARY = ("birmingham", "manchester", "london", "rosslyn")
NEW_CITIES = ("york", "ottawa", "beijing")
MG_CITY = "synthetic_average"
SCRATCH_BUDGET = BUDGETS["scratch"]  # +strategy=scratch
MATRIX_BUDGET = BUDGETS["transfer"]  # per transfer run of the matrix: a transfer's (about the median scratch T_adapt)
RECIPES = {  # fine-tuning recipes (FineTuneConfig fields); "guarded" is conf/finetune/guarded.yaml
    "paper": {"eps_init": 0.5, "prefill_frames": 0, "freeze_episodes": 0, "lr_scale": 1.0, "lr_scale_episodes": 0},
    "low_eps": {"eps_init": 0.1, "prefill_frames": 0},
    "prefill": {"prefill_frames": 8192, "prefill_epsilon": 0.05},
    "freeze": {"freeze_episodes": 300, "prefill_frames": 0},
    "small_lr": {"lr_scale": 0.3, "lr_scale_episodes": 300, "prefill_frames": 0},
    "prefill_long": {"prefill_frames": 16384, "prefill_epsilon": 0.05},
    "prefill_small_lr": {"prefill_frames": 8192, "prefill_epsilon": 0.05, "lr_scale": 0.3, "lr_scale_episodes": 300},
    "combined": {
        "eps_init": 0.1,
        "prefill_frames": 8192,
        "prefill_epsilon": 0.05,
        "lr_scale": 0.3,
        "lr_scale_episodes": 300,
    },
    "guarded": {"prefill_frames": 8192, "prefill_epsilon": 0.05},
}


# --task: the task's config groups (the oracle task is the default config; the twin task's learner
# is the mapping learner, which transfers its model of where the prior errs)
TASKS = {"oracle": ["env=oracle", "agent=ddqn"], "twin": ["env=twin", "agent=mapping"]}


def run_one(job: dict) -> dict:
    from uav_tl.cities.catalog import CityConfig
    from uav_tl.config import compose_experiment
    from uav_tl.transfer.strategies import run_experiment

    cfg = compose_experiment(TASKS[job.get("task", "oracle")])
    cfg.seed = job["seed"]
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
    if job["strategy"] == "scratch" and cfg.agent.algorithm == "ddqn":
        cfg.agent.eps_init = 1.0
    for k, v in RECIPES[job.get("recipe", "paper")].items():
        setattr(cfg.finetune, k, v)
    run_dir = Path(job["out"]) / job["name"]
    done = run_dir / "row.json"
    if done.exists():  # a finished run of an earlier, killed sweep
        return json.loads(done.read_text())
    if run_dir.exists():  # a run killed half-way: start it again
        import shutil

        shutil.rmtree(run_dir)
    r = run_experiment(cfg, run_dir)
    dip = r.get("finetune_dip") or {}
    src = r.get("source") or {}
    row = {
        **{k: job.get(k) for k in ("name", "city", "strategy", "source", "recipe", "seed")},
        "picked": src.get("city"),
        "picked_kind": src.get("kind"),
        "similarity": src.get("similarity"),
        "t_adapt_episodes": r["t_adapt_episodes"],
        "t_adapt_wall_s": r["t_adapt_wall_s"],
        "budget_episodes": cfg.train.max_episodes,
        "episodes": r["counters"]["episodes"],
        "wall_s": r["counters"].get("wall_s"),
        "zero_shot_success": dip.get("zero_shot_success"),
        "zero_shot_gain_share": dip.get("zero_shot_gain_share"),
        "min_success": dip.get("min_success"),
        "dip": dip.get("dip"),
        "final_success": (r["final"] or {}).get("success_rate"),
        "final_gain_share": (r["final"] or {}).get("gain_share"),
        "final_regret": (r["final"] or {}).get("regret_ratio"),
    }
    done.write_text(json.dumps(row))
    return row


def t_adapt_or_budget(r: dict) -> int:
    """T_adapt, or the run's whole budget when it never converged (a censored run counts as a loss)."""
    return r["t_adapt_episodes"] if r["t_adapt_episodes"] is not None else r["budget_episodes"]


def matrix_markdown(table: dict, sources: list[str], targets: list[str]) -> str:
    """Rows: sources; columns: targets. A cell: median T_adapt / the target's scratch median
    (runs converged of runs; Z: runs that met the criterion zero-shot)."""
    head = "| source \\ target | " + " | ".join(targets) + " |"
    lines = [
        head,
        "|" + "---|" * (len(targets) + 1),
        "| scratch T_adapt, median (runs converged) | "
        + " | ".join(
            f"{table[t]['scratch']['t_adapt_median']:.0f} ({table[t]['scratch']['converged']}/"
            f"{table[t]['scratch']['n']})"
            for t in targets
        )
        + " |",
    ]
    for c in sources:
        cells = []
        for t in targets:
            v = table[t].get(c)
            if v is None:
                cells.append("-")
                continue
            z = f", Z{v['zero_shot_t_adapt']}" if v["zero_shot_t_adapt"] else ""
            cells.append(f"{v['ratio_vs_scratch']:.2f} ({v['converged']}/{v['n']}{z})")
        lines.append(f"| {c} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def feature_similarity(targets: list[str], sources: list[str]) -> dict:
    """S(target, source) by the library's city features (equal weights, the selection default),
    normalised over every city of the matrix and M_G's; M_G is its city."""
    from uav_tl.cities.catalog import CityConfig, build_city
    from uav_tl.transfer.similarity import Normalisers, SimilarityWeights, similarity

    names = sorted({*targets, *sources, MG_CITY})
    feats = {c: build_city(CityConfig(name=c, source="builtin")).features() for c in names}
    norms = Normalisers.from_features(list(feats.values()))
    return {
        (c, t): float(
            similarity(feats[t], [feats[MG_CITY if c == "M_G" else c]], weights=SimilarityWeights(), norms=norms)[0]
        )
        for t in targets
        for c in [*sources, "M_G"]
        if c != t
    }


def matrix(args, out: Path) -> None:
    """The source x target T_adapt matrix (module docstring)."""
    start = time.perf_counter()
    lib = str(out / "library")
    base = {"library": lib, "out": str(out), "recipe": "guarded", "task": args.task}
    sources = args.sources.split(",") if args.sources else [*LIBRARY, *NEW_CITIES]
    targets = [c for c in args.targets.split(",")] if args.targets else sources
    build = [
        {
            **base,
            "name": f"scratch/{c}/seed0",
            "city": c,
            "strategy": "scratch",
            "seed": 0,
            "register": "city",
            "max_episodes": SCRATCH_BUDGET,
            "max_wall_s": 900.0,
        }
        for c in sources
    ]
    build.append(
        {
            **base,
            "name": "scratch/mg/seed0",
            "city": MG_CITY,
            "strategy": "scratch",
            "seed": 0,
            "register": "fallback",
            "max_episodes": SCRATCH_BUDGET,
            "max_wall_s": 900.0,
        }
    )
    jobs = []
    for s in range(args.seeds):  # seed-major: a sweep cut short still has whole seeds
        for t in targets:
            if t in LIBRARY and s >= args.library_target_seeds:
                continue
            if s > 0:
                jobs.append(
                    {
                        **base,
                        "name": f"scratch/{t}/seed{s}",
                        "city": t,
                        "strategy": "scratch",
                        "seed": s,
                        "max_episodes": SCRATCH_BUDGET,
                        "max_wall_s": 900.0,
                    }
                )
            for c in [*sources, "M_G"]:
                if c == t:
                    continue
                jobs.append(
                    {
                        **base,
                        "name": f"transfer/{c}-to-{t}/seed{s}",
                        "city": t,
                        "seed": s,
                        "strategy": "mg" if c == "M_G" else "transfer",
                        "source": None if c == "M_G" else c,
                        "max_episodes": args.budget,
                        "max_wall_s": 600.0,
                    }
                )
    print(f"{len(build)} library runs, then {len(jobs)} runs, into {out}", flush=True)
    rows = []
    with ProcessPoolExecutor(args.jobs, mp_context=get_context("spawn")) as pool:
        for phase in (build, jobs):
            for r in pool.map(run_one, phase):
                rows.append(r)
                print(
                    json.dumps(
                        {
                            k: r[k]
                            for k in (
                                "name",
                                "t_adapt_episodes",
                                "episodes",
                                "wall_s",
                                "zero_shot_success",
                                "zero_shot_gain_share",
                            )
                        }
                    ),
                    flush=True,
                )
    scratch = {t: [r for r in rows if r["strategy"] == "scratch" and r["city"] == t] for t in targets}
    cells, table = {}, {}
    for t in targets:
        base_t = statistics.median(t_adapt_or_budget(r) for r in scratch[t])
        table[t] = {
            "scratch": {
                "t_adapt_median": base_t,
                "t_adapt_runs": [t_adapt_or_budget(r) for r in scratch[t]],
                "converged": sum(r["t_adapt_episodes"] is not None for r in scratch[t]),
                "n": len(scratch[t]),
            }
        }
        for c in [*sources, "M_G"]:
            rs = [
                r
                for r in rows
                if r["strategy"] != "scratch"
                and r["city"] == t
                and (r["source"] == c or (c == "M_G" and r["strategy"] == "mg"))
            ]
            if not rs:
                continue
            t_runs = [t_adapt_or_budget(r) for r in rs]
            med = statistics.median(t_runs)
            table[t][c] = {
                "t_adapt_median": med,
                "t_adapt_runs": t_runs,
                "ratio_vs_scratch": round(med / base_t, 3),
                "converged": sum(r["t_adapt_episodes"] is not None for r in rs),
                "n": len(rs),
                "zero_shot_t_adapt": sum(r["t_adapt_episodes"] == 0 for r in rs),
                "zero_shot_success_median": statistics.median(r["zero_shot_success"] for r in rs),
                "zero_shot_gain_share_median": round(statistics.median(r["zero_shot_gain_share"] for r in rs), 3),
            }
            cells[(c, t)] = table[t][c]
    sims = feature_similarity(targets, sources)
    for (c, t), cell in cells.items():
        cell["similarity"] = round(sims[(c, t)], 3)
    md = matrix_markdown(table, [*sources, "M_G"], targets)
    (out / "summary.json").write_text(json.dumps({"runs": rows, "table": table, "markdown": md}, indent=2))
    print(md, flush=True)
    ratios = [v["ratio_vs_scratch"] for v in cells.values()]
    helps = sum(v["ratio_vs_scratch"] < 1.0 and v["converged"] > v["n"] / 2 for v in cells.values())
    figures = {
        "seeds": args.seeds,
        "targets": targets,
        "sources": [*sources, "M_G"],
        "total_wall_s": round(time.perf_counter() - start, 1),
        "cells": len(cells),
        "cells_helping": helps,
        "cells_hurting": sum(r > 1.0 for r in ratios),
        "ratio_median": round(statistics.median(ratios), 3),
        "ratio_min": min(ratios),
        "ratio_max": max(ratios),
        "zero_shot_t_adapt_runs": sum(v["zero_shot_t_adapt"] for v in cells.values()),
        "transfer_runs": sum(v["n"] for v in cells.values()),
        "transfer_converged_runs": sum(v["converged"] for v in cells.values()),
    }
    from scipy.stats import spearmanr

    keys = list(cells)
    ratio = [cells[k]["ratio_vs_scratch"] for k in keys]
    for name, x in (
        ("similarity", [cells[k]["similarity"] for k in keys]),
        ("zero_shot_gain_share", [cells[k]["zero_shot_gain_share_median"] for k in keys]),
    ):
        rho, p = spearmanr(x, ratio)  # does this predict which source helps? (negative: higher x, faster)
        figures[f"spearman_{name}_vs_ratio"], figures[f"spearman_{name}_vs_ratio_p"] = (
            round(float(rho), 3),
            round(float(p), 4),
        )
    for t in targets:
        figures[f"{t}_scratch_t_adapt_median_episodes"] = table[t]["scratch"]["t_adapt_median"]
        for c in [*sources, "M_G"]:
            if c in table[t]:
                figures[f"{c}_to_{t}_vs_scratch"] = table[t][c]["ratio_vs_scratch"]
    print(json.dumps(figures))


def summary(rows: list[dict]) -> dict:
    t = [r["t_adapt_episodes"] if r["t_adapt_episodes"] is not None else r["episodes"] for r in rows]
    out = {
        "n": len(rows),
        "converged": sum(r["t_adapt_episodes"] is not None for r in rows),
        "t_adapt_mean": round(statistics.mean(t), 1),
        "t_adapt_std": round(statistics.stdev(t), 1) if len(t) > 1 else 0.0,
        "t_adapt_runs": t,
    }
    for key in ("zero_shot_success", "dip", "min_success"):
        vals = [r[key] for r in rows if r[key] is not None]
        if vals:
            out[f"{key}_mean"] = round(statistics.mean(vals), 3)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--matrix", action="store_true", help="the source x target matrix (module docstring)")
    ap.add_argument(
        "--library-target-seeds",
        type=int,
        default=None,
        help="with --matrix: fewer seeds on the library cities as targets (default: --seeds)",
    )
    ap.add_argument("--budget", type=int, default=MATRIX_BUDGET, help="with --matrix: episodes per transfer run")
    ap.add_argument("--targets", default=None, help="with --matrix: the targets (default: library and new cities)")
    ap.add_argument("--target", default="york")
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--out", default=None)
    ap.add_argument("--max-wall-s", type=float, default=120.0, help="per run")
    ap.add_argument("--recipes", default="paper,guarded", help=f"from {', '.join(RECIPES)}")
    ap.add_argument(
        "--sources",
        default=None,
        help="library models to transfer from (default: the library cities; with --matrix, and the new cities)",
    )
    ap.add_argument("--strategies", default="scratch,sources,mg,selection", help="which runs to make")
    ap.add_argument("--selectable", default="converged", help="strategy.selectable for selection runs")
    ap.add_argument("--tag", default="", help="suffix of the selection/mg run names")
    ap.add_argument(
        "--dip-episodes",
        type=int,
        default=0,
        help="fly transfer runs this many episodes without stopping at convergence (dip measurement)",
    )
    ap.add_argument("--library", default=None, help="reuse a built library (skips building one)")
    ap.add_argument(
        "--task",
        default="oracle",
        choices=sorted(TASKS),
        help="oracle: the truth-observed task's DDQN; twin: env=twin agent=mapping (docs/twin.md)",
    )
    args = ap.parse_args()

    out = Path(args.out or tempfile.mkdtemp(prefix="uav-tl-transfer-"))
    if args.matrix:
        if args.library_target_seeds is None:
            args.library_target_seeds = args.seeds
        return matrix(args, out)
    lib = args.library or str(out / "library")
    print(f"run folders and library: {out}", flush=True)
    start = time.perf_counter()
    base = {
        "library": lib,
        "out": str(out),
        "max_wall_s": args.max_wall_s,
        "dip_episodes": args.dip_episodes,
        "task": args.task,
    }
    build = [
        {
            **base,
            "name": f"library/{c}",
            "city": c,
            "strategy": "scratch",
            "seed": 0,
            "register": "city",
            "max_episodes": 5000,
        }
        for c in LIBRARY
    ]
    build.append(
        {
            **base,
            "name": "library/mg",
            "city": MG_CITY,
            "strategy": "scratch",
            "seed": 0,
            "register": "fallback",
            "max_episodes": 5000,
        }
    )
    if args.library:
        build = []
    wanted = set(args.strategies.split(","))
    jobs = []
    for s in range(args.seeds):
        if "scratch" in wanted:
            jobs.append(
                {
                    **base,
                    "name": f"scratch/seed{s}",
                    "city": args.target,
                    "strategy": "scratch",
                    "seed": s,
                    "max_episodes": 5000,
                }
            )
        for recipe in args.recipes.split(","):
            if "sources" in wanted:
                for c in (args.sources or ",".join(LIBRARY)).split(","):
                    jobs.append(
                        {
                            **base,
                            "name": f"{recipe}/from-{c}/seed{s}",
                            "city": args.target,
                            "strategy": "naive",
                            "source": c,
                            "recipe": recipe,
                            "seed": s,
                            "max_episodes": 2000,
                        }
                    )
            for strategy in ("mg", "selection"):
                if strategy in wanted:
                    jobs.append(
                        {
                            **base,
                            "name": f"{recipe}/{strategy}{args.tag}/seed{s}",
                            "city": args.target,
                            "strategy": strategy,
                            "recipe": recipe,
                            "seed": s,
                            "max_episodes": 2000,
                            "selectable": args.selectable,
                        }
                    )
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
    figures = {
        "target": args.target,
        "seeds": args.seeds,
        "total_wall_s": round(time.perf_counter() - start, 1),
        "scratch_t_adapt_mean_episodes": scratch,
    }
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
