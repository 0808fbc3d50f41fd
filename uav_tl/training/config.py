"""The typed config of a training run (:class:`RunConfig`) and of its parts owned by this package:
the budget (:class:`TrainConfig`, ``train.*``), the evaluation (:class:`EvalConfig`, ``eval.*``) and
the loggers (:class:`LoggerConfig`, ``logger.*``, with the :data:`LOGGERS` registry of backends).

Nothing here imports torch or TorchRL: the command line reads the schema without loading the run
(:mod:`uav_tl.training.experiment`, :mod:`~uav_tl.training.evaluation` and
:mod:`~uav_tl.training.logging` use these and re-export them).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import List, Optional

from omegaconf import OmegaConf

from uav_tl.agent.config import AgentConfig, mapping_agent
from uav_tl.cities.catalog import CityConfig, city_arg_config, city_config_errors
from uav_tl.cities.city import CityError
from uav_tl.cities.osm import is_osm_file, osm_city_name
from uav_tl.env.config import WorldConfig, twin_world
from uav_tl.env.dynamics import obs_dim_of, obs_layout_of
from uav_tl.radio.config import RadioConfig
from uav_tl.ranges import available_memory_bytes, bounded, gib
from uav_tl.registry import Registry

# logger.backends -> a factory (LoggerConfig, log_dir, exp_name, config) -> torchrl Logger
LOGGERS = Registry(
    "logger backend",
    {
        "csv": "uav_tl.training.logging:csv_logger",
        "tensorboard": "uav_tl.training.logging:tensorboard_logger",
        "wandb": "uav_tl.training.logging:wandb_logger",
    },
)


# The training budgets in episodes, declared here once (a run stops at convergence before its budget):
# a transfer, any run that starts from a model, TrainConfig's default; a run from scratch
# (conf/strategy/scratch.yaml); the generalist's training over several cities
# (conf/experiment/generalist.yaml). The YAML files and the reproduction's presets read them through
# the resolver ``${uav_tl.budget:<name>}``. The paper's 5 000 from scratch and 2 000 for a transfer are
# too short on this task: London's scratch runs need 9 800-15 300, transfers up to 6 000
# (benchmarks/converge.py, benchmarks/transfer.py --matrix).
BUDGETS = {"transfer": 6_000, "scratch": 20_000, "generalist": 40_000}
BUDGET_RESOLVER = "uav_tl.budget"


def budget(name: str) -> int:
    """The budget ``name`` of :data:`BUDGETS`, in episodes (what ``${uav_tl.budget:<name>}`` gives)."""
    if name not in BUDGETS:
        raise ValueError(f"${{{BUDGET_RESOLVER}:{name}}}: no budget {name!r} (known: {', '.join(BUDGETS)})")
    return BUDGETS[name]


if not OmegaConf.has_resolver(BUDGET_RESOLVER):
    OmegaConf.register_new_resolver(BUDGET_RESOLVER, budget)


@dataclass
class EvalConfig:
    every_episodes: int = bounded(50, ge=1)
    n_pairs: int = bounded(256, ge=1)
    # the pairs are drawn from this seed and the city's areas: the same for every run in one city
    seed: int = bounded(12345, ge=0)
    success_threshold: float = bounded(0.95, ge=0, le=1)
    gain_threshold: float = bounded(0.5, le=1)  # G: share of the map's possible gain the policy captures
    window_episodes: int = bounded(150, ge=0)  # the criterion must hold at every evaluation over this many episodes

    @property
    def evaluations_in_window(self) -> int:
        return self.window_episodes // self.every_episodes + 1


@dataclass
class LoggerConfig:
    backends: List[str] = bounded(factory=lambda: ["csv"], choices=LOGGERS)
    project: str = "uav-tl"
    group: Optional[str] = None
    tags: List[str] = field(default_factory=list)
    wandb_mode: str = bounded(
        "auto", choices=("auto", "offline", "online")
    )  # auto: online when logged in to wandb, else offline | offline | online


@dataclass
class TrainConfig:
    num_envs: int = bounded(64, ge=1)  # UAVs flown in parallel by the batched world
    frames_per_env: int = bounded(16, ge=1)  # steps per UAV per collection
    frames_per_update: int = bounded(16, ge=1)  # collected frames per gradient step
    # training budget: a transfer's (BUDGETS); +strategy=scratch and the generalist's training set their own
    max_episodes: int = bounded(BUDGETS["transfer"], ge=0)
    max_wall_s: float = bounded(0.0, ge=0)  # 0: no wall-clock limit
    stop_on_convergence: bool = True
    checkpoint_every_s: float = bounded(60.0, ge=0)
    progress: bool = True
    # 0: a progress bar; > 0: one progress line every that many seconds instead (logs, parallel runs)
    progress_every_s: float = bounded(0.0, ge=0)


MAX_THREADS = 4096


@dataclass
class RunConfig:
    """What one training run needs: the city and its radio map, the world, the agent, the
    budget, the evaluation and the loggers. Where it starts from (a strategy, a library, fine-tuning)
    is the business of :class:`uav_tl.transfer.ExperimentConfig`, which extends this."""

    seed: int = bounded(0, ge=0)
    # torch threads per process; run seeds side by side instead. At most MAX_THREADS: a fixed bound,
    # the same on every machine (a config checked on a laptop runs on a cluster node), above the
    # hardware threads of the largest machines (torch.set_num_threads(100000) was a MemoryError)
    num_threads: int = bounded(1, ge=1, le=MAX_THREADS)
    device: str = "cpu"  # checked against the machine before the run is built (uav_tl.training.device)
    resume: bool = False
    city: CityConfig = field(default_factory=CityConfig)
    # train in several cities at once (built-in names, .osm files or city YAMLs): one batched world
    # over all of them (env.obs_mode=crop), evaluated in each; empty: the one city of ``city``
    cities: List[str] = field(default_factory=list)
    radio: RadioConfig = field(default_factory=RadioConfig)
    # the twin task (env=twin: the policy is shown the operator's prior and measures the truth it flies)
    # and its per-city learner (agent=mapping); WorldConfig() is the world's own default, the oracle
    env: WorldConfig = field(default_factory=twin_world)
    agent: AgentConfig = field(default_factory=mapping_agent)
    train: TrainConfig = field(default_factory=TrainConfig)
    eval: EvalConfig = field(default_factory=EvalConfig)
    logger: LoggerConfig = field(default_factory=LoggerConfig)

    @property
    def run_city(self) -> str:
        """The name the run goes by: its city's, or for a run over several cities ``cities_label``."""
        return cities_label(self.cities) if self.cities else self.city.name

    def range_errors(self) -> list[str]:
        """What fits the ranges setting by setting but not the machine: the memory one collection,
        the replay buffer and the evaluation take (an estimate; refused above half of the available
        memory)."""
        errors = self.cities_errors() + self.agent.world_errors(self.env.measurements)
        training, evaluation = training_memory_bytes(self), evaluation_memory_bytes(self)
        need = training + evaluation
        available = available_memory_bytes()
        if available is None or need <= MEMORY_SHARE * available:
            return errors
        n_cities = len(self.cities) or 1
        return errors + [
            f"train.num_envs={self.train.num_envs} x train.frames_per_env={self.train.frames_per_env} frames per "
            f"collection, agent.buffer_size={self.agent.buffer_size} and eval.n_pairs={self.eval.n_pairs} "
            f"evaluation pairs{f' in each of {n_cities} cities' if n_cities > 1 else ''} need about {gib(need)} "
            f"({gib(training)} to train, {gib(evaluation)} to evaluate), more than half of the {gib(available)} "
            "this machine has available"
        ]

    def cities_errors(self) -> list[str]:
        """What is wrong with ``cities=[...]``: an unknown city or missing file, a city twice, or an
        observation that reads one map's size (a world of several cities observes with the crop)."""
        if not self.cities:
            return []
        errors, names = [], []
        for arg in self.cities:
            try:
                cfg = city_arg_config(arg)
            except CityError as err:
                errors.append(f"cities: {err}")
                continue
            names.append(cfg.name)
            errors += [f"cities: {e}" for e in city_config_errors(cfg)]
        twice = sorted({n for n in names if names.count(n) > 1})
        if twice:
            errors.append(f"cities: {', '.join(twice)} given more than once")
        if self.env.obs_mode != "crop":
            errors.append(
                f"cities=[...] trains one world over several maps, which observes with env.obs_mode=crop only "
                f"(got {self.env.obs_mode!r}, which reads one map's size): add env=crop"
            )
        return errors


