"""Hydra's configs and the Python ones agree.

The dataclass schemas hold the defaults; a YAML option of ``conf/`` names the settings it
changes. Where a YAML file repeats a default, these tests catch the two drifting apart: the
default option of every group composes to the Python default, and a command line's config is
the Python one with exactly what its options say.
"""

from __future__ import annotations

from dataclasses import asdict

import pytest
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

import uav_tl.continual.__main__  # noqa: F401  (registers the continual schema)
from uav_tl import CONF_DIR
from uav_tl.config import compose_experiment
from uav_tl.continual.fedavg import CLConfig
from uav_tl.transfer import ExperimentConfig

# each group's default option in conf/config.yaml, and the field of ExperimentConfig it fills
DEFAULT_OPTIONS = {"agent": "ddqn", "env": "task", "radio": "auto", "logger": "csv", "finetune": "guarded"}
STRATEGY_BUDGETS = {
    "scratch": 20_000,
    "naive": 6_000,
    "selection": 6_000,
    "mg": 6_000,
    "transfer": 6_000,
    "generalist": 6_000,
}


def generalist_world_and_agent(cfg: ExperimentConfig) -> None:
    """What ``env=crop`` and ``agent=vin`` change (the generalist's strategy and training select them)."""
    cfg.env.obs_mode, cfg.env.crop_cells, cfg.env.crop_cell_m = "crop", 15, 20.0
    cfg.agent.network, cfg.agent.channels, cfg.agent.hidden = "vin", [16, 16], [64, 64]


def options(group: str) -> list[str]:
    return sorted(p.stem for p in (CONF_DIR / group).glob("*.yaml"))


def test_every_group_option_composes():
    for group in ("agent", "env", "radio", "logger", "finetune", "city"):
        for option in options(group):
            cfg = compose_experiment(["+strategy=scratch", f"{group}={option}"])
            assert isinstance(cfg, ExperimentConfig), (group, option)


@pytest.mark.parametrize("group", sorted(DEFAULT_OPTIONS))
def test_the_default_option_of_each_group_is_the_python_default(group):
    cfg = compose_experiment(["+strategy=scratch", f"{group}={DEFAULT_OPTIONS[group]}"])
    assert asdict(getattr(cfg, group)) == asdict(getattr(ExperimentConfig(), group))


@pytest.mark.parametrize("strategy", sorted(STRATEGY_BUDGETS))
def test_a_command_line_is_the_python_config_with_its_strategy(strategy):
    """Apart from the strategy's own settings and budget, ``+strategy=<s> city=<c>`` is
    ``ExperimentConfig()`` with that city: no other default differs between the two."""
    assert sorted(STRATEGY_BUDGETS) == options("strategy")
    composed = compose_experiment([f"+strategy={strategy}", "city=ottawa"])
    python = ExperimentConfig()
    python.city, python.strategy = composed.city, composed.strategy
    python.train.max_episodes = STRATEGY_BUDGETS[strategy]
    if strategy == "generalist":
        generalist_world_and_agent(python)
    assert asdict(composed) == asdict(python)
    assert composed.strategy.name == strategy


def test_the_continual_default_is_the_python_default():
    """``cl=paper`` is ``CLConfig()``; the quick preset changes the number of rounds and the
    evaluation interval only."""
    with initialize_config_dir(version_base="1.3", config_dir=str(CONF_DIR)):
        paper = OmegaConf.to_object(compose("continual", overrides=["cl=paper"]).cl)
        quick = OmegaConf.to_object(compose("continual", overrides=["cl=quick"]).cl)
    assert asdict(paper) == asdict(CLConfig())
    changed = {k for k, v in asdict(quick).items() if asdict(CLConfig())[k] != v}
    assert changed == {"rounds", "eval_every"}


def test_the_generalist_training_is_the_python_config_with_what_it_says():
    composed = compose_experiment(["+strategy=scratch", "+experiment=generalist"])
    python = ExperimentConfig()
    python.city, python.strategy = composed.city, composed.strategy  # the default city, as the file gives it
    python.agent.eps_init = 1.0
    generalist_world_and_agent(python)
    python.cities = ["birmingham", "manchester", "london", "rosslyn"]
    python.library.register = "generalist"
    python.agent.eps_decay = 0.9995
    python.train.max_episodes, python.train.progress_every_s = 40_000, 30.0
    python.eval.every_episodes, python.eval.window_episodes, python.eval.n_pairs = 500, 1000, 128
    assert asdict(composed) == asdict(python)
