"""Gather a protocol's runs into one summary dict (``summary.json``): per experiment the cities'
features, the similarity matrix, the runs of every stage with the decisions taken, the CL
versions of M_G, and the protocol's cost."""

from __future__ import annotations

import json
import math
import platform
import sys
from dataclasses import asdict
from importlib import metadata
from pathlib import Path
from typing import Optional

from uav_tl.cities import CityFeatures
from uav_tl.cities.catalog import CityConfig, build_city
from uav_tl.reproduce.protocol import ExperimentRun, Protocol, RunSpec
from uav_tl.transfer.similarity import Normalisers, SimilarityWeights, similarity

PAPER_S_PER_EPISODE = 14.0  # the paper's own estimate, on a laptop GPU


def run_record(spec: RunSpec, run_dir: Path) -> Optional[dict]:
    """One finished run, or None when it has no results (yet)."""
    path = run_dir / "results.json"
    if not path.exists():
        return None
    r = json.loads(path.read_text())
    timing = json.loads((run_dir / "timing.json").read_text()) if (run_dir / "timing.json").exists() else {}
    dip = r.get("finetune_dip") or {}
    return {
        "key": spec.key,
        "run_id": spec.run_id,
        "city": spec.city,
        "label": spec.label,
        "strategy": spec.strategy,
        "source": spec.source,
        "source_id": spec.source_id,
        "seed": spec.seed,
        "t_adapt": r["t_adapt_episodes"],
        "converged": bool(r["converged"]),
        "budget": spec.budget,
        "episodes": r["counters"]["episodes"],
        "frames": r["counters"]["frames"],
        "wall_s": timing.get("wall_s", r["counters"]["wall_s"]),
        "cpu_s": timing.get("cpu_s"),
        "curve": r["curve"],
        "final": r.get("final") or {},
        "zero_shot_success": dip.get("zero_shot_success"),
        "zero_shot_gain_share": dip.get("zero_shot_gain_share"),
        "dip": dip.get("dip"),
        "radio_map": r.get("radio_map"),
        "run_dir": str(run_dir),
        **({"cities": list(spec.cities), "library_entry": r.get("library_entry")} if spec.cities else {}),
    }


