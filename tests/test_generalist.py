"""The generalist: a run over several cities (``cities=[...]``), its per-city evaluation and
criterion, its library entry (kind "generalist") and the strategy that starts from it."""

import copy
import json

import numpy as np
import pytest
import torch
from conftest import library_entry, small_config
from hydra import compose, initialize_config_dir

from uav_tl import CONF_DIR
from uav_tl.agent import AgentConfig, make_agent
from uav_tl.cities import PAPER_CITIES
from uav_tl.cities.catalog import city_arg_config
from uav_tl.config import register_configs
from uav_tl.env import WorldConfig, move_spec
from uav_tl.library import LibraryMissing, SQLiteLibrary, open_library
from uav_tl.training import CheckpointError, Experiment
from uav_tl.training.evaluation import CitiesEvaluator
from uav_tl.transfer import evaluate_zero_shot
from uav_tl.transfer.strategies import mean_features, resolve_start, run_experiment

CROP = WorldConfig(obs_mode="crop", crop_cells=7, crop_cell_m=20.0, crop_coarse_m=60.0)  # with the coarse view
CNN = AgentConfig(network="cnn", channels=[4, 8], hidden=[32])


def city_yaml(tmp_path, name: str, seed: int) -> str:
    """A small procedural city (400 m x 400 m) as a city YAML, the kind of file ``cities=`` takes."""
    path = tmp_path / f"{name}.yaml"
    path.write_text(
        f"name: {name}\nsource: procedural\narea_m2: 160000\ncoverage: 0.3\nmean_height: 15\nmax_height: 30\n"
        f"altitude: 60\nn_stations: 3\nlayout_seed: {seed}\nstation_seed: {seed}\n"
    )
    return str(path)


def generalist_config(tmp_path, **train):
    cfg = small_config(**train)
    cfg.cities = [city_yaml(tmp_path, "town_a", 1), city_yaml(tmp_path, "town_b", 2)]
    cfg.env, cfg.agent = copy.deepcopy(CROP), copy.deepcopy(CNN)
    cfg.agent.learning_starts, cfg.agent.buffer_size, cfg.agent.n_steps = 200, 5000, 5
    cfg.radio.channel = "analytic"
    cfg.library.register = "generalist"
    return cfg


class Fixed:
    """An evaluator stand-in whose metrics are given."""

    def __init__(self, ok: bool):
        self.ok, self.cfg, self.map_gap = ok, None, 1.3
        self.optimal_cost = self.blind_cost = np.ones(2)

    def evaluate(self, actor):
        return {"success_rate": 1.0 if self.ok else 0.5, "gain_share": 0.8 if self.ok else -0.2, "steps": 10.0}

    def meets_criterion(self, metrics):
        return metrics["success_rate"] >= 0.95 and metrics["gain_share"] >= 0.5


def test_the_criterion_of_several_cities_holds_in_every_one():
    both = CitiesEvaluator({"a": Fixed(True), "b": Fixed(True)})
    one = CitiesEvaluator({"a": Fixed(True), "b": Fixed(False)})
    m = one.evaluate(None)
    # the mean would pass on G alone (0.3 < 0.5 here, but success 0.75): the criterion is per city
    assert m["cities_passing"] == 1 and not one.meets_criterion(m)
    assert m["min_success_rate"] == 0.5 and m["success_rate"] == pytest.approx(0.75)
    assert both.meets_criterion(both.evaluate(None))


def test_a_run_over_two_cities_evaluates_each_and_registers_a_generalist(tmp_path):
    cfg = generalist_config(tmp_path, max_episodes=60)
    cfg.library.path = str(tmp_path / "lib")
    r = run_experiment(cfg, tmp_path / "run")
    assert r["city"] == "town_a+town_b" and set(r["cities"]) == {"town_a", "town_b"}
    point = r["curve"][-1]
    assert set(point["cities"]) == {"town_a", "town_b"}
    assert point["success_rate"] == pytest.approx(np.mean([m["success_rate"] for m in point["cities"].values()]))
    assert r["criterion"]["in_every_city"] and r["counters"]["updates"] > 0
    lib = open_library(cfg.library.path)
    (entry,) = lib.list(kind="generalist")
    assert entry.city == "generalist" and entry.extra["train_cities"] == ["town_a", "town_b"]
    assert entry.network["kind"] == "cnn" and entry.network["in_channels"] == 5
    assert lib.history() == []  # the transfer history is of runs in one city
    logged = [str(p) for p in (tmp_path / "run" / "logs").rglob("*.csv")]
    assert any("town_b" in p and "gain_share" in p for p in logged), logged  # each city's evaluation is logged
    # the generalist through transfer: a third town, never trained in, starts from it and fine-tunes
    use = small_config(max_episodes=40)
    use.city = city_arg_config(city_yaml(tmp_path, "town_c", 3))
    use.env, use.agent, use.radio.channel = copy.deepcopy(CROP), copy.deepcopy(CNN), "analytic"
    use.agent.learning_starts, use.agent.buffer_size, use.agent.n_steps = 200, 5000, 5
    use.strategy.name, use.library.path = "generalist", cfg.library.path
    r2 = run_experiment(use, tmp_path / "use")
    assert r2["source"]["kind"] == "generalist" and r2["source"]["held_out"] is True
    assert r2["source"]["train_cities"] == ["town_a", "town_b"]
    assert r2["finetune_dip"]["zero_shot_success"] is not None and r2["curve"][0]["episodes"] == 0
    zero = evaluate_zero_shot(entry, lib.load_weights(entry.id), use.city, radio=use.radio, eval_cfg=use.eval)
    assert zero["success_rate"] == r2["curve"][0]["success_rate"]  # the same frozen evaluation
    assert zero["gain_share"] == r2["curve"][0]["gain_share"]
    (hist,) = open_library(cfg.library.path).history()
    assert hist.target_city == "town_c" and hist.extra["source_kind"] == "generalist"


