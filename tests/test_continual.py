"""Continual learning of M_G: aggregation maths, weights from similarity, the round schedule,
versions with lineage in the library, and resume."""

import re
from pathlib import Path

import pytest
import torch
from torchrl.data import OneHot

from uav_tl.agent import AgentConfig, DDQNAgent
from uav_tl.cities import PAPER_CITIES
from uav_tl.cities.catalog import CityConfig
from uav_tl.continual import AggregationError, CLConfig, ContinualLearner, aggregate, aggregation_weights
from uav_tl.continual.rapp import update_fallback
from uav_tl.env import WorldConfig
from uav_tl.env.dynamics import obs_dim
from uav_tl.library import ModelEntry, SQLiteLibrary
from uav_tl.radio import city_map_for
from uav_tl.training import EvalConfig

OBS = obs_dim(WorldConfig().obs_mode, WorldConfig().patch_size)  # the default observation
NETWORK = {"obs_dim": OBS, "hidden": [128, 128], "n_actions": 4}  # what the library checks the weights against
TINY = CLConfig(
    rounds=2, local_episodes=2, eval_every=1, num_envs=8, learning_starts=64, frames_per_env=8, frames_per_update=64
)
EVAL = EvalConfig(n_pairs=8)


def weights(seed=0):
    torch.manual_seed(seed)
    return DDQNAgent(AgentConfig(), OBS, OneHot(4)).network_weights()


def test_aggregation_maths_on_hand_made_state_dicts():
    a = {"w": torch.tensor([[1.0, 2.0]]), "b": torch.tensor([0.0])}
    b = {"w": torch.tensor([[3.0, 6.0]]), "b": torch.tensor([4.0])}
    out = aggregate(a, b, 0.75, 0.25)
    assert torch.allclose(out["w"], torch.tensor([[1.5, 3.0]])) and torch.allclose(out["b"], torch.tensor([1.0]))
    with pytest.raises(AggregationError, match="differ in shape at w"):
        aggregate(a, {"w": torch.zeros(2, 2), "b": torch.zeros(1)}, 0.5, 0.5)
    with pytest.raises(AggregationError, match="differ in their layers"):
        aggregate(a, {"w": a["w"]}, 0.5, 0.5)
    with pytest.raises(AggregationError, match="sum to 1"):
        aggregate(a, b, 0.5, 0.6)


def test_weights_from_similarity():
    assert aggregation_weights(1.0) == (0.5, 0.5)
    assert aggregation_weights(0.0) == (0.0, 1.0)
    w0, w_new = aggregation_weights(0.6)
    assert w0 == pytest.approx(0.6 / 1.6) and w_new == pytest.approx(1 / 1.6)
    assert aggregation_weights(0.3, "equal") == (0.5, 0.5) and aggregation_weights(0.3, "none") == (1.0, 0.0)
    for bad in (-0.1, 1.2, float("nan")):
        with pytest.raises(AggregationError, match=r"similarity must lie in \[0, 1\]"):
            aggregation_weights(bad)


def maps():
    return city_map_for(CityConfig(name="rosslyn", source="builtin")), city_map_for(
        CityConfig(name="beijing", source="builtin")
    )


@pytest.mark.slow
def test_round_schedule(monkeypatch):
    mg_map, new_map = maps()
    cl = CLConfig(**{**TINY.__dict__, "rounds": 6, "aggregate_every": 2, "eval_every": 3, "local_episodes": 1})
    learner = ContinualLearner(cl, mg_map, new_map, 0.5, weights(0), weights(1), eval_cfg=EVAL)
    merged_at = []
    real = learner.aggregate_now
    monkeypatch.setattr(learner, "aggregate_now", lambda: (merged_at.append(learner.round), real()))
    out = learner.run()
    assert merged_at == [2, 4, 6]
    assert [p["round"] for p in out["log"]] == [0, 3, 6]
    # right after an aggregation both clients hold the same model
    assert all(torch.equal(v, learner.new.agent.network_weights()[k]) for k, v in out["weights"].items())


@pytest.mark.slow
def test_resume_continues_from_the_last_checkpoint(tmp_path):
    mg_map, new_map = maps()
    cl = CLConfig(**{**TINY.__dict__, "checkpoint_every_rounds": 1})
    first = ContinualLearner(cl, mg_map, new_map, 0.5, weights(0), eval_cfg=EVAL, run_dir=tmp_path).run()
    assert first["rounds"] == 2 and (tmp_path / "cl_checkpoint.pt").exists()
    more = CLConfig(**{**cl.__dict__, "rounds": 3})
    again = ContinualLearner(more, mg_map, new_map, 0.5, weights(0), eval_cfg=EVAL, run_dir=tmp_path)
    assert again.round == 2
    out = again.run()
    assert out["rounds"] == 3 and [p["round"] for p in out["log"]] == [0, 1, 2, 3]