def _clean(x):
    """NaN/inf -> None, so that summary.json is strict JSON."""
    if isinstance(x, float) and not math.isfinite(x):
        return None
    if isinstance(x, dict):
        return {k: _clean(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_clean(v) for v in x]
    return x


def _features(cities: list[str]) -> dict[str, dict]:
    return {c: build_city(CityConfig(name=c, source="builtin")).features().as_dict() for c in cities}


def similarity_matrix(rows: list[str], cols: list[str], features: dict[str, dict], weights: dict) -> list[list[float]]:
    """S(row, col) with the paper's factors, normalised over all the listed cities."""
    every = [CityFeatures.from_dict(features[c]) for c in dict.fromkeys([*cols, *rows])]
    norms = Normalisers.from_features(every)
    w = SimilarityWeights(**weights)
    lib = [CityFeatures.from_dict(features[c]) for c in cols]
    return [[float(v) for v in similarity(CityFeatures.from_dict(features[r]), lib, w, norms)] for r in rows]


def collect_experiment(er: ExperimentRun) -> dict:
    exp = er.exp
    planned = er.planned()
    runs = {
        stage: [rec for s in specs if (rec := run_record(s, er.runs_dir / s.run_id)) is not None]
        for stage, specs in planned.items()
    }
    features = _features([*exp.library, exp.mg_city, *exp.new_cities])
    stages, selected, weights, tau = {}, {}, None, None
    for city in exp.new_cities:
        if city not in planned:
            continue
        plan = er.plan_stage(city)
        stages[city] = {
            "library": [s["city"] for s in plan.sources],
            "sources": plan.sources,
            "decision": plan.decision,
            "naive": plan.naive,
            "runs": runs[city],
            "planned_runs": len(planned[city]),
        }
        if exp.generalist:
            stages[city]["generalist"] = {
                "train_cities": list(exp.library),
                "held_out": city not in exp.library,
                "planned_runs": sum(s.label == "generalist" for s in planned[city]),
            }
        selected[city] = plan.decision["chosen"]
        weights, tau = plan.decision.get("weights"), plan.decision.get("tau")
    weights = weights or asdict(SimilarityWeights())
    cols = [*exp.library, *exp.new_cities]
    out = {
        "title": exp.title,
        "library_cities": list(exp.library),
        "mg_city": exp.mg_city,
        "new_cities": list(exp.new_cities),
        "seeds": list(exp.seeds),
        "features": features,
        "similarity": {
            "rows": list(exp.new_cities),
            "cols": cols,
            "tau": tau if tau is not None else 0.6,
            "weights": weights,
            "selected": selected,
            "matrix": similarity_matrix(list(exp.new_cities), cols, features, weights),
            "normalised_over": "every city of the experiment (library and new)",
        },
        "library_runs": runs["library"],
        "library_planned": len(planned["library"]),
        "stages": stages,
        "cl": None,
        # the generalist's training runs (one per library seed) when the experiment has one
        "generalist": {
            "train_cities": list(exp.library),
            "runs": runs["generalist"],
            "planned_runs": len(planned["generalist"]),
            "ids": {str(k): v for k, v in er.generalist_ids().items()},
            "network": er.generalist_network(),
        }
        if exp.generalist
        else None,
    }
    if "continual" in planned or (exp.continual and er.library_path.exists() and len(er.cl_versions()) > 1):
        versions = er.cl_versions()
        labels = ["M_G", *(f"M_G^{k}" for k in range(1, len(versions)))]
        target = exp.new_cities[-1]
        mg_runs = [r for r in stages.get(target, {}).get("runs", []) if r["label"] == "M_G"]

        def named(log: list[dict], folded: list[str]) -> list[dict]:  # the CL log's client names -> cities
            names = {"mg_city": exp.mg_city, "new_city": folded[-1] if folded else "new_city"}
            return [{names.get(k, k): v for k, v in point.items()} for point in log]

        out["cl"] = {
            "target": target,
            "weighting": er.p.preset.cl.weighting,
            "rounds": er.p.preset.cl.rounds,
            "versions": [
                {
                    "label": lab,
                    "version": v.version,
                    "id": v.id,
                    "folded": v.extra.get("folded", []),
                    "similarity": v.extra.get("similarity"),
                    "w0": v.extra.get("w0"),
                    "log": named(v.extra.get("log", []), v.extra.get("folded", [])),
                }
                for lab, v in zip(labels, versions)
            ],
            "runs": mg_runs + runs.get("continual", []),
            "planned_runs": len(planned.get("continual", [])) + len(mg_runs),
        }
    return out


def versions() -> dict:
    out = {"python": platform.python_version(), "platform": platform.platform()}
    for pkg in (
        "uav-tl",
        "torch",
        "torchrl",
        "tensordict",
        "hydra-core",
        "numpy",
        "sionna-rt",
        "mitsuba",
        "drjit",
        "wandb",
        "gymnasium",
    ):
        try:
            out[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            out[pkg] = "not installed"
    return out


def cost(protocol: Protocol, experiments: dict[str, dict]) -> dict:
    stages = []
    for name, e in experiments.items():
        groups = {"library": e["library_runs"]}
        if e.get("generalist"):
            groups["generalist"] = e["generalist"]["runs"]  # its training, over the library cities
        groups.update({c: s["runs"] for c, s in e["stages"].items()})
        if e.get("cl"):
            groups["continual"] = [r for r in e["cl"]["runs"] if r["label"] != "M_G"]
        for stage, runs in groups.items():
            cpu = sum((r["cpu_s"] if r["cpu_s"] is not None else r["wall_s"]) for r in runs)
            stages.append(
                {
                    "experiment": name,
                    "stage": stage,
                    "runs": len(runs),
                    "cpu_hours": cpu / 3600,
                    "run_wall_s": sum(r["wall_s"] for r in runs),
                    "episodes": sum(r["episodes"] for r in runs),
                }
            )
    times = protocol.load_stage_times()
    cl_wall = sum(t["wall_s"] for t in times if t["stage"].startswith("continual-"))
    cl_updates = [v for e in experiments.values() if e.get("cl") for v in e["cl"]["versions"][1:]]
    cl_episodes = 2 * protocol.preset.cl.local_episodes * protocol.preset.cl.rounds * len(cl_updates)  # 2 clients
    total_episodes = sum(s["episodes"] for s in stages) + cl_episodes
    total_cpu = sum(s["cpu_hours"] for s in stages) + cl_wall / 3600
    return {
        "stages": stages,
        "total_cpu_hours": total_cpu,
        "total_episodes": total_episodes,
        "cl_update_wall_s": cl_wall,
        "cl_updates": len(cl_updates),
        "cl_episodes": cl_episodes,
        "protocol_wall_s": sum(t["wall_s"] for t in times),
        "paper_s_per_episode": PAPER_S_PER_EPISODE,
        "paper_estimate_hours": total_episodes * PAPER_S_PER_EPISODE / 3600,
    }


def collect(protocol: Protocol) -> dict:
    experiments = {
        name: collect_experiment(ExperimentRun(protocol, name, exp)) for name, exp in protocol.experiments().items()
    }
    manifest = (
        json.loads((protocol.out / "manifest.json").read_text()) if (protocol.out / "manifest.json").exists() else {}
    )
    preset = asdict(protocol.preset)
    return _clean(
        {
            "preset": preset,
            "out": str(protocol.out),
            "command": "python -m uav_tl.reproduce " + " ".join(sys.argv[1:])
            if sys.argv[1:]
            else f"python -m uav_tl.reproduce preset={protocol.preset.name}",
            "code": {
                "code_version": protocol.code,
                "commit": manifest.get("commit"),
                "versions": versions(),
                "wandb_group": protocol.group if protocol.cfg.tracker == "wandb" else None,
                "logger": protocol.cfg.tracker,
            },
            "experiments": experiments,
            "cost": cost(protocol, experiments),
            "failed_runs": list(protocol.failed),
        }
    )
