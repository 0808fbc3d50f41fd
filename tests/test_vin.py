"""The planning Q-network (``agent=vin``): value iteration over the crop with a learned cost.

What it must do: plan the same values with and without gradient, send the gradient along the
planned route only, pick a detour when the map makes one pay, and with the world's own costs (the
crop planner) meet the criterion on a real map; and go through training, the library's signatures,
federated averaging and the dispatch check like the other networks."""

import hashlib
import math

import pytest
import safetensors.torch
import torch
from torchrl.modules import QValueActor

from uav_tl.agent import (
    AgentConfig,
    SignatureError,
    ValueIterationQNetwork,
    build_network,
    canonical_signature,
    crop_planner,
    describe_signature,
    make_agent,
    network_signature_for,
)
from uav_tl.cities.catalog import CityConfig
from uav_tl.continual import CLConfig, ContinualLearner
from uav_tl.env import WorldConfig, move_spec
from uav_tl.env.dynamics import CROP_SCALARS, OBS_SCALE_M
from uav_tl.oran.deploy import verify_weights
from uav_tl.radio import city_map_for
from uav_tl.training import EvalConfig
from uav_tl.training.evaluation import Evaluator

K = 15
CROP = WorldConfig(obs_mode="crop", crop_cells=K, crop_cell_m=20.0)  # env=crop: one point per move
VIN = AgentConfig(network="vin", channels=[8], hidden=[16], plan_iterations=30)
DIM = CROP_SCALARS + 2 * K * K
N, S, E, W = range(4)  # MOVES


def observation(psi: torch.Tensor, target_points: tuple[float, float], off_map: torch.Tensor | None = None):
    """One crop observation: psi [K, K] (rows south to north), the target ``(east, north)`` points away."""
    off = torch.tensor(target_points) * CROP.crop_cell_m
    mask = torch.zeros(K, K) if off_map is None else off_map.float()
    scalars = torch.cat([off / OBS_SCALE_M, torch.tanh(off / 100.0), torch.tanh(off / CROP.step_length)])
    return torch.cat([scalars, psi.where(mask == 0, torch.ones(())).reshape(-1), mask.reshape(-1)])[None]


def test_the_vin_signature_round_trips_and_refuses_what_it_cannot_plan_on():
    sig = network_signature_for(VIN, CROP)
    assert sig == {
        "kind": "vin",
        "obs_dim": DIM,
        "patch_size": K,
        "channels": [8],
        "hidden": [16],
        "iterations": 30,
        "cell_m": 20.0,
        "n_actions": 4,
    }
    assert build_network(sig).signature() == sig and canonical_signature(sig) == sig
    assert describe_signature(sig) == "vin 456 (15x15 crop, cost channels [8], 30 iterations) -> 4"
    with pytest.raises(SignatureError, match="set env=crop"):
        network_signature_for(VIN, WorldConfig())  # the 5 x 5 patch
    with pytest.raises(SignatureError, match="set env=crop"):
        network_signature_for(VIN, WorldConfig(obs_mode="crop", crop_cells=K, crop_cell_m=20.0, crop_coarse_m=80.0))
    with pytest.raises(SignatureError, match=r"env.crop_cell_m \(10 m\) must equal the step length"):
        network_signature_for(VIN, WorldConfig(obs_mode="crop", crop_cells=K, crop_cell_m=10.0))
    with pytest.raises(SignatureError, match="cell_m must be a positive number"):
        build_network({**sig, "cell_m": "20"})
    with pytest.raises(SignatureError, match="must have exactly the keys"):
        build_network({k: v for k, v in sig.items() if k != "iterations"})


