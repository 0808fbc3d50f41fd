"""The entry point the CL rApp calls: fold a new city into the fallback model M_G.

    entry = update_fallback("york", cl=CLConfig(rounds=50))   # M_G -> M_G^1 (+york)

M_new starts from the new city's best library model (the TL rApp's result) if there is one,
else from M_G. The new version is written to the library only when the run has finished, with
lineage (``parent_id`` = the previous M_G) and the list of cities folded in so far; a killed
run leaves the previous version the library's fallback, and resumes from ``run_dir``.
"""

from __future__ import annotations

from dataclasses import asdict
from pathlib import Path
from typing import Optional

from uav_tl.cities import CityFeatures
from uav_tl.cities.catalog import CityConfig, build_city
from uav_tl.continual.fedavg import CLConfig, ContinualLearner
from uav_tl.library import BUILD_HINT, LibraryMissing, ModelEntry, ModelStore, open_library
from uav_tl.radio import RadioConfig, city_map_for
from uav_tl.transfer.similarity import Normalisers, SimilarityWeights, similarity


def similarity_to_mg(
    library: ModelStore, new: CityFeatures, mg: ModelEntry, weights: SimilarityWeights = SimilarityWeights()
) -> float:
    """S_env: the new city against M_G's city, normalised over every library city and the new one."""
    cities = [CityFeatures.from_dict(e.features) for e in library.similarity_entries()]
    mg_features = CityFeatures.from_dict(mg.features)
    norms = Normalisers.from_features([*cities, mg_features, new])
    return float(similarity(new, [mg_features], weights, norms)[0])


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
    mg = library.fallback()
    if mg is None:
        raise LibraryMissing(f"continual learning needs the fallback model M_G; train it with `{BUILD_HINT}`")
    radio = radio or RadioConfig()
    new_cfg, mg_cfg = CityConfig(name=new_city, source="builtin"), CityConfig(name=mg.city, source="builtin")
    new_features = build_city(new_cfg).features()
    s = similarity_to_mg(library, new_features, mg)
    own = library.best_for_city(new_city)
    folded = list(mg.extra.get("folded", []))
    earlier = {c: city_map_for(CityConfig(name=c, source="builtin"), radio) for c in folded}
    learner = ContinualLearner(
        cl,
        city_map_for(mg_cfg, radio),
        city_map_for(new_cfg, radio),
        s,
        library.load_weights(mg.id),
        library.load_weights(own.id) if own else None,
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
            config={"cl": asdict(cl)},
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
