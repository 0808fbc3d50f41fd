"""The agent seam, proved with a second Q-network: the CNN over the map patch goes through training,
checkpoints and resume, the library (an architecture filter on every start), transfer, federated
averaging, the figures' policy loader and the O-RAN dispatch check, exactly as the MLP does."""

import hashlib
import json

import pytest
import safetensors.torch
import torch
from conftest import library_entry, small_config

from uav_tl.agent import (
    NETWORKS,
    Agent,
    AgentConfig,
    PatchCnnQNetwork,
    SignatureError,
    build_network,
    canonical_signature,
    describe_signature,
    make_agent,
    network_signature_for,
)
from uav_tl.cities import PAPER_CITIES
from uav_tl.cities.catalog import CityConfig
from uav_tl.continual import CLConfig, ContinualLearner
from uav_tl.env import WorldConfig, move_spec
from uav_tl.library import LibraryMissing, SQLiteLibrary
from uav_tl.oran.deploy import verify_weights
from uav_tl.radio import city_map_for
from uav_tl.registry import UnknownName
from uav_tl.reproduce.figures import load_policy
from uav_tl.training import CheckpointError, EvalConfig, Experiment
from uav_tl.transfer import resolve_start

CNN = AgentConfig(network="cnn", channels=[4, 8], hidden=[32])
PATCH = WorldConfig()  # the default task observes a 5 x 5 patch


def cnn_config(**train):
    cfg = small_config(**train)
    cfg.env = WorldConfig()  # obs_mode=patch
    cfg.agent.network, cfg.agent.channels, cfg.agent.hidden = "cnn", [4, 8], [32]
    return cfg


def test_the_cnn_reads_the_patch_as_an_image():
    net = PatchCnnQNetwork(33, 4, patch_size=5, channels=[4, 8], hidden=[32])
    obs = torch.zeros(6, 33)
    base = net(obs)
    assert base.shape == (6, 4) and net(torch.zeros(2, 3, 33)).shape == (2, 3, 4)
    patched = obs.clone()
    patched[:, 8 + 12] = 1.0  # the centre cell of the patch in outage
    assert not torch.allclose(net(patched), base)  # the convolutions see it
    sig = net.signature()
    assert sig["kind"] == "cnn" and build_network(sig).signature() == sig
    # the layout a library checks uploads against is the network's own
    assert {k: v.shape for k, v in build_network(sig).state_dict().items()} == {
        k: v.shape for k, v in net.state_dict().items()
    }


def test_signatures_name_their_problem_in_one_line():
    assert canonical_signature({"kind": "mlp", "obs_dim": 8, "hidden": [16], "n_actions": 4}) == {
        "obs_dim": 8,
        "hidden": [16],
        "n_actions": 4,
    }
    for bad, message in [
        ({"kind": "rnn", "obs_dim": 8}, r"unknown network kind 'rnn' \(available: mlp, cnn, vin, twin_correction\)"),
        ({"kind": "cnn", "obs_dim": 33, "hidden": [8], "n_actions": 4}, "must have exactly the keys"),
        ({"kind": "cnn", "obs_dim": 20, "patch_size": 5, "channels": [4], "hidden": [8], "n_actions": 4}, "obs_mode"),
    ]:
        with pytest.raises(SignatureError, match=message) as err:
            build_network(bad)
        assert "\n" not in str(err.value)
    with pytest.raises(SignatureError, match="env.obs_mode=patch"):
        network_signature_for(CNN, WorldConfig(obs_mode="relative"))
    with pytest.raises(UnknownName, match="unknown network 'transformer'"):
        NETWORKS.get("transformer")


def test_make_agent_builds_the_configured_network():
    for cfg in (AgentConfig(), CNN):
        agent = make_agent(cfg, PATCH, move_spec())
        assert isinstance(agent, Agent)
        assert agent.network_signature() == network_signature_for(cfg, PATCH)
        weights = agent.network_weights()
        agent.load_network(weights)  # its own weights fit
    mlp = make_agent(AgentConfig(), PATCH, move_spec())
    with pytest.raises(ValueError, match="does not fit this run's network cnn"):
        make_agent(CNN, PATCH, move_spec()).load_network(mlp.network_weights(), source="an MLP")


@pytest.mark.slow
def test_a_cnn_run_trains_checkpoints_resumes_and_loads_for_the_figures(tmp_path):
    cfg = cnn_config(max_episodes=40)
    run = tmp_path / "run"
    r = Experiment(cfg, run).run()
    assert r["counters"]["updates"] > 0 and r["curve"]
    state = torch.load(run / "checkpoint.pt", weights_only=True)
    assert state["agent"]["network"]["kind"] == "cnn"
    # a run with the other network refuses the checkpoint, in one line naming both
    other = small_config(max_episodes=80)
    other.env = WorldConfig()
    other.resume = True
    with pytest.raises(CheckpointError, match=r"holds a network cnn .* this run builds mlp"):
        Experiment(other, run)
    # resuming with the same settings and a larger budget continues the CNN
    again = cnn_config(max_episodes=80)
    again.resume = True
    r2 = Experiment(again, run).run()
    assert r2["counters"]["episodes"] > r["counters"]["episodes"]
    loaded_cfg, actor = load_policy(run)
    assert loaded_cfg.agent.network == "cnn"
    assert json.loads((run / "config.json").read_text())["agent"]["network"] == "cnn"


