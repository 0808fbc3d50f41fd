"""The generalist on cities it never trained in, against model selection and scratch.

The generalist is trained over ``--train-cities`` at once in one batched world
(``+strategy=scratch +experiment=<--experiment>``): on the twin task (``generalist``, the default)
the mapping learner with one model of where the prior errs, fitted on every city's measurements
(docs/twin.md, "The generalist"); on the oracle task (``--experiment generalist_oracle``) the crop
observation and the planning Q-network ``agent=vin`` (``--generalist-agent cnn`` for the
convolutional network, which changes the generalist's arms only; docs/generalist.md).

Compares, on each held-out city and for each seed:
* **generalist, zero-shot**: the generalist of that seed flown greedily with no fine-tuning on the
  city's fixed evaluation pairs (the mapping learner: a fresh learner of the city with the
  generalist's model and nothing measured): success, G, and whether it meets the convergence
  criterion (T_adapt = 0: a frozen greedy policy on fixed pairs scores the same at every evaluation
  of the window);
* **generalist, fine-tuned** (``+strategy=generalist``): T_adapt when training goes on from it;
* **selection** (``+strategy=selection``): the paper's method, the most similar library city's model
  (scratch models of the same training cities, seed 0, plus M_G) fine-tuned: its zero-shot and T_adapt;
* **scratch** (``+strategy=scratch``): T_adapt from random weights;
* **scratch_crop** (optional, ``--arms ...,scratch_crop``): scratch with the generalist's
  observation and network (``env=twin_crop``, or ``env=crop agent=<--generalist-agent>``), what
  starting from the generalist saves.
For context each city's best map-blind policy's G is given (the criterion must reject it: it does on
every held-out city of the default set), and the **crop planner**'s (``uav_tl.agent.crop_planner``):
the world's own costs planned over what the crop shows, with no learning, the reference of what a
policy of the generalist's observation can reach; and the generalist's network with its initial
weights (``untrained_network``: the architecture before any learning, which must fail); on the twin
task also the best no-learning planner on the prior (``best_prior_planner``). Means come
with 95 % Student-t intervals over the seeds; a run that never converged counts as its budget in
the T_adapt means and is counted apart.

Every run is a ``python -m uav_tl.train`` command (printed), its config saved in its folder under
``--out``; finished runs are skipped when the command is run again (a killed benchmark resumes, a
killed run resumes from its checkpoint). ``--arms zero_shot`` measures only the generalist's
zero-shot, the cheap part. The training cost of the generalists (wall time, episodes) is reported
next to the cost of the per-city library that selection needs.

    python benchmarks/generalist.py --out /tmp/generalist                      # 5 seeds, all arms
    python benchmarks/generalist.py --out /tmp/generalist --seeds 0,1 --arms zero_shot
    python benchmarks/generalist.py --quick --out /tmp/generalist-quick         # minutes: a smoke run
    python benchmarks/generalist.py --out /tmp/generalist --report-only          # what has run so far

The last line is one JSON object: ``heldout_zero_shot_converged`` (held-out cities where the
generalist meets the criterion zero-shot for at least half of the seeds), ``heldout_cities``,
``median_heldout_G`` (median over the held-out cities of the mean zero-shot G over seeds),
``median_heldout_G_minus_prior_planner`` (on the twin task: the median over the held-out cities of
that G minus the best no-learning planner's G on the prior; has the generalist learnt how the twin
errs?), and ``cities``: per held-out city, per arm, success, G and T_adapt with their intervals.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import math
import statistics
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

from uav_tl.agent.network import describe_signature
from uav_tl.cities.osm import is_osm_file, osm_city_name
from uav_tl.library import open_library
from uav_tl.reproduce.tables import describe
from uav_tl.training.config import BUDGETS as B

TRAIN_CITIES = (  # the paper's library and new cities' twins but york, and the real scenes but florence
    "birmingham",
    "manchester",
    "london",
    "rosslyn",
    "ottawa",
    "beijing",
    "munich",
    "etoile",
    "san_francisco",
)
OSM_CITY = str(Path(__file__).resolve().parents[1] / "uav_tl" / "data" / "osm" / "munich-small.osm")
HELDOUT = ("florence", "york", OSM_CITY)  # real geometry, a paper city's twin, an OpenStreetMap import
ARMS = ("zero_shot", "generalist", "selection", "scratch", "scratch_crop")
DEFAULT_ARMS = ARMS[:4]
# the arms' budgets: the strategies' own (uav_tl/training/config.py)
BUDGETS = {
    "generalist": B["transfer"],
    "selection": B["transfer"],
    "scratch": B["scratch"],
    "scratch_crop": B["scratch"],
}
STRATEGY = {"scratch_crop": ["+strategy=scratch"]}  # an arm's strategy, if not its name (+ its world and agent)


def city_name(arg: str) -> str:
    return osm_city_name(arg) if is_osm_file(arg) else arg


def city_overrides(arg: str) -> list[str]:
    return ["city=osm", f"city.osm_file={arg}"] if is_osm_file(arg) else [f"city={arg}"]


def by_content(cfg: dict) -> dict:
    """``cfg`` with every ``*_file`` setting that names an existing file replaced by its content's
    digest: the same OpenStreetMap extract read from another checkout is the same city."""

    def norm(key, value):
        if isinstance(value, dict):
            return {k: norm(k, v) for k, v in value.items()}
        if str(key).endswith("_file") and isinstance(value, str) and Path(value).is_file():
            return "sha256:" + hashlib.sha256(Path(value).read_bytes()).hexdigest()
        return value

    return norm("", cfg)


def settings_changed(saved: dict, overrides: list[str]) -> list[str]:
    """What differs between a run's saved config (``config.json``, or a library entry's) and the one
    ``overrides`` compose now, compared as a resumed run's is (the settings a resumed run may change,
    e.g. compiling, do not count; the budget does), an OSM file by its content, and the crop's
    settings only where a crop is observed."""
    from dataclasses import asdict

    from uav_tl.config import compose_experiment
    from uav_tl.training.experiment import config_changes

    cfg = compose_experiment(overrides)
    saved, want = by_content(saved), by_content(asdict(cfg))
    changed = config_changes(saved, want, asdict(type(cfg)()))
    if "crop" not in (saved["env"]["obs_mode"], want["env"]["obs_mode"]):
        # the crop's settings act only on a crop observation (-- env.crop_coarse_m=80 leaves
        # selection's and scratch's patch runs as they are)
        changed = [c for c in changed if not c.startswith("env.crop_")]
    old_budget, budget = saved["train"]["max_episodes"], want["train"]["max_episodes"]
    if old_budget != budget:
        changed.append(f"train.max_episodes: {old_budget} -> {budget}")
    return changed


def finished_elsewise(jobs: list[tuple[list[str], Path, Path]]) -> str | None:
    """The first finished run among ``jobs`` (folders with results) whose saved config is not the
    one its overrides compose now (:func:`settings_changed`), as one line; None if there is none. A
    finished run is skipped, not rerun, so an ``--out`` holding runs of other settings (``--
    agent.lr=...``) must not be reported as if they were of these."""
    from uav_tl.training.experiment import CONFIG_FILE

    for overrides, run_dir, _ in jobs:
        if not (run_dir / "results.json").is_file():
            continue
        changed = settings_changed(json.loads((run_dir / CONFIG_FILE).read_text()), overrides)
        if changed:
            return f"{run_dir} holds a finished run of other settings ({'; '.join(changed)}): use another --out"
    return None


def train(overrides: list[str], run_dir: Path, log: Path) -> int:
    """One ``python -m uav_tl.train`` run (resumed if its folder holds a checkpoint), its output in ``log``."""
    if (run_dir / "results.json").is_file():
        return 0
    cmd = [sys.executable, "-m", "uav_tl.train", *overrides, "resume=true", f"hydra.run.dir={run_dir}"]
    print("[generalist] " + " ".join(cmd), flush=True)
    log.parent.mkdir(parents=True, exist_ok=True)
    with open(log, "a") as fh:
        return subprocess.call(cmd, stdout=fh, stderr=subprocess.STDOUT)


def build(cmd: list[str]) -> None:
    print("[generalist] " + " ".join(cmd), flush=True)
    rc = subprocess.call(cmd)
    if rc:
        sys.exit(f"[generalist] failed ({rc}): {' '.join(cmd)}")


def generalists(
    library, train_cities: list[str], seeds: list[int], episodes: int, network: dict, overrides=None
) -> dict[int, object]:
    """The newest generalist of each seed over exactly ``train_cities``, of the ``network`` the
    generalist's config builds now (another observation, e.g. without the coarse view, is another
    model), trained with a budget of ``episodes`` (a generalist resumed with a larger budget is
    another one) and, given ``overrides(seed)`` (step 1's command), with the config they compose
    (``-- train.frames_per_update=8`` trains another generalist of the same network)."""
    from uav_tl.library import of_network

    def same_config(e) -> bool:
        return overrides is None or not settings_changed(e.config, overrides(e.seed))

    names = [city_name(c) for c in train_cities]
    return {
        e.seed: e
        for e in of_network(library.list(kind="generalist"), network)
        if e.extra.get("train_cities") == names
        and e.seed in seeds
        and e.config.get("train", {}).get("max_episodes") == episodes
        and same_config(e)
    }


def generalist_network(experiment: str, extra: list[str]) -> dict:
    """The network signature of the generalist that step 1 trains (its config, composed as the run's)."""
    from uav_tl.agent.interface import network_signature_for
    from uav_tl.agent.network import canonical_signature
    from uav_tl.config import compose_experiment

    cfg = compose_experiment(["+strategy=scratch", f"+experiment={experiment}", *extra])
    return canonical_signature(network_signature_for(cfg.agent, cfg.env))


def references(cm, extra: list[str], experiment: str = "generalist") -> dict:
    """The no-learning references on a city (``cm``, built with the prior the generalist observes),
    each its success, G and the criterion, for the generalist's config (composed as the run's):

    * ``crop_planner``: the crop planner on the crop the generalist observes (without its coarse
      view: on the twin task the crop of the prior); None where it cannot plan (a crop whose points
      are not one move apart);
    * ``untrained_network``: the generalist before any learning: a Q-network with its initial weights
      (seed 0; the planning network's initial costs are all equal, so it flies a shortest path,
      blind to the map), or a mapping learner with no correction and nothing measured (Dijkstra on
      the optimistic prior);
    * ``best_prior_planner`` (the twin task only): the best of the twin's no-learning planners on the
      prior (:func:`~uav_tl.training.evaluation.prior_planner_report`: Dijkstra, k-step lookahead for
      k = 1..6, the crop planner and replanning with the measurements), with its name.

    All fly the same evaluation pairs on the truth; one :class:`Evaluator` (its optimum and
    map-blind costs) serves those whose world configs are the same."""
    from dataclasses import replace

    import torch
    from torchrl.modules import QValueActor

    from uav_tl.agent import make_agent
    from uav_tl.agent.network import SignatureError, crop_planner
    from uav_tl.config import compose_experiment
    from uav_tl.env import WorldConfig, move_spec
    from uav_tl.training.config import EvalConfig
    from uav_tl.training.evaluation import Evaluator, prior_planner_report

    cfg = compose_experiment(["+strategy=scratch", f"+experiment={experiment}", *extra])
    torch.manual_seed(0)
    untrained = make_agent(
        cfg.agent, cfg.env, move_spec(), observed_map=cm.observed_map, heights=cm.heights
    ).greedy_actor
    plan_env = replace(cfg.env, crop_coarse_m=0.0, measurements=0)
    try:
        planner = QValueActor(crop_planner(plan_env), in_keys=["observation"], spec=move_spec())
    except SignatureError:
        planner = None
    evaluators: list = []

    def score(env, actor) -> dict:
        ev = next((e for e in evaluators if e.world == env), None)
        if ev is None:
            ev = Evaluator(cm.radio_map, env, cm.launch_area, cm.target_area, EvalConfig(), prior_map=cm.prior)
            evaluators.append(ev)
        m = ev.evaluate(actor)
        return {"success": m["success_rate"], "G": m["gain_share"], "passes": ev.meets_criterion(m)}

    out = {
        "crop_planner": None if planner is None else score(plan_env, planner),
        "untrained_network": score(cfg.env, untrained),
        "best_prior_planner": None,
    }
    if cfg.env.prior != "truth":
        rep = prior_planner_report(cm.radio_map, cm.prior, WorldConfig(), cm.launch_area, cm.target_area, EvalConfig())
        best = rep["policies"][rep["best_prior_planner"]]
        out["best_prior_planner"] = {
            "name": rep["best_prior_planner"],
            "success": best["success_rate"],
            "G": best["gain_share"],
            "passes": best["passes"],
            "planners_passing": rep["prior_planners_passing"],
        }
    return out


def run_results(path: Path) -> dict | None:
    f = path / "results.json"
    return json.loads(f.read_text()) if f.is_file() else None


def summarise(values: list[float]) -> dict:
    d = describe(values) if values else {"n": 0, "mean": math.nan, "ci95": math.nan}
    return {"mean": d["mean"], "ci95": d["ci95"], "n": d["n"]}


def t_adapt_summary(runs: list[dict], budget: int) -> dict:
    """T_adapt over the seeds: converged count, median and mean (a run that never converged counts
    as its budget) with its 95 % interval, and the per-seed values (None: not converged)."""
    per_seed = {r["seed"]: r["t_adapt_episodes"] for r in runs}
    as_budget = [budget if t is None else t for t in per_seed.values()]
    return {
        "converged": sum(t is not None for t in per_seed.values()),
        "runs": len(per_seed),
        "median": statistics.median(as_budget) if as_budget else None,
        **{k: v for k, v in summarise(as_budget).items() if k != "n"},
        "per_seed": per_seed,
        "budget": budget,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", default="generalist-benchmark", help="runs, library and results go here")
    ap.add_argument("--train-cities", nargs="+", default=list(TRAIN_CITIES))
    ap.add_argument("--heldout", nargs="+", default=list(HELDOUT), help="names, .osm files or city YAMLs")
    ap.add_argument("--seeds", default="0,1,2,3,4")
    ap.add_argument("--arms", default=",".join(DEFAULT_ARMS), help=f"a subset of {','.join(ARMS)}")
    ap.add_argument("--generalist-wall-s", type=float, default=0.0, help="wall-clock budget per generalist (0: none)")
    ap.add_argument("--generalist-episodes", type=int, default=B["generalist"])
    ap.add_argument(
        "--experiment",
        default="generalist",
        choices=("generalist", "generalist_oracle"),
        help="the generalist's training: the twin task's mapping learner over the cities (generalist, the "
        "default) or the oracle task's planning Q-network (generalist_oracle: env=crop agent=vin)",
    )
    ap.add_argument(
        "--generalist-agent",
        default=None,
        help="the generalist's agent option (the oracle's: vin | cnn): its training, zero-shot, fine-tuning and "
        "scratch_crop runs; selection and scratch keep theirs (default: the experiment's own)",
    )
    ap.add_argument("--jobs", type=int, default=2, help="training runs at a time")
    ap.add_argument("--quick", action="store_true", help="tiny budgets and two seeds: checks the pipeline only")
    ap.add_argument(
        "--report-only",
        action="store_true",
        help="train nothing: evaluate the generalists there are zero-shot and report every arm's finished runs",
    )
    ap.add_argument("overrides", nargs="*", help="Hydra overrides for every run (after --)")
    args = ap.parse_args()
    seeds = [int(s) for s in args.seeds.split(",")]
    arms = [a for a in args.arms.split(",") if a]
    unknown = sorted(set(arms) - set(ARMS))
    if unknown:
        sys.exit(f"unknown arm(s) {', '.join(unknown)}; choose from {', '.join(ARMS)}")
    budgets = dict(BUDGETS)
    extra = list(args.overrides)
    # the generalist's arms only (before extra: -- agent=... wins); the oracle's generalist is fine-tuned,
    # and scratch_crop trained, with the oracle's observation (the twin task's are the default runs')
    own = [f"agent={args.generalist_agent}"] if args.generalist_agent else []
    oracle = args.experiment == "generalist_oracle"
    if oracle:
        own = ["env=crop", *(own or ["agent=vin"])]
    crop = ["env=crop" if oracle else "env=twin_crop"]  # scratch_crop's world: the generalist's observation
    if args.quick:
        seeds = seeds[:2]
        budgets = {arm: 200 for arm in BUDGETS}
        extra += ["agent.learning_starts=500", "eval.every_episodes=100"]
    out = Path(args.out).resolve()
    lib_path = out / "library"
    started = time.perf_counter()

    # 1. the generalists, one per seed, over the training cities (each a resumable training run)
    episodes = 300 if args.quick else args.generalist_episodes
    # the generalists of this budget and network, and their fine-tuning runs, in folders of their own
    network = generalist_network(args.experiment, own + extra)
    from uav_tl.config import compose_experiment

    prior = compose_experiment(["+strategy=scratch", f"+experiment={args.experiment}", *own, *extra]).env.prior
    net_tag = hashlib.sha1(json.dumps(network, sort_keys=True).encode()).hexdigest()[:8]
    folders = {"generalist": f"generalist-ep{episodes}-{net_tag}", "scratch_crop": f"scratch_crop-{net_tag}"}

    def gen_overrides(seed: int) -> list[str]:
        return (
            [
                "+strategy=scratch",
                f"+experiment={args.experiment}",
                f"cities=[{','.join(args.train_cities)}]",
                f"seed={seed}",
            ]
            + [
                f"library.path={lib_path}",
                f"train.max_episodes={episodes}",
                f"train.max_wall_s={args.generalist_wall_s}",
            ]
            + ["train.progress_every_s=60", *own, *extra]
        )

    have = generalists(open_library(lib_path), args.train_cities, seeds, episodes, network, gen_overrides)
    gen_runs = [
        (
            gen_overrides(seed),
            out / "runs" / "generalist_train" / f"ep{episodes}-{net_tag}-seed{seed}",
            out / "logs" / "generalist_train" / f"ep{episodes}-{net_tag}-seed{seed}.log",
        )
        for seed in seeds
        if seed not in have
    ]
    if clash := finished_elsewise(gen_runs):
        sys.exit(f"[generalist] {clash}")
    if args.report_only:
        gen_runs = []
    with ThreadPoolExecutor(max(1, args.jobs)) as pool:
        list(pool.map(lambda j: train(*j), gen_runs))
    library = open_library(lib_path)
    gens = generalists(library, args.train_cities, seeds, episodes, network, gen_overrides)
    # 2. selection's library: a scratch model of each training city (seed 0) and M_G
    if "selection" in arms and not args.report_only:
        budget = ["train.max_episodes=200"] if args.quick else []
        build(
            [sys.executable, "-m", "uav_tl.build_library", *args.train_cities, "--library", str(lib_path)]
            + ["--seeds", "0", "--", *budget, *extra]
        )
        library = open_library(lib_path)

    # 3. zero-shot, in this process: each seed's generalist frozen in each held-out city
    from uav_tl.cities.catalog import city_arg_config
    from uav_tl.env import WorldConfig
    from uav_tl.radio import city_map_for
    from uav_tl.training.config import EvalConfig
    from uav_tl.training.evaluation import task_report
    from uav_tl.transfer import evaluate_zero_shot

    zero: dict[str, dict[int, dict]] = {}
    blind: dict[str, dict] = {}
    for arg in args.heldout:
        name = city_name(arg)
        cm = city_map_for(city_arg_config(arg), prior=prior)
        report = task_report(cm.radio_map, WorldConfig(), cm.launch_area, cm.target_area, EvalConfig())
        blind[name] = {
            "map_gap": report["map_gap"],
            "best_blind_G": report["best_blind_gain_share"],
            "blind_policies_passing": report["blind_policies_passing"],
            "optimum_passes": report["policies"]["optimum"]["passes"],
            **references(cm, own + extra, args.experiment),
        }
        zero[name] = {}
        for seed, entry in sorted(gens.items()):
            m = evaluate_zero_shot(entry, library.load_weights(entry.id), cm)
            zero[name][seed] = m
            print(
                f"[generalist] zero-shot {name} seed {seed}: success {m['success_rate']:.2f}, "
                f"G {m['gain_share']:+.2f}, {'MEETS' if m['passes'] else 'misses'} the criterion",
                flush=True,
            )

    # 4. the training arms, --jobs at a time
    jobs = []
    for arm in [a for a in arms if a != "zero_shot"]:
        for arg in args.heldout:
            for seed in seeds:
                if arm == "generalist" and seed not in gens:
                    continue
                run_dir = out / "runs" / folders.get(arm, arm) / f"{city_name(arg)}-seed{seed}"
                strategy = STRATEGY.get(arm, [f"+strategy={arm}"])
                ov = [*strategy, *city_overrides(arg), f"seed={seed}", f"library.path={lib_path}"]
                ov += ["library.register=none", f"train.max_episodes={budgets[arm]}", "train.progress=false"]
                if arm == "generalist":
                    ov.append(f"source_id={gens[seed].id}")
                if arm == "scratch_crop":
                    ov += crop
                if arm in ("generalist", "scratch_crop"):
                    ov += own
                jobs.append((ov + extra, run_dir, out / "logs" / arm / f"{city_name(arg)}-seed{seed}.log"))
    if clash := finished_elsewise(jobs):
        sys.exit(f"[generalist] {clash}")
    if args.report_only:  # what has finished, each arm's seeds counted in its "n"
        jobs = []
    with ThreadPoolExecutor(max(1, args.jobs)) as pool:
        codes = list(pool.map(lambda j: train(*j), jobs))
    failed = [str(j[1]) for j, rc in zip(jobs, codes) if rc]

    # 5. the summary
    cities = {}
    for arg in args.heldout:
        name = city_name(arg)
        z = zero[name]
        row = {
            "task": blind[name],
            "generalist_zero_shot": {
                "success": summarise([m["success_rate"] for m in z.values()]),
                "G": summarise([m["gain_share"] for m in z.values()]),
                "meets_criterion_seeds": sum(m["passes"] for m in z.values()),
                "seeds": len(z),
                "per_seed": {s: {k: m[k] for k in ("success_rate", "gain_share", "passes")} for s, m in z.items()},
            },
        }
        for arm in [a for a in arms if a != "zero_shot"]:
            folder = out / "runs" / folders.get(arm, arm)
            runs = [r for s in seeds if (r := run_results(folder / f"{name}-seed{s}")) is not None]
            dips = [r.get("finetune_dip") or {} for r in runs]
            finals = [r["final"] for r in runs if r.get("final")]
            row[arm] = {
                "t_adapt": t_adapt_summary(runs, budgets[arm]),
                "final_success": summarise([f["success_rate"] for f in finals]),
                "final_G": summarise([f["gain_share"] for f in finals]),
                "zero_shot_G": summarise(
                    [d["zero_shot_gain_share"] for d in dips if d.get("zero_shot_gain_share") is not None]
                ),
                "wall_s": summarise([r["counters"]["wall_s"] for r in runs]),
                "sources": sorted({(r.get("source") or {}).get("city") or "scratch" for r in runs}),
            }
        cities[name] = row

    def cost(entries) -> dict:
        """What training these library models took (from their runs' results)."""
        runs = []
        for e in entries:
            r = run_results(Path(e.extra.get("run_dir", "")))
            if r is not None:
                runs.append(r)
        return {
            "models": len(runs),
            "wall_s_total": sum(r["counters"]["wall_s"] for r in runs),
            "episodes_total": sum(r["counters"]["episodes"] for r in runs),
        }

    gen_cost = cost(gens.values())
    mean_g = [cities[n]["generalist_zero_shot"]["G"]["mean"] for n in cities]
    # the twin task: how far the generalist's zero-shot G is above the best planner on the prior
    for row in cities.values():
        best = row["task"]["best_prior_planner"]
        g = row["generalist_zero_shot"]["G"]["mean"]
        row["G_minus_prior_planner"] = None if best is None or not gens else g - best["G"]
    over_prior = [r["G_minus_prior_planner"] for r in cities.values() if r["G_minus_prior_planner"] is not None]
    passing = [n for n in cities if 2 * cities[n]["generalist_zero_shot"]["meets_criterion_seeds"] >= max(1, len(gens))]
    summary = {
        "heldout_zero_shot_converged": len(passing) if gens else 0,
        "heldout_cities": len(cities),
        "heldout_city_names": list(cities),
        "median_heldout_G": statistics.median(mean_g) if gens and mean_g else None,
        "median_heldout_G_minus_prior_planner": statistics.median(over_prior) if over_prior else None,
        "experiment": args.experiment,
        "generalist_seeds": sorted(gens),
        "generalist_episodes": episodes,
        "generalist_ids": {s: e.id for s, e in gens.items()},
        "generalist_network": describe_signature(network),
        "train_cities": [city_name(c) for c in args.train_cities],
        "generalist_training": {
            **gen_cost,
            "converged_in_every_city": sum(e.converged for e in gens.values()),
            "train_city_final": {s: e.extra.get("train_city_final") for s, e in gens.items()},
        },
        "library_training": cost(library.list(kind="city") + library.list(kind="fallback"))
        if "selection" in arms
        else None,  # city models + M_G
        "cities": cities,
        "failed_runs": failed,
        "quick": args.quick,
        "report_only": args.report_only,
        "wall_s": round(time.perf_counter() - started, 1),
    }
    summary = plain(summary)
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    print(json.dumps(summary))


def plain(value):
    """JSON without NaN (a statistic of fewer than two seeds has no interval: null)."""
    if isinstance(value, dict):
        return {str(k): plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [plain(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


if __name__ == "__main__":
    main()
