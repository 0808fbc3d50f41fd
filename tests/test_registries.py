"""The registry pattern, and one extension of each registry done the way docs/extending.md shows:
a logger backend, a strategy, a city source, a radio channel and a Q-network, each one function or
class plus one ``register`` line, picked by its name in the config."""

import json
import os
import subprocess
import sys

import numpy as np
import pytest
from conftest import library_entry
from torch import nn

from uav_tl.agent import NETWORKS, AgentConfig, DuelingQ, make_agent
from uav_tl.cities import PAPER_CITIES, procedural_city
from uav_tl.cities.catalog import CITY_SOURCES, MAP_SOURCES, CityConfig, build_city
from uav_tl.env import WorldConfig, move_spec
from uav_tl.library import LibraryMissing, SQLiteLibrary
from uav_tl.radio import CHANNELS, RadioConfig, city_map_for
from uav_tl.radio.builder import analytic_channel
from uav_tl.ranges import ConfigRangeError, check_ranges
from uav_tl.registry import PLUGINS_ENV, PluginError, Registry, UnknownName, load_plugins
from uav_tl.training import LOGGERS, LoggerConfig
from uav_tl.training.logging import MultiLogger
from uav_tl.transfer import STRATEGIES, ExperimentConfig, resolve_start
from uav_tl.transfer.config import STARTS_FROM, needs_library, strategy_for
from uav_tl.transfer.strategies import StartRequest


@pytest.fixture
def scratch_registries():
    """Registrations made by a test are removed after it."""
    regs = (NETWORKS, STRATEGIES, CITY_SOURCES, MAP_SOURCES, CHANNELS, LOGGERS)
    before = [(dict(r._entries), dict(r._traits)) for r in regs]
    yield
    for r, (entries, traits) in zip(regs, before):
        r._entries.clear()
        r._entries.update(entries)
        r._traits.clear()
        r._traits.update(traits)


def test_the_registry_pattern():
    reg = Registry("widget", {"a": 1, "lazy": "math:pi"})
    reg.register("b", 2)

    @reg.register("c")
    def c():
        return 3

    assert reg.names() == ("a", "lazy", "b", "c") and "b" in reg and len(reg) == 4
    assert reg.get("lazy") == pytest.approx(3.14159, abs=1e-5)  # imported when first used
    assert reg.get("c")() == 3
    with pytest.raises(ValueError, match="registered already"):
        reg.register("a", 5)
    reg.register("a", 5, replace=True)
    assert reg.get("a") == 5
    with pytest.raises(UnknownName, match=r"unknown widget 'z' \(available: a, lazy, b, c\)"):
        reg.get("z")
    with pytest.raises(ValueError, match="identifier"):
        reg.register("not a name", 1)


def test_config_choices_follow_the_registry(scratch_registries):
    with pytest.raises(ConfigRangeError, match="agent.network='tiny' is not one of mlp, cnn"):
        check_ranges(AgentConfig(network="tiny"), "agent.")
    NETWORKS.register("tiny", TinyQ)
    check_ranges(AgentConfig(network="tiny"), "agent.")  # what is registered when it is checked


class TinyQ(DuelingQ):
    """A Q-network with one linear layer before the dueling heads (the docs' example)."""

    kind = "tiny"

    def __init__(self, obs_dim: int, n_actions: int, width: int):
        self.obs_dim, self.n_actions, self.width = obs_dim, n_actions, width
        super().__init__(nn.Sequential(nn.Linear(obs_dim, width), nn.Tanh()), width, n_actions)

    def signature(self) -> dict:
        return {"kind": self.kind, "obs_dim": self.obs_dim, "n_actions": self.n_actions, "width": self.width}

    @classmethod
    def signature_for(cls, agent_cfg, obs_dim, patch_size, n_actions) -> dict:
        return {"kind": cls.kind, "obs_dim": obs_dim, "n_actions": n_actions, "width": agent_cfg.hidden[0]}

    @classmethod
    def from_signature(cls, sig: dict) -> "TinyQ":
        return cls(sig["obs_dim"], sig["n_actions"], sig["width"])


def test_a_new_network(scratch_registries):
    NETWORKS.register("tiny", TinyQ)
    agent = make_agent(AgentConfig(network="tiny", hidden=[7]), WorldConfig(), move_spec())
    assert agent.network_signature()["width"] == 7 and agent.net.trunk[0].out_features == 7
    agent.load_network(agent.network_weights())


def test_a_new_logger(scratch_registries, tmp_path):
    seen = []

    class ListLogger:
        def __init__(self, exp_name):
            self.exp_name = exp_name

        def log_scalar(self, name, value, step):
            seen.append((name, value, step))

    LOGGERS.register("memory", lambda cfg, log_dir, exp_name, config: ListLogger(exp_name))
    logger = MultiLogger(LoggerConfig(backends=["csv", "memory"]), tmp_path, "run")
    logger.log({"loss": 0.5, "skipped": None}, step=3)
    assert seen == [("loss", 0.5, 3)] and (tmp_path / "logs").is_dir()