def test_the_library_never_hands_weights_to_another_architecture(tmp_path):
    lib = SQLiteLibrary(tmp_path / "lib")
    mlp = make_agent(AgentConfig(), PATCH, move_spec())
    cnn = make_agent(CNN, PATCH, move_spec())
    for city in ("birmingham", "london"):  # the most similar cities to york hold MLPs only
        lib.add(library_entry(city, mlp.network_signature()), mlp.network_weights())
    lib.add(library_entry("rosslyn", cnn.network_signature()), cnn.network_weights())
    cfg = small_config()
    cfg.env, cfg.agent = WorldConfig(), CNN
    cfg.city.name = "york"
    cfg.strategy.name, cfg.strategy.tau = "selection", 0.0
    start = resolve_start(cfg, PAPER_CITIES["york"], lib)
    assert start.entry.city == "rosslyn" and set(start.decision["scores"]) == {"rosslyn"}
    assert set(start.weights) == set(cnn.network_weights())
    cfg.agent = AgentConfig()
    assert resolve_start(cfg, PAPER_CITIES["york"], lib).entry.city in ("birmingham", "london")
    # nothing of the run's network: one line that says why
    cfg.agent = AgentConfig(network="cnn", channels=[2], hidden=[8])
    with pytest.raises(LibraryMissing, match="another architecture") as err:
        cfg.strategy.name = "naive"
        resolve_start(cfg, PAPER_CITIES["york"], lib)
    assert "\n" not in str(err.value)
    cfg.source = "rosslyn"
    with pytest.raises(LibraryMissing, match="no library model for that city"):
        resolve_start(cfg, PAPER_CITIES["york"], lib)


@pytest.mark.parametrize("observation", ["patch", "crop"])
def test_federated_averaging_of_cnn_clients(observation):
    """FedAvg over a CNN's parameters: the patch CNN and the generalist's crop CNN."""
    world = PATCH if observation == "patch" else WorldConfig(obs_mode="crop", crop_cells=7, crop_cell_m=20.0)
    mg_city = city_map_for(CityConfig(name="rosslyn", source="builtin"))
    new_city = city_map_for(CityConfig(name="beijing", source="builtin"))
    torch.manual_seed(0)
    mg = make_agent(CNN, world, move_spec()).network_weights()
    cl = CLConfig(rounds=1, local_episodes=1, eval_every=1, num_envs=4, learning_starts=32, frames_per_env=8)
    learner = ContinualLearner(
        cl, mg_city, new_city, 0.5, mg, env_cfg=world, agent_cfg=CNN, eval_cfg=EvalConfig(n_pairs=4)
    )
    out = learner.run()
    assert set(out["weights"]) == set(mg) and learner.mg.agent.network_signature()["kind"] == "cnn"
    assert learner.mg.agent.network_signature().get("in_channels") == (2 if observation == "crop" else None)
    assert any(not torch.equal(out["weights"][k], mg[k]) for k in mg)


def test_the_dispatch_check_loads_a_cnn():
    agent = make_agent(CNN, PATCH, move_spec())
    data = safetensors.torch.save(agent.network_weights())
    msg = verify_weights(data, hashlib.sha256(data).hexdigest(), agent.network_signature())
    assert msg.startswith("verified") and "cnn" in msg


CROP = WorldConfig(obs_mode="crop", crop_cells=15)  # a 15 x 15 crop (2 channels) keeps the test quick


def test_a_crop_cnn_reads_two_strided_channels_trains_and_round_trips_its_signature():
    from uav_tl.env import Area, UAVWorld
    from uav_tl.radio import procedural_radio_map

    dim = 6 + 2 * 15 * 15
    sig = network_signature_for(CNN, CROP)
    assert sig == {
        "kind": "cnn",
        "obs_dim": dim,
        "patch_size": 15,
        "channels": [4, 8],
        "hidden": [32],
        "n_actions": 4,
        "in_channels": 2,
    }
    net = build_network(sig)
    assert net.signature() == sig and canonical_signature(sig) == sig
    assert "15x15 crop of 2 channels" in describe_signature(sig)
    # the patch signature is what it always was (no in_channels key)
    assert "in_channels" not in network_signature_for(CNN, PATCH)
    obs = torch.zeros(3, dim)
    base = net(obs)
    masked = obs.clone()
    masked[:, 6 + 15 * 15 :] = 1.0  # the off-map channel
    assert not torch.allclose(net(masked), base)
    # strided: 15 -> 8 -> 4, so the MLP sees 8 channels x 4 x 4 and the 6 scalars
    assert net.trunk.mlp[0].in_features == 8 * 4 * 4 + 6

    env = UAVWorld(procedural_radio_map(), CROP, Area(150, 150, 200, 200), Area(700, 380, 400, 400), num_envs=8)
    cfg = AgentConfig(network="cnn", channels=[4, 8], hidden=[32], learning_starts=64, batch_size=16, n_steps=1)
    agent = make_agent(cfg, CROP, env.action_spec_unbatched)
    assert agent.network_signature() == sig
    before = {k: v.clone() for k, v in agent.network_weights().items()}
    losses = agent.learn(env.rollout(20, agent.policy, break_when_any_done=False), frames_per_update=16)
    assert len(losses) >= 3 and all(map(torch.isfinite, map(torch.as_tensor, losses)))
    after = agent.network_weights()
    assert any(not torch.equal(before[k], after[k]) for k in before)
    agent.load_network(after)  # its weights fit a network built again from its signature
    with pytest.raises(ValueError):
        make_agent(CNN, PATCH, move_spec()).load_network(after, source="a crop CNN")