@pytest.mark.slow
def test_a_run_over_several_cities_resumes_and_refuses_other_cities(tmp_path):
    cfg = generalist_config(tmp_path, max_episodes=40)
    cfg.library.register = "none"
    first = Experiment(cfg, tmp_path / "run").run()
    again = generalist_config(tmp_path, max_episodes=80)
    again.library.register, again.resume = "none", True
    second = Experiment(again, tmp_path / "run").run()
    assert second["counters"]["episodes"] > first["counters"]["episodes"]
    assert second["curve"][: len(first["curve"])] == first["curve"]
    other = generalist_config(tmp_path, max_episodes=120)
    other.cities = other.cities[:1]
    other.library.register, other.resume = "none", True
    with pytest.raises(CheckpointError, match="cities"):
        Experiment(other, tmp_path / "run")


@pytest.mark.parametrize(
    "change, message",
    [
        (lambda c: setattr(c.env, "obs_mode", "patch"), "env.obs_mode=crop only"),
        (lambda c: c.cities.append("atlantis"), "unknown city 'atlantis'"),
        (lambda c: c.cities.append(c.cities[0]), "given more than once"),
        (lambda c: setattr(c.library, "register", "city"), "use library.register=generalist"),
        (lambda c: setattr(c.strategy, "name", "selection"), "picks a model by the run's one city"),
        (lambda c: c.cities.append("/nowhere/district.osm"), "no such file"),
    ],
)
def test_a_bad_run_over_several_cities_is_one_line(tmp_path, change, message):
    cfg = generalist_config(tmp_path)
    change(cfg)
    errors = cfg.range_errors()
    assert any(message in e for e in errors), errors
    assert all("\n" not in e for e in errors)


def test_register_generalist_needs_several_cities():
    cfg = small_config()
    cfg.library.register = "generalist"
    assert any("give cities=[...]" in e for e in cfg.range_errors())


def generalist_library(tmp_path, train_cities=("birmingham", "london")):
    lib = SQLiteLibrary(tmp_path / "lib")
    cnn = make_agent(CNN, CROP, move_spec())
    entry = library_entry(train_cities[0], cnn.network_signature())
    entry.city, entry.kind = "generalist", "generalist"
    entry.features = mean_features([PAPER_CITIES[c] for c in train_cities]).as_dict()
    entry.extra = {"train_cities": list(train_cities)}
    lib.add(entry, cnn.network_weights())
    return lib, cnn


def generalist_run(city: str):
    cfg = small_config()
    cfg.env, cfg.agent = copy.deepcopy(CROP), copy.deepcopy(CNN)
    cfg.city.name = city
    cfg.strategy.name = "generalist"
    return cfg


def test_the_generalist_strategy_starts_from_a_generalist_that_never_saw_the_city(tmp_path):
    lib, cnn = generalist_library(tmp_path)
    start = resolve_start(generalist_run("york"), PAPER_CITIES["york"], lib)
    assert start.entry.kind == "generalist" and start.decision == {
        "train_cities": ["birmingham", "london"],
        "held_out": True,
    }
    assert all(torch.equal(start.weights[k], v) for k, v in cnn.network_weights().items())
    # a city it trained in: refused, unless asked for (and then the result says it is not held out)
    with pytest.raises(LibraryMissing, match="all trained in london .*generalist_pick=any"):
        resolve_start(generalist_run("london"), PAPER_CITIES["london"], lib)
    cfg = generalist_run("london")
    cfg.strategy.generalist_pick = "any"
    assert resolve_start(cfg, PAPER_CITIES["london"], lib).decision["held_out"] is False
    # a generalist forced by its id says the same
    forced = generalist_run("york")
    forced.source_id = start.entry.id
    assert resolve_start(forced, PAPER_CITIES["york"], lib).decision == {
        "forced_source_id": start.entry.id,
        "train_cities": ["birmingham", "london"],
        "held_out": True,
    }


