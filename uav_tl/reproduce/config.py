"""Typed config of the reproduction (``conf/reproduce.yaml``, presets in ``conf/preset/``)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Dict, List, Optional

from hydra.core.config_store import ConfigStore

from uav_tl.continual.fedavg import CLConfig
from uav_tl.ranges import bounded


@dataclass
class ProtocolExperiment:
    """One run of the paper's protocol: a library, M_G, then new cities one after another."""

    title: str = ""
    library: List[str] = field(default_factory=list)  # cities trained from scratch into the library
    mg_city: str = "synthetic_average"  # M_G's neutral city
    new_cities: List[str] = field(default_factory=list)  # deployed in order; each joins the library
    seeds: List[int] = bounded(factory=lambda: [0, 1, 2, 3, 4], ge=0)  # per strategy and new city
    continual: bool = False  # fold the new cities (all but the last) into M_G, judge on the last


@dataclass
class PresetConfig:
    name: str = "quick"
    library_seeds: List[int] = bounded(factory=lambda: [0], ge=0)  # library models and M_G
    scratch_episodes: int = bounded(
        5000, ge=1
    )  # the paper's budgets; the shipped presets set the new task's (docs/task.md, 7)
    transfer_episodes: int = bounded(2000, ge=1)
    run_overrides: List[str] = field(default_factory=list)  # Hydra overrides of every training run
    # which library models each new city is fine-tuned from: "all" (every one, so the report can
    # rank them) or "decided" (only what selection and naive transfer picked, plus M_G)
    sources: str = bounded("all", choices=("all", "decided"))
    cl: CLConfig = field(default_factory=CLConfig)
    cl_seed: int = bounded(0, ge=0)
    experiments: Dict[str, ProtocolExperiment] = field(default_factory=dict)


@dataclass
class ReproduceConfig:
    preset: PresetConfig = field(default_factory=PresetConfig)
    out: str = "outputs/reproduce/quick"
    jobs: int = bounded(2, ge=1)  # training runs at a time (Hydra's joblib launcher)
    tracker: str = bounded(
        "wandb", choices=("csv", "tensorboard", "wandb")
    )  # the runs' logger: csv | tensorboard | wandb (offline unless logged in; one group per protocol)
    only: Optional[List[str]] = None  # run only these experiments (names of preset.experiments)
    report_only: bool = False  # write the report from the runs there are, train nothing


def register() -> None:
    ConfigStore.instance().store(name="reproduce_schema", node=ReproduceConfig)