def test_the_planned_values_are_the_same_with_and_without_gradient_and_the_gradient_follows_the_route():
    torch.manual_seed(0)
    net = build_network(network_signature_for(VIN, CROP))
    obs = torch.rand(64, DIM)
    obs[:, :2] = (torch.rand(64, 2) - 0.5) * 1.2  # targets within and beyond the crop
    obs[:, CROP_SCALARS + K * K :] = (torch.rand(64, K * K) < 0.1).float()  # some points off the map
    obs[:, CROP_SCALARS + K * K + (K // 2) * K + K // 2] = 0.0  # the UAV's own point is on it
    with torch.no_grad():
        q_plain = net(obs)
    q = net(obs)
    assert q.shape == (64, 4) and torch.allclose(q, q_plain, atol=1e-4)

    # a clear crop, the target 5 points north: the route is the 5 points north of the UAV (the
    # last one within one move of the target ends it); the gradient reaches those costs only
    h = K // 2
    psi = torch.zeros(K, K)
    cost = torch.ones(1, K, K, requires_grad=True)  # every point costs 1: these stand for the learned costs
    net.trunk["cost"].register_forward_hook(lambda module, args, out: cost.expand_as(out) * 1.0)
    q = net(observation(psi, (0.0, 6.0)))
    (g,) = torch.autograd.grad(q[0, N], cost)
    route = g[0].nonzero().tolist()
    assert route == [[h + i, h] for i in range(1, 6)], route
    assert torch.all(g[0][g[0] != 0] == -net.log_kappa.exp().detach())


def test_the_crop_planner_flies_round_outage_when_that_pays_and_straight_when_not():
    planner = crop_planner(CROP)
    h = K // 2
    clear = torch.zeros(K, K)
    assert planner(observation(clear, (0.0, 5.0))).argmax(-1).item() == N
    assert planner(observation(clear, (-5.0, 0.0))).argmax(-1).item() == W
    # a wall of outage 3 points thick across the way north, open 2 points east of the UAV
    wall = clear.clone()
    wall[h + 2 : h + 5, :] = 1.0
    wall[h + 2 : h + 5, h + 2] = 0.0
    assert planner(observation(wall, (0.0, 6.0))).argmax(-1).item() in (N, E)  # towards the gap
    ahead = planner(observation(wall, (0.0, 6.0)))[0]
    assert ahead[E] == pytest.approx(ahead[N])  # both start a route of the same cost through the gap
    assert ahead[W] < ahead[N] and ahead[S] < ahead[N]
    # a thin wall (one point, cost 6): crossing it (5 extra) beats the detour (4 extra moves)?
    # no: 4 < 5, so the detour still wins; with the gap 4 points away (8 extra moves) it is crossed
    thin = clear.clone()
    thin[h + 2, :] = 1.0
    thin[h + 2, h + 4] = 0.0
    assert planner(observation(thin, (0.0, 6.0))).argmax(-1).item() == N
    # the map's edge: points off the map are never entered, the fence's stay is never chosen
    edge = torch.zeros(K, K, dtype=torch.bool)
    edge[:, h + 1 :] = True  # everything east of the UAV is off the map
    assert planner(observation(clear, (3.0, 6.0), off_map=edge)).argmax(-1).item() == N


def test_the_crop_planner_meets_the_criterion_on_a_real_map():
    """What the crop shows is enough to pass: the reference a learned crop policy is held to
    (the map-blind policies all fail on this city: benchmarks/results/map_blind.json)."""
    cm = city_map_for(CityConfig(name="york", source="builtin"))
    ev = Evaluator(cm.radio_map, CROP, cm.launch_area, cm.target_area, EvalConfig())
    m = ev.evaluate(QValueActor(crop_planner(CROP), in_keys=["observation"], spec=move_spec()))
    assert ev.meets_criterion(m) and m["success_rate"] == 1.0 and m["gain_share"] > 0.75


def test_a_vin_learns_and_goes_through_the_dispatch_check_and_federated_averaging():
    from uav_tl.env import Area, UAVWorld
    from uav_tl.radio import procedural_radio_map

    env = UAVWorld(procedural_radio_map(), CROP, Area(150, 150, 200, 200), Area(700, 380, 400, 400), num_envs=8)
    cfg = AgentConfig(network="vin", channels=[8], hidden=[16], learning_starts=64, batch_size=16, n_steps=1)
    agent = make_agent(cfg, CROP, env.action_spec_unbatched)
    before = {k: v.clone() for k, v in agent.network_weights().items()}
    losses = agent.learn(env.rollout(20, agent.policy, break_when_any_done=False), frames_per_update=16)
    assert len(losses) >= 3 and all(math.isfinite(float(x)) for x in losses)
    after = agent.network_weights()
    assert any(not torch.equal(before[k], after[k]) for k in before if k.startswith("trunk.cost"))
    data = safetensors.torch.save(after)
    msg = verify_weights(data, hashlib.sha256(data).hexdigest(), agent.network_signature())
    assert msg.startswith("verified") and "vin" in msg

    torch.manual_seed(0)
    mg = make_agent(VIN, CROP, move_spec()).network_weights()
    cl = CLConfig(rounds=1, local_episodes=1, eval_every=1, num_envs=4, learning_starts=32, frames_per_env=8)
    learner = ContinualLearner(
        cl,
        city_map_for(CityConfig(name="rosslyn", source="builtin")),
        city_map_for(CityConfig(name="beijing", source="builtin")),
        0.5,
        mg,
        env_cfg=CROP,
        agent_cfg=VIN,
        eval_cfg=EvalConfig(n_pairs=4),
    )
    out = learner.run()
    assert set(out["weights"]) == set(mg) and learner.mg.agent.network_signature()["kind"] == "vin"
    assert any(not torch.equal(out["weights"][k], mg[k]) for k in mg)


def test_the_generalist_experiment_plans():
    from uav_tl.config import compose_experiment

    cfg = compose_experiment(["+strategy=scratch", "+experiment=generalist_oracle"])
    assert cfg.agent.network == "vin" and cfg.env.obs_mode == "crop"
    assert isinstance(build_network(network_signature_for(cfg.agent, cfg.env)), ValueIterationQNetwork)


def test_a_vin_run_checkpoints_and_resumes(tmp_path):
    """The loss's parameter snapshot (TorchRL's from_module) holds every tensor of the network: a
    resumed run loads them all back (the network keeps no tensors outside its state dict)."""
    from conftest import small_config

    from uav_tl.reproduce.figures import load_policy
    from uav_tl.training import Experiment

    cfg = small_config(max_episodes=30)
    cfg.env, cfg.agent.network, cfg.agent.channels, cfg.agent.hidden = CROP, "vin", [4], [8]
    run = tmp_path / "run"
    r = Experiment(cfg, run).run()
    assert r["counters"]["updates"] > 0
    assert torch.load(run / "checkpoint.pt", weights_only=True)["agent"]["network"]["kind"] == "vin"
    cfg.train.max_episodes, cfg.resume = 60, True
    r2 = Experiment(cfg, run).run()
    assert r2["counters"]["episodes"] > r["counters"]["episodes"]
    assert load_policy(run)[0].agent.network == "vin"
