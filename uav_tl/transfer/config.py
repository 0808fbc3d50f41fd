"""The command line's config: one training run (:class:`~uav_tl.training.RunConfig`) plus where it
starts from: the strategy, a forced source, the model library and how a transferred model is
fine-tuned. ``conf/config.yaml`` composes it; :data:`STRATEGIES` names the strategies.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Optional

from uav_tl.ranges import bounded
from uav_tl.registry import Registry
from uav_tl.training.config import RunConfig

# strategy name -> the function that picks its starting model (uav_tl.transfer.strategies.Pick), with
# its traits: what it starts from (starts_from) and whether it picks by the run's one city (by_city).
# Code that needs a strategy by its role asks here (strategy_for), instead of naming it.
STARTS_FROM = ("nothing", "another_city", "most_similar", "fallback", "given", "generalist")
STRATEGIES = Registry(
    "strategy",
    {
        "scratch": "uav_tl.transfer.strategies:from_scratch",
        "naive": "uav_tl.transfer.strategies:naive_transfer",
        "selection": "uav_tl.transfer.strategies:model_selection",
        "mg": "uav_tl.transfer.strategies:fallback_model",
        "transfer": "uav_tl.transfer.strategies:given_source",
        "generalist": "uav_tl.transfer.strategies:generalist_model",
    },
    traits={
        "scratch": {"starts_from": "nothing"},  # random weights
        "naive": {"starts_from": "another_city", "by_city": True},  # the newest (or a random) other city's model
        "selection": {"starts_from": "most_similar", "by_city": True},  # the most similar city's, else M_G
        "mg": {"starts_from": "fallback"},  # the fallback model M_G
        "transfer": {"starts_from": "given"},  # source= or source_id=
        "generalist": {"starts_from": "generalist"},  # a map-aware model of several cities
    },
)


def strategy_for(starts_from: str) -> str:
    """The strategy that starts from ``starts_from`` (one of :data:`STARTS_FROM`)."""
    return STRATEGIES.one(starts_from=starts_from)


def needs_library(strategy: str) -> bool:
    """Whether ``strategy`` picks from the library (a plugin's strategy without traits: yes)."""
    return STRATEGIES.traits(strategy).get("starts_from") != "nothing"


@dataclass
class StrategyConfig:
    """Where a run starts from; resolved by :mod:`uav_tl.transfer.strategies` (scratch needs nothing)."""

    name: str = bounded("scratch", choices=STRATEGIES)  # the strategies of STRATEGIES (their traits say what)
    selectable: str = bounded(
        "converged", choices=("converged", "all")
    )  # library models naive/selection may pick: "converged" (met the
    # criterion in their own city) or "all" (the paper's protocol does not say)
    naive_pick: str = bounded("latest", choices=("latest", "random"))  # naive: "latest" or "random" library model
    naive_seed: int = 0
    tau: float = bounded(0.6, ge=0, le=1)  # selection: transfer only if the best similarity reaches tau, else M_G
    w_height: float = bounded(0.2, ge=0)  # similarity weights (the paper does not publish its own)
    w_coverage: float = bounded(0.2, ge=0)
    w_uav_altitude: float = bounded(0.2, ge=0)
    w_map_size: float = bounded(0.2, ge=0)
    w_stations: float = bounded(0.2, ge=0)
    learned_weights: bool = False  # selection: weights fitted on the library's transfer history
    # generalist: only a generalist trained without the run's city ("held_out"), or the newest one
    # even if it trained there ("any": not a test of generalisation, and the results say so)
    generalist_pick: str = bounded("held_out", choices=("held_out", "any"))


@dataclass
class LibraryConfig:
    path: Optional[str] = None  # None: $UAV_TL_LIBRARY or ~/.local/share/uav-tl/library
    register: str = bounded(
        "city", choices=("city", "fallback", "generalist", "none")
    )  # what the trained model becomes: "city", "fallback" (M_G), "generalist" (a run over cities=[...]) or "none"
    history: bool = True  # append every run (scratch baselines too) to the transfer history


@dataclass
class FineTuneConfig:
    """How a transferred model is fine-tuned (only when a run starts from source weights).

    The paper's recipe is epsilon 0.5 and nothing else (``finetune=paper``). The remedies
    against the fine-tuning dip: fly the transferred policy almost greedily for the first
    ``prefill_frames`` frames without updates (the buffer fills with its own good rollouts),
    a lower starting epsilon, frozen shared layers and a smaller learning rate at first. The
    default (``finetune=guarded``) is the prefill, the remedy that measured best on the
    previous task (docs/limits.md, `benchmarks/results/previous_task/`).
    """

    eps_init: float = bounded(0.5, ge=0, le=1)  # the paper's
    prefill_frames: int = bounded(8192, ge=0)
    prefill_epsilon: float = bounded(0.05, ge=0, le=1)
    freeze_episodes: int = bounded(0, ge=0)
    lr_scale: float = bounded(1.0, gt=0)
    lr_scale_episodes: int = bounded(0, ge=0)
    zero_shot_eval: bool = True


@dataclass
class ExperimentConfig(RunConfig):
    """What ``python -m uav_tl.train`` runs: a training run and the model it starts from."""

    strategy: StrategyConfig = field(default_factory=StrategyConfig)
    source: Optional[str] = None  # transfer from this city's library model, whatever the strategy picks
    source_id: Optional[str] = None  # transfer from this library entry (e.g. one version of M_G); wins over source
    finetune: FineTuneConfig = field(default_factory=FineTuneConfig)
    library: LibraryConfig = field(default_factory=LibraryConfig)

    def range_errors(self) -> list[str]:
        """The run's own (memory, ``cities``) plus what does not fit together with where it starts
        and what it registers: a model of several cities is a generalist, and a generalist needs them."""
        errors = super().range_errors()
        register, several = self.library.register, bool(self.cities)
        if several and register in ("city", "fallback"):
            errors.append(
                f"library.register={register} files the model under one city, and this run trains over "
                "cities=[...]: use library.register=generalist (or none)"
            )
        if register == "generalist" and not several:
            errors.append("library.register=generalist is for a run over several cities: give cities=[...]")
        if several and STRATEGIES.traits(self.strategy.name).get("by_city"):
            others = [n for n in STRATEGIES.names() if not STRATEGIES.traits(n).get("by_city")]
            errors.append(
                f"strategy {self.strategy.name!r} picks a model by the run's one city; a run over cities=[...] "
                f"uses another strategy ({', '.join(others)})"
            )
        return errors
