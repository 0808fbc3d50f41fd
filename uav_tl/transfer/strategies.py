"""The four strategies of the paper (docs/method.md §4.5: scratch, naive transfer, selection, M_G), plain
transfer from a given model, and a training run that starts from what its strategy picks and records the
outcome in the model library.

    start = resolve_start(cfg, features, library)       # which model, and why
    results = run_experiment(cfg, run_dir)              # fine-tune, register, record history

Each strategy is a :data:`Pick` function registered in :data:`uav_tl.transfer.config.STRATEGIES`;
candidates are the library's models of the network the run builds (an MLP's weights never start a
CNN run).
"""

from __future__ import annotations

import hashlib
import json
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Callable, Optional

import numpy as np

from uav_tl.agent import describe_signature, network_signature_for
from uav_tl.cities import CityFeatures
from uav_tl.cities.features import FEATURE_NAMES
from uav_tl.library import (
    BUILD_HINT,
    GENERALIST_CITY,
    HistoryRecord,
    LibraryError,
    LibraryMissing,
    ModelEntry,
    ModelStore,
    check_weights,
    of_network,
    open_library,
    same_network,
)
from uav_tl.radio import city_map_for, city_maps_for
from uav_tl.training import Callback, Experiment
from uav_tl.transfer.config import STRATEGIES, ExperimentConfig, needs_library
from uav_tl.transfer.finetune import FineTune
from uav_tl.transfer.learned import learned_weights
from uav_tl.transfer.similarity import FACTORS, SimilarityWeights, choose


@dataclass
class StartingPoint:
    strategy: str
    entry: Optional[ModelEntry] = None  # None: random weights
    weights: Optional[dict] = None
    decision: dict = field(default_factory=dict)  # similarity scores, tau, fallback, ...
    library: Optional[dict] = None  # the library's state it was picked from (library_state)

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


def library_state(library: Optional[ModelStore], network: dict) -> Optional[dict]:
    """What a run could start from, for its results: the library's folder, the ids of its entries of the
    run's network (every kind: city models, M_G, generalists), oldest first, and a digest of those ids
    with their weights' sha256, so two runs that picked from the same library state say so."""
    if library is None:
        return None
    entries = sorted(of_network(library.list(), network), key=lambda e: (e.created_at, e.id))
    pairs = [[e.id, e.weights_sha256] for e in entries]
    root = getattr(library, "root", None)
    return {
        "path": None if root is None else str(Path(root).resolve()),
        "entries": [e.id for e in entries],
        "digest": hashlib.sha256(json.dumps(pairs).encode()).hexdigest(),
    }


def similarity_weights(cfg: ExperimentConfig, library: ModelStore) -> SimilarityWeights:
    s = cfg.strategy
    if s.learned_weights:
        return learned_weights(library)
    return SimilarityWeights(
        height=s.w_height,
        coverage=s.w_coverage,
        uav_altitude=s.w_uav_altitude,
        map_size=s.w_map_size,
        stations=s.w_stations,
    )


@dataclass
class StartRequest:
    """What a strategy picks its starting model from."""

    cfg: ExperimentConfig
    features: Optional[CityFeatures]  # the new city's (None: a map without geometry)
    library: Optional[ModelStore]
    network: dict  # the signature of the network this run builds: only its models are candidates

    def need_library(self) -> ModelStore:
        if self.library is None or len(self.library) == 0:
            raise LibraryMissing(
                f"strategy {self.cfg.strategy.name!r} needs a model library, and it is empty; build one with "
                f"`{BUILD_HINT}` (or pass library.path=...)"
            )
        return self.library

    def candidates(self, selectable: Optional[str] = None) -> list[ModelEntry]:
        """Library models of other cities for this run's network, one per city (a city's own
        model is not a transfer); with ``selectable="converged"`` only models that met the criterion
        in their own city."""
        selectable = selectable or self.cfg.strategy.selectable
        return [
            e
            for e in self.need_library().similarity_entries(self.network)
            if e.city != self.cfg.city.name and (selectable == "all" or e.converged)
        ]

    def fallback(self, why: str) -> ModelEntry:
        entry = self.need_library().fallback(self.network)
        if entry is None:
            raise LibraryMissing(f"{why}, and the library has no M_G {self.other_networks('fallback')}".rstrip())
        return entry

    def other_networks(self, kind: str = "city") -> str:
        """Why nothing fits, when models of other networks exist: a hint for messages."""
        entries = self.library.list(kind=kind) if self.library is not None else []
        mine = {e.id for e in of_network(entries, self.network)}
        others = [describe_signature(e.network) for e in entries if e.id not in mine]
        if not others:
            if kind == "fallback":
                return f"(train it with `{BUILD_HINT}`)"
            return f"(train one with `{BUILD_HINT} --generalist`)" if kind == "generalist" else ""
        return (
            f"for this run's network {describe_signature(self.network)} (it holds models of "
            f"{', '.join(sorted(set(others)))}: a library never hands weights to another architecture)"
        )


