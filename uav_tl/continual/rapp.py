"""The entry point the CL rApp calls: fold a new city into the fallback model M_G.

    entry = update_fallback("york", cl=CLConfig(rounds=50))   # M_G -> M_G^1 (+york)

M_new starts from the new city's best library model of M_G's network (the TL rApp's result) if
there is one, else from M_G. Both clients observe and learn with the settings M_G was trained
with (its stored ``env`` and ``agent`` config): a CNN M_G is continued as a CNN. The new version
is written to the library only when the run has finished, with lineage (``parent_id`` = the
previous M_G) and the list of cities folded in so far; a killed run leaves the previous version
the library's fallback, and resumes from ``run_dir``.
"""

from __future__ import annotations

from dataclasses import asdict
from pathlib import Path
from typing import Optional

from uav_tl.agent import AgentConfig, describe_signature, network_signature_for
from uav_tl.cities import CityFeatures
from uav_tl.cities.catalog import CityConfig, build_city
from uav_tl.continual.config import CLConfig
from uav_tl.continual.fedavg import ContinualLearner
from uav_tl.dataclass_dict import dataclass_from
from uav_tl.env import WorldConfig
from uav_tl.library import BUILD_HINT, LibraryMissing, ModelEntry, ModelStore, open_library, same_network
from uav_tl.radio import RadioConfig, city_map_for
from uav_tl.training.config import RunConfig
from uav_tl.transfer.similarity import Normalisers, SimilarityWeights, similarity


def similarity_to_mg(
    library: ModelStore, new: CityFeatures, mg: ModelEntry, weights: SimilarityWeights = SimilarityWeights()
) -> float:
    """S_env: the new city against M_G's city, normalised over every library city and the new one."""
    cities = [CityFeatures.from_dict(e.features) for e in library.similarity_entries()]
    mg_features = CityFeatures.from_dict(mg.features)
    norms = Normalisers.from_features([*cities, mg_features, new])
    return float(similarity(new, [mg_features], weights, norms)[0])


def training_setup_of(entry: ModelEntry) -> tuple[WorldConfig, AgentConfig]:
    """The world and agent settings a library model was trained with (its stored config; where it
    stores none, the defaults of the task whose network it declares: a training run's, the twin
    task's mapping learner, or the oracle task's DDQN), checked against the network the entry declares."""
    stored = entry.config if isinstance(entry.config, dict) else {}
    defaults = [(RunConfig().env, RunConfig().agent), (WorldConfig(), AgentConfig())]  # twin, then oracle
    if entry.network:
        defaults.sort(key=lambda d: not same_network(entry, network_signature_for(d[1], d[0])))
    env = dataclass_from(WorldConfig, stored["env"]) if isinstance(stored.get("env"), dict) else defaults[0][0]
    agent = dataclass_from(AgentConfig, stored["agent"]) if isinstance(stored.get("agent"), dict) else defaults[0][1]
    built = network_signature_for(agent, env)
    if entry.network and not same_network(entry, built):
        raise LibraryMissing(
            f"the {entry.kind} model {entry.id[:8]} of {entry.city} is a {describe_signature(entry.network)} network, "
            f"but its stored settings build {describe_signature(built)}: retrain it with this version of uav-tl"
        )
    return env, agent


def update_fallback(
    new_city: str,
    cl: Optional[CLConfig] = None,
    library: Optional[ModelStore] = None,
    seed: int = 0,
    run_dir: Optional[str | Path] = None,
    radio: Optional[RadioConfig] = None,
    **learner_kwargs,
) -> ModelEntry:
    cl = cl or CLConfig()
    library = library or open_library()
    library.check_writable("store the new M_G version this run makes")  # before it trains
    mg = library.fallback()
    if mg is None:
        raise LibraryMissing(f"continual learning needs the fallback model M_G; train it with `{BUILD_HINT}`")
    radio = radio or RadioConfig()
    new_cfg, mg_cfg = CityConfig(name=new_city, source="builtin"), CityConfig(name=mg.city, source="builtin")
    new_features = build_city(new_cfg).features()
    s = similarity_to_mg(library, new_features, mg)
    # the clients observe and learn as M_G was trained to (its observation, network and learner)
    env_cfg, agent_cfg = training_setup_of(mg)
    own = library.best_for_city(new_city, mg.network)  # only a model of M_G's network can be averaged with it
    folded = list(mg.extra.get("folded", []))
    earlier = {c: city_map_for(CityConfig(name=c, source="builtin"), radio, env_cfg.prior) for c in folded}
    learner = ContinualLearner(
        cl,
        city_map_for(mg_cfg, radio, env_cfg.prior),
        city_map_for(new_cfg, radio, env_cfg.prior),
        s,
        library.load_weights(mg.id),
        library.load_weights(own.id) if own else None,
        env_cfg=env_cfg,
        agent_cfg=agent_cfg,
        seed=seed,
        run_dir=run_dir,
        extra_cities=earlier,
        **learner_kwargs,
    )
    result = learner.run()
    return library.add(
        ModelEntry(
            city=mg.city,
            kind="fallback",
            features=mg.features,
            config={"cl": asdict(cl), "env": asdict(env_cfg), "agent": asdict(agent_cfg)},
            seed=seed,
            strategy=f"cl-{cl.weighting}",
            parent_id=mg.id,
            network=mg.network,
            final_success=result["log"][-1]["mg_city"]["success_rate"],
            final_regret=result["log"][-1]["mg_city"]["regret_ratio"],
            extra={
                "folded": [*folded, new_city],
                "similarity": s,
                "w0": result["w0"],
                "w_new": result["w_new"],
                "new_city_start": own.id if own else mg.id,
                "log": result["log"],
                "rounds": result["rounds"],
            },
        ),
        result["weights"],
    )