def test_a_continual_checkpoint_missing_a_part_is_one_line(tmp_path):
    """A CL checkpoint is checked against its own layout (not a training run's), in one line."""
    from uav_tl.training.checkpoint import CheckpointError

    mg_map, new_map = maps()
    cl = CLConfig(**{**TINY.__dict__, "checkpoint_every_rounds": 1})
    ContinualLearner(cl, mg_map, new_map, 0.5, weights(0), eval_cfg=EVAL, run_dir=tmp_path).run()
    path = tmp_path / "cl_checkpoint.pt"
    state = torch.load(path, weights_only=True)
    del state["log"]
    torch.save(state, path)
    with pytest.raises(CheckpointError, match="cannot be resumed: log is missing$"):
        ContinualLearner(cl, mg_map, new_map, 0.5, weights(0), eval_cfg=EVAL, run_dir=tmp_path)


@pytest.mark.slow
def test_versions_and_lineage_in_the_library(tmp_path):
    lib = SQLiteLibrary(tmp_path / "lib")
    mg0 = lib.add(
        ModelEntry(city="rosslyn", kind="fallback", features=PAPER_CITIES["rosslyn"].as_dict(), network=NETWORK),
        weights(0),
    )
    lib.add(
        ModelEntry(
            city="beijing",
            kind="city",
            features=PAPER_CITIES["beijing"].as_dict(),
            t_adapt_episodes=500,
            network=NETWORK,
        ),
        weights(5),
    )
    mg1 = update_fallback("beijing", cl=TINY, library=lib, eval_cfg=EVAL)
    assert (mg1.version, mg1.parent_id, mg1.extra["folded"]) == (2, mg0.id, ["beijing"])
    assert 0 <= mg1.extra["similarity"] <= 1 and mg1.extra["w0"] == pytest.approx(
        mg1.extra["similarity"] / (mg1.extra["similarity"] + 1)
    )
    mg2 = update_fallback("york", cl=TINY, library=lib, eval_cfg=EVAL)
    assert (mg2.version, mg2.parent_id, mg2.extra["folded"]) == (3, mg1.id, ["beijing", "york"])
    assert "beijing" in mg2.extra["log"][-1]  # earlier cities evaluated: forgetting
    assert lib.fallback().id == mg2.id and set(lib.load_weights(mg0.id)) == set(lib.load_weights(mg2.id))


@pytest.mark.slow
def test_command_line_and_missing_mg(tmp_path):
    import subprocess
    import sys

    cmd = [
        sys.executable,
        "-m",
        "uav_tl.continual",
        "new_city=beijing",
        f"library_path={tmp_path / 'lib'}",
        f"hydra.run.dir={tmp_path / 'run'}",
    ]
    out = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert out.returncode != 0 and "needs the fallback model M_G" in out.stderr and "Traceback" not in out.stderr
    lib = SQLiteLibrary(tmp_path / "lib")
    lib.add(
        ModelEntry(city="rosslyn", kind="fallback", features=PAPER_CITIES["rosslyn"].as_dict(), network=NETWORK),
        weights(0),
    )
    tiny = [
        f"cl.{k}={v}"
        for k, v in TINY.__dict__.items()
        if k in ("rounds", "local_episodes", "eval_every", "num_envs", "learning_starts", "frames_per_env")
    ]
    out = subprocess.run(cmd + tiny, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    assert "M_G v2 (+beijing" in out.stdout and lib.fallback().version == 2


def test_one_training_step_for_every_trainer():
    """A training run and a federated client train through the same step (TrainingLoop): nowhere else
    does the package iterate a collector, feed the agent's replay buffer or call its episode schedule."""
    root = Path(__file__).resolve().parents[1] / "uav_tl"
    feeds = r"(?<!def )\b(?:\w+\.)*(?:agent\.learn|on_episodes)\("  # the agent fed a batch, or its schedule run
    step = re.compile(feeds + r"|iter\([\w.]*collector\)|in [\w.]*collector:")  # a collector iterated
    where = {
        str(f.relative_to(root))
        for f in root.rglob("*.py")
        for line in f.read_text().splitlines()
        if step.search(line) and not line.lstrip().startswith("#")
    }
    assert where == {"training/factory.py"}, where
    users = {str(f.relative_to(root)) for f in root.rglob("*.py") if "TrainingLoop(" in f.read_text()}
    assert users == {"training/experiment.py", "continual/fedavg.py"}, users