def test_the_generalist_strategy_never_hands_weights_to_another_architecture(tmp_path):
    lib, _ = generalist_library(tmp_path)
    cfg = generalist_run("york")
    cfg.agent = AgentConfig()  # an MLP
    with pytest.raises(LibraryMissing, match="another architecture") as err:
        resolve_start(cfg, PAPER_CITIES["york"], lib)
    assert "\n" not in str(err.value)
    # a generalist is never a city model: selection and M_G do not see it
    assert lib.similarity_entries() == [] and lib.fallback() is None
    empty = SQLiteLibrary(tmp_path / "empty")
    empty.add(library_entry("london", make_agent(CNN, CROP, move_spec()).network_signature()), _weights())
    with pytest.raises(LibraryMissing, match="has no generalist"):
        resolve_start(generalist_run("york"), PAPER_CITIES["york"], empty)


def _weights():
    return make_agent(CNN, CROP, move_spec()).network_weights()


def test_hydra_composes_the_generalist_strategy_and_its_training():
    register_configs()
    with initialize_config_dir(str(CONF_DIR), version_base="1.3"):
        use = compose("config", ["+strategy=generalist", "city=florence"])
        train = compose("config", ["+strategy=scratch", "+experiment=generalist"])
    # on the twin task (the default) the generalist is a mapping learner over the crop, fine-tuned by
    # one of the city it flies (the patch: it observes its position there); the oracle's (vin) by name
    assert use.env.obs_mode == "patch" and use.agent.algorithm == "mapping" and use.env.prior == "analytic"
    assert train.env.obs_mode == "crop" and train.agent.algorithm == "mapping" and train.env.measurements == 4
    assert (train.env.crop_cells, train.env.crop_cell_m, train.env.crop_coarse_m) == (15, 20.0, 0.0)
    assert use.strategy.name == "generalist" and list(use.cities) == []
    assert list(train.cities) == ["birmingham", "manchester", "london", "rosslyn"]
    assert train.library.register == "generalist"


def test_results_of_a_run_over_several_cities_are_plain_json(tmp_path):
    cfg = generalist_config(tmp_path, max_episodes=20)
    cfg.library.register, cfg.library.history = "none", False
    Experiment(cfg, tmp_path / "run").run()
    r = json.loads((tmp_path / "run" / "results.json").read_text())
    assert r["cities"]["town_a"]["radio_map"]["channel_model"] and r["cities"]["town_b"]["map_gap"] >= 1


def test_a_list_of_cities_on_the_command_line_is_a_run_over_several():
    from uav_tl.train import normalise_argv

    argv = ["strategy=scratch", "+experiment=generalist", "city=[york,ottawa]", "city=york"]
    assert normalise_argv(argv) == ["+strategy=scratch", "+experiment=generalist", "cities=[york,ottawa]", "city=york"]


@pytest.mark.slow
def test_build_library_trains_a_generalist_once_per_seed(tmp_path):
    """``build_library --generalist`` over a built-in city and an OSM file: registered, reported,
    skipped when run again."""
    import subprocess
    import sys
    from pathlib import Path

    extract = Path(__file__).parent / "data" / "munich-small.osm"
    lib = tmp_path / "lib"
    tiny = ["radio=analytic", "train.max_episodes=30", "train.num_envs=16", "agent.learning_starts=200"]
    tiny += ["agent.buffer_size=5000", "eval.n_pairs=8", "eval.every_episodes=20", "env.crop_cells=7"]
    tiny += ["agent.channels=[4,8]", "agent.hidden=[32]"]
    args = [sys.executable, "-m", "uav_tl.build_library", "kirchberg_osm", str(extract), "--generalist"]
    args += ["--library", str(lib), "--progress-every", "0.01", "--", *tiny]
    out = subprocess.run(args, capture_output=True, text=True, cwd=tmp_path, timeout=600)
    assert out.returncode == 0, out.stdout[-3000:] + out.stderr[-3000:]
    assert "1 generalist run(s) over kirchberg_osm, munich_small to train" in out.stdout
    assert "[build_library] generalist seed 0: registered;" in out.stdout
    assert "[kirchberg_osm+munich_small seed 0]" in out.stdout  # its progress lines
    (entry,) = open_library(lib).list(kind="generalist")
    assert entry.extra["train_cities"] == ["kirchberg_osm", "munich_small"]
    again = subprocess.run(args, capture_output=True, text=True, cwd=tmp_path, timeout=600)
    assert again.returncode == 0 and "0 generalist run(s)" in again.stdout and "1 already there" in again.stdout