# A strategy: picks the model a run starts from, and says why (None: random weights).
Pick = Callable[[StartRequest], tuple[Optional[ModelEntry], dict]]


def from_scratch(req: StartRequest) -> tuple[None, dict]:
    return None, {}


def given_source(req: StartRequest):
    raise ValueError("strategy 'transfer' needs the model to start from: source=<city> or source_id=<library id>")


def fallback_model(req: StartRequest) -> tuple[ModelEntry, dict]:
    return req.fallback("strategy 'mg' needs the fallback model M_G"), {}


def naive_transfer(req: StartRequest) -> tuple[ModelEntry, dict]:
    s = req.cfg.strategy
    pool = req.candidates()
    if not pool:
        raise LibraryMissing(
            f"strategy 'naive' needs a ({s.selectable}) library model of another city {req.other_networks()}; "
            f"build them with `{BUILD_HINT}`"
        )
    draw = {"naive_pick": s.naive_pick, "pool": [e.id for e in pool]}  # the draw, to replay it
    if s.naive_pick == "latest":
        entry = max(pool, key=lambda e: e.created_at)
    else:  # random: the seeded draw over the pool in the library's order
        seed = s.naive_seed + req.cfg.seed
        index = int(np.random.default_rng(seed).integers(len(pool)))
        entry = pool[index]
        draw.update(rng_seed=seed, index=index)
    return entry, {**draw, "drawn": entry.id}


def generalist_model(req: StartRequest) -> tuple[ModelEntry, dict]:
    """The library's newest generalist (a map-aware model trained over several cities) of this run's
    network that never trained in the run's city; with ``strategy.generalist_pick=any``, the newest
    one even if it did (``decision["held_out"]`` says which)."""
    cfg, library = req.cfg, req.need_library()
    city = cfg.city.name
    entry = library.generalist(req.network, held_out=city)
    newest = library.generalist(req.network) if entry is None else None  # only when none is held out
    if entry is None and cfg.strategy.generalist_pick == "any":
        entry = newest
    if entry is None:
        why = (
            f"the library's generalists of this network all trained in {city} (pass "
            "strategy.generalist_pick=any to start from one anyway: not a test of generalisation)"
            if newest is not None
            else f"the library has no generalist {req.other_networks('generalist')}".rstrip()
        )
        raise LibraryMissing(
            f"strategy 'generalist' needs a generalist model that never saw {city}: {why}; train one with "
            f"`{BUILD_HINT} --generalist` (or python -m uav_tl.train +strategy=scratch +experiment=generalist)"
        )
    decision = generalist_decision(entry, city)
    if not decision["held_out"]:
        print(
            f"[uav-tl] WARNING: the generalist {entry.id[:8]} trained in {city}: this run is not held out", flush=True
        )
    return entry, decision


def generalist_decision(entry: ModelEntry, city: str) -> dict:
    """A generalist's cities and whether ``city`` is held out from them (empty for other kinds)."""
    if entry.kind != "generalist":
        return {}
    train_cities = list(entry.extra.get("train_cities", []))
    return {"train_cities": train_cities, "held_out": city not in train_cities}


def model_selection(req: StartRequest) -> tuple[ModelEntry, dict]:
    """The most similar library city's model if its similarity reaches tau, else M_G (:func:`choose`)."""
    cfg, features = req.cfg, req.features
    if features is None:
        raise ValueError(f"city {cfg.city.name!r} has no geometry, so it has no features to select a model by")
    library = req.need_library()
    entries = library.similarity_entries(req.network)
    weights = similarity_weights(cfg, library)
    own = next((i for i, e in enumerate(entries) if e.city == cfg.city.name), None)
    choice = choose(
        features,
        [CityFeatures.from_dict(e.features) for e in entries],
        np.array([e.converged for e in entries], dtype=bool),
        tau=cfg.strategy.tau,
        weights=weights,
        selectable=cfg.strategy.selectable,
        exclude_row=own,
    )
    d = choice.decision
    candidates = {int(r): i for i, r in enumerate(choice.rows)}
    table = []
    for row, e in enumerate(entries):  # every library model, candidate or not, and why not
        i = candidates.get(row)
        table.append(
            {
                "city": e.city,
                "id": e.id,
                "converged": bool(e.converged),
                "score": None if i is None else float(d.scores[i]),
                "factors": None if i is None else dict(zip(FACTORS, map(float, d.factors[i]))),
                "excluded": None if i is not None else ("the run's own city" if row == own else "not converged"),
                "chosen": row == choice.chosen_row,
            }
        )
    decision = {
        "similarity": None if d.fallback else float(d.score),
        "best_score": float(d.score),
        "tau": d.tau,
        "fallback": bool(d.fallback),
        "weights": asdict(weights),
        "scores": {entries[r].city: float(v) for r, v in zip(choice.rows, d.scores)},
        "table": table,
    }
    print("\n".join(format_score_table(cfg.city.name, decision)), flush=True)
    if d.fallback:
        return req.fallback(f"selection fell back to M_G (best similarity {d.score:.3f} < tau {d.tau:g})"), decision
    return entries[choice.chosen_row], decision


