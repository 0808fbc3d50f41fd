"""Typed Hydra schemas: the dataclasses behind ``conf/``, registered in a ConfigStore.

The schema is stored as ``uav_tl_schema`` (outside every option group, so it cannot be
selected as an option by mistake); ``conf/config.yaml`` names it first in its defaults.
Typos and wrong types then fail with Hydra's own errors, e.g. ``Key 'lrr' not in 'AgentConfig'``.
"""

from __future__ import annotations

from hydra.core.config_store import ConfigStore

from uav_tl.training.experiment import ExperimentConfig

SCHEMA_NAME = "uav_tl_schema"


def register_configs() -> None:
    ConfigStore.instance().store(name=SCHEMA_NAME, node=ExperimentConfig)
