"""Typed config of the reproduction (``conf/reproduce.yaml``, presets in ``conf/preset/``)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Dict, List, Optional

from hydra.core.config_store import ConfigStore

from uav_tl.continual.config import CLConfig
from uav_tl.ranges import bounded
from uav_tl.training.config import BUDGETS

# Hydra launchers of the training runs (``launcher=``): this machine through joblib, this machine
# through submitit (the Slurm launcher's local twin), or one Slurm job per run
LAUNCHERS = ("joblib", "submitit_local", "submitit_slurm")


@dataclass
class LauncherConfig:
    """How the protocol launches each stage's runs: a Hydra multirun of ``uav_tl.reproduce.worker``
    through ``hydra/launcher=<name>``. The settings left at None keep the launcher's own default;
    each set one becomes ``hydra.launcher.<key>=<value>`` (docs/reproduction.md, "On a cluster")."""

    name: str = bounded("joblib", choices=LAUNCHERS)  # set by the option: launcher=joblib|submitit_local|submitit_slurm
    timeout_min: Optional[int] = bounded(None, ge=1)  # submitit: a run's time limit (Slurm --time; default 60)
    partition: Optional[str] = None  # Slurm --partition
    account: Optional[str] = None  # Slurm --account
    qos: Optional[str] = None  # Slurm --qos
    mem_gb: Optional[int] = bounded(None, ge=1)  # Slurm --mem, per run
    cpus_per_task: Optional[int] = bounded(None, ge=1)  # Slurm --cpus-per-task (default: the runs' num_threads)
    gpus_per_node: Optional[int] = bounded(None, ge=0)  # per run (with device=cuda in preset.run_overrides)
    # any other Hydra override of the worker's multirun, after the protocol's own (which it replaces
    # for the same key), e.g. '[hydra.launcher.constraint=skylake]' (quoted: "launcher.overrides=['...']")
    overrides: List[str] = field(default_factory=list)


SUBMITIT_SETTINGS = ("timeout_min", "mem_gb", "cpus_per_task", "gpus_per_node")  # both submitit launchers
SLURM_SETTINGS = ("partition", "account", "qos")  # submitit_slurm only (submitit_local leaves them out)


@dataclass
class ProtocolExperiment:
    """One run of the paper's protocol: a library, M_G, then new cities one after another."""

    title: str = ""
    library: List[str] = field(default_factory=list)  # cities trained from scratch into the library
    mg_city: str = "synthetic_average"  # M_G's neutral city
    new_cities: List[str] = field(default_factory=list)  # deployed in order; each joins the library
    seeds: List[int] = bounded(factory=lambda: [0, 1, 2, 3, 4], ge=0)  # per strategy and new city
    continual: bool = False  # fold the new cities (all but the last) into M_G, judge on the last
    # also train a generalist (+experiment=generalist: on the twin task one mapping learner with one model
    # of where the prior errs, over all the library cities
    # at once) per library seed in the library stage, and fine-tune it in each new city over the seeds:
    # the report's "generalist" row (docs/reproduction.md, "The generalist")
    generalist: bool = False


@dataclass
class PresetConfig:
    name: str = "quick"
    library_seeds: List[int] = bounded(factory=lambda: [0], ge=0)  # library models and M_G
    # the runs' budgets in episodes: uav-tl's (BUDGETS, uav_tl/training/config.py; docs/task.md, 7),
    # which a preset may shorten (preset=smoke)
    scratch_episodes: int = bounded(BUDGETS["scratch"], ge=1)
    transfer_episodes: int = bounded(BUDGETS["transfer"], ge=1)
    # the generalist's training run (experiments with generalist: true): its budget in episodes and
    # wall-clock limit (0: none); its fine-tuning in each new city has transfer_episodes, like every
    # other transfer
    generalist_episodes: int = bounded(BUDGETS["generalist"], ge=1)
    generalist_wall_s: float = bounded(0.0, ge=0)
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
    # training runs at a time: joblib's n_jobs, Slurm's array_parallelism (submitit_local: a batch)
    jobs: int = bounded(2, ge=1)
    launcher: LauncherConfig = field(default_factory=LauncherConfig)  # launcher=joblib|submitit_local|submitit_slurm
    tracker: str = bounded(
        "wandb", choices=("csv", "tensorboard", "wandb")
    )  # the runs' logger: csv | tensorboard | wandb (offline unless logged in; one group per protocol)
    only: Optional[List[str]] = None  # run only these experiments (names of preset.experiments)
    report_only: bool = False  # write the report from the runs there are, train nothing


def register() -> None:
    cs = ConfigStore.instance()
    cs.store(name="reproduce_schema", node=ReproduceConfig)
    for name in LAUNCHERS:  # the options of the launcher group (no YAML: each is its name)
        cs.store(group="launcher", name=name, node=LauncherConfig(name=name))