def format_score_table(city: str, decision: dict) -> list[str]:
    """Model selection's score table: each library model, its factor scores, weighted score, and
    the outcome (chosen, below tau, excluded and why)."""
    w = decision["weights"]
    head = f"{'library model':<22}" + "".join(f"{f:>13}" for f in FACTORS) + f"{'score':>8}  outcome"
    lines = [
        f"[uav-tl] model selection for {city}: weights "
        + ", ".join(f"{f} {w[f]:g}" for f in FACTORS)
        + f"; tau {decision['tau']:g}",
        head,
    ]
    for r in sorted(decision["table"], key=lambda r: -1.0 if r["score"] is None else r["score"], reverse=True):
        label = f"{r['city']} ({r['id'][:8]})"
        if r["score"] is None:
            lines.append(
                f"{label:<22}" + "".join(f"{'-':>13}" for _ in FACTORS) + f"{'-':>8}  excluded: {r['excluded']}"
            )
            continue
        outcome = "CHOSEN" if r["chosen"] else ("below tau" if r["score"] < decision["tau"] else "")
        lines.append(
            f"{label:<22}" + "".join(f"{r['factors'][f]:>13.3f}" for f in FACTORS) + f"{r['score']:>8.3f}  {outcome}"
        )
    if decision["fallback"]:
        lines.append(f"no model reaches tau {decision['tau']:g}: the run starts from M_G")
    return lines


def resolve_start(
    cfg: ExperimentConfig,
    features: Optional[CityFeatures],
    library: Optional[ModelStore],
    network: Optional[dict] = None,
) -> StartingPoint:
    """The model a run starts from: a forced ``source_id`` or ``source`` if given, else what its
    strategy (:data:`STRATEGIES`) picks, among the library's models of the run's network."""
    name = cfg.strategy.name
    pick: Pick = STRATEGIES.get(name)
    req = StartRequest(cfg, features, library, network or network_signature_for(cfg.agent, cfg.env))
    state = library_state(library, req.network)
    if cfg.source_id is not None:
        entry = req.need_library().get(cfg.source_id)  # LibraryError names an unknown id
        if not same_network(entry, req.network):
            raise LibraryMissing(
                f"source_id={cfg.source_id}: that model is a {describe_signature(entry.network)} network, this run "
                f"builds {describe_signature(req.network)}"
            )
        decision = {"forced_source_id": cfg.source_id, **generalist_decision(entry, cfg.city.name)}
    elif cfg.source is not None:
        entry = req.need_library().best_for_city(cfg.source, req.network)
        if entry is None:
            known = sorted({e.city for e in req.library.similarity_entries(req.network)})
            raise LibraryMissing(
                f"source={cfg.source!r}: no library model for that city {req.other_networks()}".rstrip()
                + f"; the library holds {', '.join(known) or 'none'}"
            )
        decision = {"forced_source": cfg.source}
    else:
        entry, decision = pick(req)
    if entry is None:
        return StartingPoint(name, library=state)
    return StartingPoint(name, entry, library.load_weights(entry.id), decision, library=state)


class StartInfo(Callback):
    """Records in the results which strategy the run used and the model it started from."""

    def __init__(self, start: StartingPoint):
        self.start = start

    def on_end(self, exp: Experiment, results: dict) -> None:
        results["strategy"] = self.start.strategy
        results["source"] = self.start.source_info()
        results["library"] = self.start.library


