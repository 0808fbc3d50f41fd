"""A library model flown greedily in a city, with no fine-tuning: its zero-shot success, G and
whether it meets the convergence criterion there (T_adapt = 0).

The greedy policy and the evaluation pairs are fixed, so one evaluation stands for every
evaluation of a window: a model that meets the criterion once, frozen, meets it throughout.

    m = evaluate_zero_shot(library.get(id), library.load_weights(id), "florence")
    m["success_rate"], m["gain_share"], m["passes"]
"""

from __future__ import annotations

from typing import Optional

from omegaconf import OmegaConf

from uav_tl.agent import make_agent
from uav_tl.cities.catalog import CityConfig, city_arg_config
from uav_tl.env import move_spec
from uav_tl.library import ModelEntry, check_weights
from uav_tl.radio import CityMap, RadioConfig, city_map_for
from uav_tl.training.evaluation import EvalConfig, Evaluator
from uav_tl.transfer.config import ExperimentConfig


def entry_run_config(entry: ModelEntry) -> ExperimentConfig:
    """The typed config a library model was trained with (its world and agent are what it observes
    and is); settings newer than the entry keep their defaults."""
    node = OmegaConf.merge(OmegaConf.structured(ExperimentConfig), OmegaConf.create(entry.config or {}))
    return OmegaConf.to_object(node)


def evaluate_zero_shot(
    entry: ModelEntry,
    weights: dict,
    city: "str | CityConfig | CityMap",
    radio: Optional[RadioConfig] = None,
    eval_cfg: Optional[EvalConfig] = None,
) -> dict:
    """The frozen model's greedy evaluation in ``city`` (a name, ``.osm`` file or city YAML, a
    :class:`CityConfig`, or a built :class:`~uav_tl.radio.CityMap`) on that city's fixed pairs
    (``eval_cfg``: the default evaluation, which every training run in the city uses), with
    ``passes`` (the criterion) and the city's ``map_gap``. The model's world (its observation)
    is the one it was trained with."""
    cfg = entry_run_config(entry)
    check_weights(entry.network, weights)  # finite, and of the entry's network
    if isinstance(city, CityMap) and (city.prior is not None or cfg.env.prior == "truth"):
        city_map = city
    elif isinstance(city, CityMap) and city.city is not None:  # the model observes a prior not made yet
        city_map = city.with_prior(cfg.env.prior, CityConfig(name=city.city.name), radio or cfg.radio)
    elif isinstance(city, CityMap):
        raise ValueError(
            f"the model observes the {cfg.env.prior} prior, which this city map (no geometry) does not carry: "
            f"make it with city_map_for(..., prior={cfg.env.prior!r})"
        )
    else:
        city_cfg = city if isinstance(city, CityConfig) else city_arg_config(city)
        city_map = city_map_for(city_cfg, radio or cfg.radio, cfg.env.prior)
    agent = make_agent(cfg.agent, cfg.env, move_spec(), observed_map=city_map.observed_map, heights=city_map.heights)
    agent.load_network(weights, source=f"library model {entry.id[:8]} ({entry.kind})")
    ev = Evaluator(
        city_map.radio_map,
        cfg.env,
        city_map.launch_area,
        city_map.target_area,
        eval_cfg or EvalConfig(),
        prior_map=city_map.prior,
    )
    metrics = ev.evaluate(agent.greedy_actor)
    return {**metrics, "passes": ev.meets_criterion(metrics), "map_gap": ev.map_gap}
