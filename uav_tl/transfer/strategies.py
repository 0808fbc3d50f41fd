"""The four strategies of the paper (docs/method.md §4.5: scratch, naive transfer, selection, M_G), plain
transfer from a given model, and a training run that starts from what its strategy picks and records the
outcome in the model library.

    start = resolve_start(cfg, features, library)       # which model, and why
    results = run_experiment(cfg, run_dir)              # train, register, record history
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Optional

import numpy as np

from uav_tl.cities import CityFeatures
from uav_tl.library import (
    BUILD_HINT,
    HistoryRecord,
    LibraryError,
    LibraryMissing,
    ModelEntry,
    ModelStore,
    check_weights,
    open_library,
)
from uav_tl.radio import city_map_for
from uav_tl.training import Callback, Experiment, ExperimentConfig
from uav_tl.training.experiment import STRATEGIES
from uav_tl.transfer.similarity import Normalisers, SimilarityWeights, select


@dataclass
class StartingPoint:
    strategy: str
    entry: Optional[ModelEntry] = None  # None: random weights
    weights: Optional[dict] = None
    decision: dict = field(default_factory=dict)  # similarity scores, tau, fallback, ...

    def source_info(self) -> Optional[dict]:
        if self.entry is None:
            return None
        e = self.entry
        return {
            "id": e.id,
            "city": e.city,
            "kind": e.kind,
            "version": e.version,
            "strategy": self.strategy,
            "label": f"library model {e.city} v{e.version} ({e.kind}, {e.id[:8]})",
            **self.decision,
        }


def similarity_weights(cfg: ExperimentConfig, library: ModelStore) -> SimilarityWeights:
    s = cfg.strategy
    if s.learned_weights:
        from uav_tl.transfer.learned import learned_weights

        return learned_weights(library)
    return SimilarityWeights(
        height=s.w_height,
        coverage=s.w_coverage,
        uav_altitude=s.w_uav_altitude,
        map_size=s.w_map_size,
        stations=s.w_stations,
    )


def _candidates(library: ModelStore, target_city: str, selectable: str) -> list[ModelEntry]:
    """Library models of other cities, one per city (a city's own model is not a transfer);
    with ``selectable="converged"`` only models that met the criterion in their own city."""
    if selectable not in ("converged", "all"):
        raise ValueError(f"strategy.selectable must be 'converged' or 'all', got {selectable!r}")
    return [e for e in library.similarity_entries() if e.city != target_city and (selectable == "all" or e.converged)]


def resolve_start(
    cfg: ExperimentConfig, features: Optional[CityFeatures], library: Optional[ModelStore]
) -> StartingPoint:
    name, target = cfg.strategy.name, cfg.city.name
    if name not in STRATEGIES:
        raise ValueError(f"unknown strategy {name!r}; choose one of {', '.join(STRATEGIES)}")
    if name == "scratch" and cfg.source is None and cfg.source_id is None:
        return StartingPoint(name)
    if name == "transfer" and cfg.source is None and cfg.source_id is None:
        raise ValueError("strategy 'transfer' needs the model to start from: source=<city> or source_id=<library id>")
    if library is None or len(library) == 0:
        raise LibraryMissing(
            f"strategy {name!r} needs a model library, and it is empty; build one with "
            f"`{BUILD_HINT}` (or pass library.path=...)"
        )
    decision: dict = {}
    if cfg.source_id is not None:
        entry = library.get(cfg.source_id)  # LibraryError names an unknown id
        decision = {"forced_source_id": cfg.source_id}
    elif cfg.source is not None:
        entry = library.best_for_city(cfg.source)
        if entry is None:
            known = sorted({e.city for e in library.similarity_entries()})
            raise LibraryMissing(
                f"source={cfg.source!r}: no library model for that city; the library holds {', '.join(known) or 'none'}"
            )
        decision = {"forced_source": cfg.source}
    elif name == "mg":
        entry = library.fallback()
        if entry is None:
            raise LibraryMissing(f"strategy 'mg' needs the fallback model M_G; train it with `{BUILD_HINT}`")
    elif name == "naive":
        pool = _candidates(library, target, cfg.strategy.selectable)
        if not pool:
            raise LibraryMissing(
                f"strategy 'naive' needs a ({cfg.strategy.selectable}) library model of another city; "
                f"build them with `{BUILD_HINT}`"
            )
        if cfg.strategy.naive_pick == "latest":
            entry = max(pool, key=lambda e: e.created_at)
        elif cfg.strategy.naive_pick == "random":
            entry = pool[int(np.random.default_rng(cfg.strategy.naive_seed + cfg.seed).integers(len(pool)))]
        else:
            raise ValueError(f"strategy.naive_pick must be 'latest' or 'random', got {cfg.strategy.naive_pick!r}")
        decision = {"naive_pick": cfg.strategy.naive_pick}
    else:  # selection
        if features is None:
            raise ValueError(f"city {target!r} has no geometry, so it has no features to select a model by")
        pool = _candidates(library, target, cfg.strategy.selectable)
        weights = similarity_weights(cfg, library)
        # normalisers over every city of the library (and the new one), whichever models are selectable
        cities = [CityFeatures.from_dict(e.features) for e in _candidates(library, target, "all")]
        norms = Normalisers.from_features([*cities, features])
        d = select(
            features,
            [CityFeatures.from_dict(e.features) for e in pool],
            tau=cfg.strategy.tau,
            weights=weights,
            norms=norms,
        )
        decision = {
            "similarity": None if d.fallback else float(d.score),
            "best_score": float(d.score),
            "tau": d.tau,
            "fallback": bool(d.fallback),
            "weights": asdict(weights),
            "scores": {e.city: float(v) for e, v in zip(pool, d.scores)},
        }
        if d.fallback:
            entry = library.fallback()
            if entry is None:
                raise LibraryMissing(
                    f"selection fell back to M_G (best similarity {d.score:.3f} < tau "
                    f"{d.tau:g}), and the library has no M_G; train it with `{BUILD_HINT}`"
                )
        else:
            entry = pool[d.index]
    return StartingPoint(name, entry, library.load_weights(entry.id), decision)


class LibraryRecorder(Callback):
    """At the end of a run: register the trained model (unless ``library.register=none``) and
    append the run to the transfer history."""

    def __init__(self, library: ModelStore, start: StartingPoint, features: Optional[CityFeatures]):
        self.library, self.start, self.features = library, start, features

    def on_end(self, exp: Experiment, results: dict) -> None:
        cfg = exp.cfg
        final = results.get("final") or {}
        dip = results.get("finetune_dip") or {}
        parent = self.start.entry
        entry = None
        weights = exp.agent.network_weights() if cfg.library.register != "none" else {}
        if weights:
            try:
                check_weights(exp.agent.net.signature(), weights)  # also when there is no city to store it under
                entry = (
                    None
                    if self.features is None
                    else self.library.add(
                        ModelEntry(
                            id="",
                            city=cfg.city.name,
                            kind="fallback" if cfg.library.register == "fallback" else "city",
                            version=0,
                            features=self.features.as_dict(),
                            config=asdict(cfg),
                            seed=cfg.seed,
                            strategy=self.start.strategy,
                            parent_id=parent.id if parent else None,
                            t_adapt_episodes=results["t_adapt_episodes"],
                            final_success=final.get("success_rate"),
                            final_regret=final.get("regret_ratio"),
                            curve=results["curve"],
                            network=exp.agent.net.signature(),
                            created_at=0.0,
                            weights_sha256="",
                            extra={"run_dir": str(exp.run_dir)},
                        ),
                        weights,
                    )
                )
            except LibraryError as err:  # a diverged run (NaN weights) or bad claims never become a source
                results["library_entry"] = {"refused": str(err)}
                print(f"[uav-tl] WARNING: the trained model was NOT registered in the library: {err}", flush=True)
            else:
                if entry is not None:
                    results["library_entry"] = {
                        "id": entry.id,
                        "city": entry.city,
                        "kind": entry.kind,
                        "version": entry.version,
                    }
        if not cfg.library.history:
            return
        self.library.add_history(
            HistoryRecord(
                source_id=parent.id if parent else None,
                source_city=parent.city if parent else None,
                target_city=cfg.city.name,
                strategy=self.start.strategy,
                seed=cfg.seed,
                t_adapt_episodes=results["t_adapt_episodes"],
                zero_shot_success=dip.get("zero_shot_success"),
                final_success=final.get("success_rate"),
                final_regret=final.get("regret_ratio"),
                similarity=self.start.decision.get("similarity"),
                scratch_baseline_episodes=None,
                run_dir=str(exp.run_dir),
                created_at=time.time(),
                extra={
                    "source_kind": parent.kind if parent else None,
                    "finetune_dip": dip or None,
                    "model_id": entry.id if entry else None,
                    "budget_episodes": cfg.train.max_episodes,
                    "source_features": parent.features if parent else None,
                    "target_features": self.features.as_dict() if self.features else None,
                },
            )
        )


def run_experiment(
    cfg: ExperimentConfig, run_dir: str | Path, callbacks=(), start: Optional[StartingPoint] = None
) -> dict:
    """One training run of any strategy, recorded in the library. ``start``: a starting point
    decided elsewhere (e.g. by the Near-RT RIC), instead of :func:`resolve_start`."""
    city_map = city_map_for(cfg.city, cfg.radio)  # built once, for the features and the run
    features = city_map.city.features() if city_map.city is not None else None
    needs_library = (
        cfg.strategy.name != "scratch"
        or cfg.source is not None
        or cfg.source_id is not None
        or cfg.library.register != "none"
        or cfg.library.history
    )
    library = open_library(cfg.library.path) if needs_library else None
    start = start or resolve_start(cfg, features, library)
    recorder = [LibraryRecorder(library, start, features)] if library is not None else []
    exp = Experiment(
        cfg,
        run_dir,
        callbacks=[*callbacks, *recorder],
        init_weights=start.weights,
        source=start.source_info(),
        city_map=city_map,
    )
    return exp.run()