def cities_label(cities: List[str]) -> str:
    """The name of a run over several cities (its run folder, its logs): the cities joined by ``+``,
    or their number and the first two when there are more than three."""
    names = [osm_city_name(c) if is_osm_file(c) else Path(c).name.split(".")[0] for c in cities]
    if len(names) <= 3:
        return "+".join(names)
    return f"{len(names)}cities-{names[0]}+{names[1]}+more"


MEMORY_SHARE = 0.5  # of the available memory one run may plan to use


def memory_estimate_bytes(cfg: RunConfig) -> int:
    """Bytes a run plans to hold: :func:`training_memory_bytes` plus :func:`evaluation_memory_bytes`."""
    return training_memory_bytes(cfg) + evaluation_memory_bytes(cfg)


def training_memory_bytes(cfg: RunConfig) -> int:
    """Bytes of one collected batch (the collector's, the n-step copy and the stored one) plus
    the full replay buffer: float32 observations and next observations and ~100 bytes of
    actions, rewards, flags and episode statistics per frame."""
    per_frame = 2 * 4 * obs_dim_of(cfg.env) + 100
    return per_frame * (3 * cfg.train.num_envs * cfg.train.frames_per_env + cfg.agent.buffer_size)


# the greedy evaluation flies all eval.n_pairs UAVs at once, in a world of its own per city: per pair
# the world's state and each step's tensordicts (about this many float32 copies of an observation)
# and the Q-network's activations. Measured on this project's machines (2 cores, torch 2.14): about
# 3.4 kB a pair for the default observation (33 features with a 5 x 5 patch, mlp [128, 128]) and
# 430 kB for the generalist's (a 31 x 31 crop, vin with channels [16, 32]); the estimate is above
# both (16 kB and 560 kB: an image is counted as convolved, whatever the network)
EVAL_OBS_COPIES = 24
EVAL_PAIR_BYTES = 1024  # costs, flags and records per pair


def evaluation_memory_bytes(cfg: RunConfig) -> int:
    """Bytes of the evaluation: ``eval.n_pairs`` UAVs flown at once, in each city of the run
    (its world and the step's tensordicts, :data:`EVAL_OBS_COPIES` float32 observations a pair),
    and the Q-network's activations for one city's pairs (float32: twice the hidden layers, and
    for an observation with an image, twice its pixels times the convolutions' channels)."""
    env, agent = cfg.env, cfg.agent
    _, channels, side = obs_layout_of(env)
    image = side * side * sum(agent.channels) if channels else 0
    per_pair_state = 4 * EVAL_OBS_COPIES * obs_dim_of(env) + EVAL_PAIR_BYTES
    per_pair_activations = 4 * 2 * (sum(agent.hidden) + image)
    return cfg.eval.n_pairs * ((len(cfg.cities) or 1) * per_pair_state + per_pair_activations)