class LibraryRecorder(Callback):
    """At the end of a run, once its results and checkpoint are written: register the trained
    model (unless ``library.register=none``) and append the run to the transfer history."""

    def __init__(self, library: ModelStore, start: StartingPoint, features: Optional[CityFeatures]):
        self.library, self.start, self.features = library, start, features

    def on_saved(self, exp: Experiment, results: dict) -> None:
        try:
            self._record(exp, results)
        except LibraryError as err:  # one line, of the same kind (a read-only library stays one)
            raise type(err)(
                f"{err}; the run's results and checkpoint are in {exp.run_dir}: rerun it with resume=true "
                "to record it once the library can be written"
            ) from None

    def _record(self, exp: Experiment, results: dict) -> None:
        cfg = exp.cfg
        final = results.get("final") or {}
        dip = results.get("finetune_dip") or {}
        parent = self.start.entry
        entry = None
        weights = exp.agent.network_weights() if cfg.library.register != "none" else {}
        several = bool(cfg.cities)
        if weights:
            try:
                if diverged := results.get("diverged"):  # finite weights, maybe, but not a model to start from
                    raise LibraryError(f"training diverged at episode {diverged['episodes']}: {diverged['reason']}")
                check_weights(exp.agent.network_signature(), weights)  # also when there is no city to store it under
                entry = (
                    None
                    if self.features is None
                    else self.library.add(
                        ModelEntry(
                            id="",
                            city=GENERALIST_CITY if several else cfg.city.name,
                            kind="fallback" if cfg.library.register == "fallback" else cfg.library.register,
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
                            network=exp.agent.network_signature(),
                            created_at=0.0,
                            weights_sha256="",
                            extra={"run_dir": str(exp.run_dir), **self._cities_extra(exp, results)},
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
        if not cfg.library.history or several:  # the history is of runs in one (target) city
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

    @staticmethod
    def _cities_extra(exp: Experiment, results: dict) -> dict:
        """A generalist's record: the cities it trained in, and the last evaluation in each."""
        if not exp.cfg.cities:
            return {}
        final = (results.get("final") or {}).get("cities", {})
        return {
            "train_cities": list(exp.city_maps),
            "train_city_final": {
                c: {k: m.get(k) for k in ("success_rate", "gain_share", "regret_ratio")} for c, m in final.items()
            },
        }


def mean_features(features: list[CityFeatures]) -> Optional[CityFeatures]:
    """The mean of several cities' features (a generalist's record), None if none has geometry."""
    if not features:
        return None
    mean = dict(zip(FEATURE_NAMES, np.mean([f.as_vector() for f in features], axis=0)))
    return CityFeatures.from_dict({**mean, "n_stations": round(mean["n_stations"])})


def library_writes(cfg: ExperimentConfig) -> list[str]:
    """The settings by which a run writes to the library at its end (none: it only reads)."""
    register = [f"library.register={cfg.library.register}"] if cfg.library.register != "none" else []
    return register + (["library.history=true"] if cfg.library.history and not cfg.cities else [])


def run_experiment(
    cfg: ExperimentConfig, run_dir: str | Path, callbacks=(), start: Optional[StartingPoint] = None
) -> dict:
    """One training run of any strategy, recorded in the library. ``start``: a starting point
    decided elsewhere (e.g. by the Near-RT RIC), instead of :func:`resolve_start`. A library the
    run would write to at its end is checked writable before anything is built."""
    writes = library_writes(cfg)
    opens_library = needs_library(cfg.strategy.name) or cfg.source is not None or cfg.source_id is not None or writes
    library = open_library(cfg.library.path) if opens_library else None
    if library is not None and writes:
        library.check_writable(
            f"keep what this run trains ({', '.join(writes)}): choose a writable library.path, "
            "or set library.register=none library.history=false"
        )
    if cfg.cities:  # a run over several cities: a generalist (from scratch or from a given model)
        city_map = city_maps_for(cfg.cities, cfg.radio, cfg.env.prior)
        features = mean_features([cm.city.features() for cm in city_map.values() if cm.city is not None])
    else:
        city_map = city_map_for(cfg.city, cfg.radio, cfg.env.prior)  # built once, for the features and the run
        features = city_map.city.features() if city_map.city is not None else None
    start = start or resolve_start(cfg, features, library)
    if start.library is None and library is not None:  # a start decided elsewhere: the library it ran with
        start.library = library_state(library, network_signature_for(cfg.agent, cfg.env))
    recorder = [LibraryRecorder(library, start, features)] if library is not None else []
    exp = Experiment(
        cfg,
        run_dir,
        # fine-tuning and the start's record first: the library recorder reads what they add
        callbacks=[FineTune(cfg.finetune), StartInfo(start), *callbacks, *recorder],
        init_weights=start.weights,
        init_label=(start.source_info() or {}).get("label", "the source model"),
        city_map=city_map,
        run_name=f"{cfg.run_city}-{cfg.strategy.name}-s{cfg.seed}",
    )
    return exp.run()