def test_a_new_strategy(scratch_registries, tmp_path):
    lib = SQLiteLibrary(tmp_path / "lib")

    def same_altitude(req: StartRequest):
        """The library city whose UAV altitude is nearest the new city's."""
        pool = req.candidates()
        entry = min(pool, key=lambda e: abs(e.features["uav_altitude"] - req.features.uav_altitude))
        return entry, {"rule": "nearest altitude"}

    STRATEGIES.register("altitude", same_altitude)
    cfg = ExperimentConfig(env=WorldConfig(), agent=AgentConfig())  # the double DQN on the oracle task
    cfg.strategy.name = "altitude"
    check_ranges(cfg)  # the schema accepts the registered name
    cfg.city.name = "york"
    with pytest.raises(LibraryMissing, match="needs a model library"):  # the request's own helpers say why
        resolve_start(cfg, PAPER_CITIES["york"], lib)
    agent = make_agent(cfg.agent, cfg.env, move_spec())
    for city in ("birmingham", "rosslyn", "beijing"):
        lib.add(library_entry(city, agent.network_signature()), agent.network_weights())
    start = resolve_start(cfg, PAPER_CITIES["york"], lib)
    alt = PAPER_CITIES["york"].uav_altitude
    expected = min(("birmingham", "rosslyn", "beijing"), key=lambda c: abs(PAPER_CITIES[c].uav_altitude - alt))
    assert start.entry.city == expected and start.decision == {"rule": "nearest altitude"}
    assert start.source_info()["strategy"] == "altitude"


def test_a_new_city_source_and_a_new_channel(scratch_registries, tmp_path):
    def lattice(cfg: CityConfig):
        """A procedural city with the paper's York statistics, laid out from cfg.layout_seed."""
        return procedural_city(cfg.name, PAPER_CITIES["york"], seed=cfg.layout_seed, cell_size=cfg.cell_size)

    CITY_SOURCES.register("lattice", lattice)
    cfg = CityConfig(name="my_town", source="lattice", layout_seed=3)
    check_ranges(cfg, "city.")
    city = build_city(cfg)
    assert city.name == "my_town" and len(city.stations) == PAPER_CITIES["york"].n_stations

    calls = []

    def scaled_analytic(city, radio, cache):
        calls.append(city.name)
        return analytic_channel(city, radio, cache)

    CHANNELS.register("scaled", scaled_analytic)
    cm = city_map_for(cfg, RadioConfig(channel="scaled", cache_dir=str(tmp_path)))
    assert calls == ["my_town"] and np.isfinite(cm.radio_map.psi).all()
    with pytest.raises(ConfigRangeError, match="city.source='nowhere' is not one of builtin, procedural"):
        check_ranges(CityConfig(source="nowhere"), "city.")


def test_plugins_are_imported_and_a_broken_one_is_one_line(monkeypatch, tmp_path):
    (tmp_path / "uav_tl_test_plugin.py").write_text(
        "from uav_tl.training import LOGGERS\nLOGGERS.register('plugin_logger', lambda *a: None, replace=True)\n"
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.setenv(PLUGINS_ENV, "uav_tl_test_plugin")
    assert "uav_tl_test_plugin" in load_plugins() and "plugin_logger" in LOGGERS
    LOGGERS._entries.pop("plugin_logger")
    monkeypatch.setenv(PLUGINS_ENV, "uav_tl_no_such_plugin")
    with pytest.raises(PluginError, match=r"plugin 'uav_tl_no_such_plugin' \(from \$UAV_TL_PLUGINS\) failed") as err:
        load_plugins()
    assert "\n" not in str(err.value)


@pytest.mark.slow
def test_a_plugin_strategy_runs_from_the_command_line(tmp_path):
    """An extension in its own module and its YAML in its own config folder: no file of uav-tl edited."""
    (tmp_path / "my_ext.py").write_text(
        "from uav_tl.transfer import STRATEGIES\n"
        "STRATEGIES.register('from_nothing', lambda req: (None, {'rule': 'random weights'}))\n"
    )
    (tmp_path / "conf" / "strategy").mkdir(parents=True)
    (tmp_path / "conf" / "strategy" / "from_nothing.yaml").write_text(
        "# @package _global_\nstrategy:\n  name: from_nothing\ntrain:\n  max_episodes: 20\n"
    )
    env = {**os.environ, PLUGINS_ENV: "my_ext", "PYTHONPATH": str(tmp_path), "WANDB_MODE": "offline"}
    run = tmp_path / "run"
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "uav_tl.train",
            "+strategy=from_nothing",
            "+experiment=smoke",
            f"hydra.searchpath=[file://{tmp_path / 'conf'}]",
            f"hydra.run.dir={run}",
        ],
        capture_output=True,
        text=True,
        timeout=300,
        env=env,
        cwd=tmp_path,
    )
    assert r.returncode == 0, r.stderr[-2000:]
    results = json.loads((run / "results.json").read_text())
    assert results["strategy"] == "from_nothing" and results["counters"]["episodes"] >= 20


def test_strategies_are_asked_for_by_their_traits(scratch_registries):
    """What each strategy starts from is declared once, in STRATEGIES; the protocol, the O-RAN rApps
    and the run's checks ask by trait (strategy_for, needs_library, by_city), not by name."""
    roles = [STRATEGIES.traits(n)["starts_from"] for n in STRATEGIES.names()]
    assert sorted(roles) == sorted(STARTS_FROM)  # one strategy per role
    assert [strategy_for(r) for r in roles] == list(STRATEGIES.names())
    assert [n for n in STRATEGIES.names() if not needs_library(n)] == [strategy_for("nothing")]
    assert STRATEGIES.named(by_city=True) == (strategy_for("another_city"), strategy_for("most_similar"))
    with pytest.raises(LookupError, match="not one"):
        STRATEGIES.one(starts_from="a_dream")
    STRATEGIES.register("anywhere", lambda req: (None, {}))  # a plugin's, registered without traits
    assert STRATEGIES.traits("anywhere") == {} and needs_library("anywhere")  # the safe default
    assert "anywhere" not in STRATEGIES.named(by_city=True)
