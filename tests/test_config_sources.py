"""Hydra's configs and the Python ones agree.

The dataclass schemas hold the defaults; a YAML option of ``conf/`` names the settings it
changes. Where a YAML file repeats a default, these tests catch the two drifting apart: the
default option of every group composes to the Python default, and a command line's config is
the Python one with exactly what its options say.
"""

from __future__ import annotations

import re
from dataclasses import asdict
from pathlib import Path

import pytest
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

import uav_tl.continual.__main__  # noqa: F401  (registers the continual schema)
import uav_tl.reproduce.__main__  # noqa: F401  (registers the reproduction's schema)
from uav_tl import CONF_DIR
from uav_tl.agent.config import AgentConfig
from uav_tl.config import compose_experiment
from uav_tl.continual.config import CLConfig
from uav_tl.env.config import WorldConfig
from uav_tl.oran.__main__ import QUICK_CL
from uav_tl.reproduce.config import PresetConfig
from uav_tl.training.config import BUDGETS, TrainConfig
from uav_tl.transfer import STRATEGIES, ExperimentConfig
from uav_tl.transfer.config import strategy_for

# each group's default option in conf/config.yaml, and the field of ExperimentConfig it fills
DEFAULT_OPTIONS = {"agent": "mapping", "env": "twin", "radio": "auto", "logger": "csv", "finetune": "guarded"}
# every strategy trains with a transfer's budget but the one that starts from nothing
STRATEGY_BUDGETS = {
    name: BUDGETS["scratch" if name == strategy_for("nothing") else "transfer"] for name in STRATEGIES.names()
}


def crop_world(cfg: ExperimentConfig) -> None:
    """What ``env=twin_crop`` changes of the default world (the twin generalist's training selects it)."""
    cfg.env.obs_mode, cfg.env.crop_cells, cfg.env.crop_cell_m = "crop", 15, 20.0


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
    crop_world(python)
    python.cities = ["birmingham", "manchester", "london", "rosslyn"]
    python.library.register = "generalist"
    python.train.max_episodes, python.train.progress_every_s = BUDGETS["generalist"], 30.0
    assert asdict(composed) == asdict(python)


def test_the_oracle_generalist_training_is_the_python_config_with_what_it_says():
    composed = compose_experiment(["+strategy=scratch", "+experiment=generalist_oracle"])
    python = ExperimentConfig(env=WorldConfig(), agent=AgentConfig())  # env=crop's task, agent=vin's ddqn
    python.city, python.strategy = composed.city, composed.strategy
    crop_world(python)
    python.agent.network, python.agent.channels, python.agent.hidden = "vin", [16, 16], [64, 64]
    python.agent.eps_init, python.agent.eps_decay = 1.0, 0.9995
    python.cities = ["birmingham", "manchester", "london", "rosslyn"]
    python.library.register = "generalist"
    python.train.max_episodes, python.train.progress_every_s = BUDGETS["generalist"], 30.0
    python.eval.every_episodes, python.eval.window_episodes, python.eval.n_pairs = 500, 1000, 128
    assert asdict(composed) == asdict(python)


def test_the_budgets_are_declared_once():
    """Each budget's number is written once in the package, its configs and the benchmarks (BUDGETS);
    everything else reads it from there (TrainConfig, PresetConfig, ``${uav_tl.budget:<name>}``)."""
    assert TrainConfig().max_episodes == BUDGETS["transfer"]
    pre = PresetConfig()
    assert (pre.scratch_episodes, pre.transfer_episodes, pre.generalist_episodes) == (
        BUDGETS["scratch"],
        BUDGETS["transfer"],
        BUDGETS["generalist"],
    )
    root = Path(__file__).resolve().parents[1]
    files = [*(root / "uav_tl").rglob("*.py"), *CONF_DIR.rglob("*.yaml"), *(root / "benchmarks").glob("*.py")]
    lines = [(f, i, line) for f in files for i, line in enumerate(f.read_text().splitlines(), 1)]
    lines = [(f, i, line) for f, i, line in lines if re.search("episode|budget", line, re.I)]  # not buffer sizes
    for name, value in BUDGETS.items():
        literal = re.compile(rf"(?<![\w.])({value}|{value // 1000}_000)(?![\w.])")
        where = [f"{f.relative_to(root)}:{i}" for f, i, line in lines if literal.search(line)]
        assert len(where) == 1, f"the {name} budget ({value} episodes) is written {len(where)} times: {where}"


def test_one_quick_continual_learning_setting():
    """``cl=quick`` (``python -m uav_tl.continual``), the quick and real presets' CL folds and
    ``oran deploy --quick`` are the same setting."""
    with initialize_config_dir(version_base="1.3", config_dir=str(CONF_DIR)):
        quick = OmegaConf.to_object(compose("continual", overrides=["cl=quick"]).cl)
        presets = {
            p: OmegaConf.to_object(compose("reproduce", overrides=[f"preset={p}"]).preset.cl) for p in ("quick", "real")
        }
    assert all(asdict(cl) == asdict(quick) for cl in presets.values()), presets
    assert QUICK_CL == {k: getattr(quick, k) for k in QUICK_CL}
