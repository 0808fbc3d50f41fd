"""Typed Hydra schemas: the dataclasses behind ``conf/``, registered in a ConfigStore.

The schema is stored as ``uav_tl_schema`` (outside every option group, so it cannot be
selected as an option by mistake); ``conf/config.yaml`` names it first in its defaults.
Typos and wrong types then fail with Hydra's own errors, e.g. ``Key 'lrr' not in 'AgentConfig'``.

:func:`compose_experiment` gives the config a command line runs, as the dataclass, to callers
that are not Hydra apps (the O-RAN TL rApp): the YAML groups stay the one source of what a
strategy or a city sets.
"""

from __future__ import annotations

from typing import Sequence

from hydra import compose, initialize_config_dir
from hydra.core.config_store import ConfigStore
from hydra.core.global_hydra import GlobalHydra
from omegaconf import DictConfig, OmegaConf

from uav_tl import CONF_DIR
from uav_tl.agent.config import AgentConfig
from uav_tl.env.config import WorldConfig
from uav_tl.transfer.config import ExperimentConfig

SCHEMA_NAME = "uav_tl_schema"


# the options every YAML option of a group starts from (BenchMARL's ``<name>_config`` nodes): the
# dataclass's own defaults, so that an option whose group's schema default is another one (the
# schema's world is the twin task's, its agent the mapping learner) still states only what it changes
BASE_OPTIONS = {("env", "world_config"): WorldConfig, ("agent", "ddqn_config"): AgentConfig}


def register_configs() -> None:
    cs = ConfigStore.instance()
    cs.store(name=SCHEMA_NAME, node=ExperimentConfig)
    for (group, name), node in BASE_OPTIONS.items():
        cs.store(group=group, name=name, node=node)


def compose_config(
    config_name: str, overrides: Sequence[str] = (), return_hydra_config: bool = False, job_name: str | None = None
) -> DictConfig:
    """Hydra's composition of ``conf/<config_name>.yaml`` with command-line ``overrides``, the one
    way every tool composes a config outside a Hydra app (inside one, within its own search path).
    ``return_hydra_config``: with the ``hydra`` node, whose ``hydra.job.name`` is ``job_name``
    (a command line's own, for its run folder)."""
    register_configs()
    kw = {"overrides": list(overrides), "return_hydra_config": return_hydra_config}
    if GlobalHydra.instance().is_initialized():  # inside a Hydra app: its search path is CONF_DIR too
        return compose(config_name, **kw)
    with initialize_config_dir(version_base="1.3", config_dir=str(CONF_DIR), job_name=job_name or "app"):
        return compose(config_name, **kw)


def compose_experiment(overrides: Sequence[str] = ()) -> ExperimentConfig:
    """The :class:`ExperimentConfig` that ``python -m uav_tl.train <overrides>`` runs, e.g.
    ``compose_experiment(["+strategy=selection", "city=ottawa"])``."""
    return OmegaConf.to_object(compose_config("config", overrides))
