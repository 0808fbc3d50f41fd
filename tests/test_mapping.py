"""The model-based per-city learner of the twin task (``agent.algorithm=mapping``): what it believes
of the map, that it learns the truth from its measurements only, that it plans exactly on what it
believes, that a checkpoint resumes it, and that it refuses what it cannot do in one line."""

import dataclasses
import json

import numpy as np
import pytest
import torch
from conftest import exit_message, make_map, small_config
from tensordict import TensorDict

import uav_tl.train
from uav_tl.agent import make_agent
from uav_tl.agent.config import AgentConfig, mapping_agent
from uav_tl.agent.mapping import MapEstimate
from uav_tl.env import UAVWorld
from uav_tl.env import dynamics as dyn
from uav_tl.env.config import twin_world
from uav_tl.env.planner import OptimalPlanner
from uav_tl.radio import RadioConfig, city_map_for
from uav_tl.training import Experiment
from uav_tl.training.evaluation import EvalConfig, Evaluator


def test_a_measured_cell_holds_its_measurement_and_corrects_the_prior_around_it():
    prior = np.full((21, 21), 0.2)
    est = MapEstimate(prior, cell_m=5.0, length_m=10.0, optimism=0.0, shrink=0.5)
    np.testing.assert_allclose(est.psi(), 0.2)
    assert est.add(np.array([10 * 21 + 10]), np.array([0.9])) == 1
    psi = est.psi().reshape(21, 21)
    assert psi[10, 10] == pytest.approx(0.9)  # measured: its value, whatever the prior says
    # a neighbour 5 m away moves most of the way (weight exp(-1/8) against shrink 0.5), one 50 m away not at all
    assert psi[10, 11] == pytest.approx(0.2 + 0.7 * np.exp(-1 / 8) / (0.5 + np.exp(-1 / 8)), rel=1e-3)
    assert psi[10, 0] == pytest.approx(0.2, abs=1e-4)
    assert est.add(np.array([10 * 21 + 10]), np.array([0.1])) == 0  # a cell is measured once: the map is static
    assert est.psi()[10 * 21 + 10] == pytest.approx(0.9)


def test_optimism_prices_the_unmeasured_cheaper_and_fades_where_measurements_accumulate():
    prior = np.full((21, 21), 0.5)
    est = MapEstimate(prior, cell_m=5.0, length_m=0.0, optimism=0.3, shrink=0.5)
    np.testing.assert_allclose(est.psi(), 0.2)  # no measurement anywhere: prior - optimism
    est.add(np.arange(21), np.full(21, 0.5))
    psi = est.psi()
    np.testing.assert_allclose(psi[:21], 0.5)  # measured
    np.testing.assert_allclose(psi[21:], 0.2)  # length 0: a measurement says nothing of its neighbours
    wide = MapEstimate(prior, cell_m=5.0, length_m=20.0, optimism=0.3, shrink=0.5)
    wide.add(np.arange(21), np.full(21, 0.5))
    row = wide.psi().reshape(21, 21)[:, 10]
    assert row[1] > row[5] > row[20] and row[20] == pytest.approx(0.2, abs=1e-3)  # less optimism near the measured


def test_a_planner_given_another_map_plans_exactly_as_one_built_on_it():
    rng = np.random.default_rng(0)
    a, b = make_map(rng.uniform(0, 1, (30, 40))), make_map(rng.uniform(0, 1, (30, 40)))
    planner = OptimalPlanner(a, 20.0, 5.0)
    planner.set_psi(b.psi)
    target = np.array([100.0, 75.0])
    np.testing.assert_allclose(planner.cost_to_go(target), OptimalPlanner(b, 20.0, 5.0).cost_to_go(target))
    with pytest.raises(ValueError, match="a map of 12 cells for a planner over 1200"):
        planner.set_psi(np.zeros(12))


@pytest.fixture(scope="module")
def twin_city():
    return city_map_for(small_config().city, RadioConfig(), prior="analytic")


def twin_run(tmp_path, **train):
    cfg = small_config(**train)
    cfg.env, cfg.agent = dataclasses.replace(twin_world(), explore_starts=0.0), mapping_agent()
    cfg.library.register, cfg.library.history = "none", False
    return cfg


def test_it_learns_the_truth_from_its_measurements_and_beats_planning_on_the_prior(tmp_path, twin_city):
    """Trained on the twin task of a small map, the learner's greedy policy captures more of the gain
    than it did before any flight (Dijkstra on the optimistic prior), and what it believes of every
    measured cell is the truth there, though nothing but its observations told it."""
    cfg = twin_run(tmp_path, max_episodes=300)
    cfg.eval.every_episodes = 100
    exp = Experiment(cfg, tmp_path / "run", city_map=twin_city)
    before = exp.evaluator.evaluate(exp.agent.greedy_actor)
    agent = exp.agent
    results = exp.run()
    est = agent.estimate
    assert est.known.sum() > 100
    np.testing.assert_allclose(est.measured[est.known], twin_city.radio_map.psi.reshape(-1)[est.known], atol=1e-6)
    after = results["final"]
    assert after["success_rate"] == 1.0
    assert after["gain_share"] > before["gain_share"] + 0.15, (before["gain_share"], after["gain_share"])
    assert results["counters"]["updates"] == 0  # no gradient steps: it learns a map, not weights


def test_a_resumed_learner_believes_and_flies_exactly_what_it_did(tmp_path, twin_city):
    cfg = twin_run(tmp_path, max_episodes=60)
    exp = Experiment(cfg, tmp_path / "a", city_map=twin_city)
    exp.run()
    state = json.loads(json.dumps({"measured": exp.agent.estimate.measured.tolist()}))
    cfg2 = dataclasses.replace(cfg, resume=True, train=dataclasses.replace(cfg.train, max_episodes=60))
    again = Experiment(cfg2, tmp_path / "a", city_map=twin_city)
    np.testing.assert_array_equal(again.agent.estimate.measured, np.array(state["measured"], dtype=np.float64))
    again.close()
    ev = Evaluator(
        twin_city.radio_map,
        cfg.env,
        twin_city.launch_area,
        twin_city.target_area,
        EvalConfig(n_pairs=16),
        prior_map=twin_city.prior,
    )
    assert ev.evaluate(again.agent.greedy_actor) == ev.evaluate(exp.agent.greedy_actor)


def test_it_refuses_what_it_cannot_do_in_one_line(twin_city):
    world = UAVWorld(
        twin_city.radio_map, twin_world(), twin_city.launch_area, twin_city.target_area, prior_map=twin_city.prior
    )
    spec = world.action_spec_unbatched
    with pytest.raises(ValueError, match="set env.measurements >= 1"):
        make_agent(
            mapping_agent(), dataclasses.replace(twin_world(), measurements=0), spec, observed_map=twin_city.prior
        )
    with pytest.raises(ValueError, match="needs the world it flies in"):
        make_agent(mapping_agent(), twin_world(), spec)
    agent = make_agent(mapping_agent(), twin_world(), spec, observed_map=twin_city.prior)
    for bad in ({}, {"weight": torch.zeros(5)}, {"0.weight": torch.zeros(4, 8)}):
        with pytest.raises(ValueError, match="M_G is not a twin correction model") as err:
            agent.load_network(bad, source="M_G")
        assert "\n" not in str(err.value)
    with pytest.raises(ValueError, match="NaN or inf"):
        agent.load_network({"weight": torch.full((21,), float("nan"))}, source="M_G")
    # before any flight its model is no correction at all
    assert torch.equal(agent.network_weights()["weight"], torch.zeros(21))
    with pytest.raises(ValueError, match="agent.network=twin_correction is the mapping learner's model"):
        make_agent(AgentConfig(network="twin_correction"), twin_world(), spec)


def test_its_policy_reads_only_position_target_and_measurements(twin_city):
    """The greedy route comes from the estimate alone: with a measured map equal to the truth it flies
    the truth's optimum; the exploring policy's random moves are TorchRL's EGreedyModule's."""
    world = UAVWorld(
        twin_city.radio_map,
        twin_world(),
        twin_city.launch_area,
        twin_city.target_area,
        num_envs=8,
        prior_map=twin_city.prior,
    )
    agent = make_agent(
        AgentConfig(algorithm="mapping", eps_init=0.0, eps_min=0.0),
        twin_world(),
        world.action_spec_unbatched,
        observed_map=twin_city.prior,
    )
    truth = twin_city.radio_map.psi.reshape(-1)
    agent.estimate.add(np.arange(truth.size), truth)
    opt = OptimalPlanner(twin_city.radio_map, world.cfg.step_length, world.cfg.reward.w_r)
    td = world.reset()
    tgt = td["target"][0].numpy().astype(np.float64)
    ctg = opt.cost_to_go(tgt)
    pos = td["position"][0].numpy().astype(np.float64)
    act = agent.greedy_actor(TensorDict(position=td["position"][:1], target=td["target"][:1], batch_size=[1]))["action"]
    nxt = pos + np.asarray(dyn.MOVES[int(act)]) * world.cfg.step_length
    cell = dyn.cell_index(np, opt.geo, nxt)
    here = dyn.cell_index(np, opt.geo, pos)
    assert ctg[here] == pytest.approx(1.0 + world.cfg.reward.w_r * truth[cell] + ctg[cell])
    assert agent.policy(td.clone())["action"].shape == (8,)
    assert torch.equal(agent.policy(td.clone())["action"], agent.greedy_actor(td.clone())["action"])  # eps 0


def test_over_several_cities_it_keeps_a_map_each_and_one_model_fitted_on_all(tmp_path):
    """A generalist of the twin task: one learner over two cities in one batched world. Each city's
    measurements go into that city's map only, the one correction is fitted on both cities' measured
    cells, each city's evaluation flies that city's planner, and a resumed run believes what it did."""
    from test_generalist import city_yaml

    from uav_tl.agent.correction import fit_correction

    cfg = twin_run(tmp_path, max_episodes=120)
    cfg.env = dataclasses.replace(cfg.env, obs_mode="crop", crop_cells=15, crop_cell_m=20.0)
    cfg.cities = [city_yaml(tmp_path, "town_a", 1), city_yaml(tmp_path, "town_b", 2)]
    cfg.radio.channel = "analytic"
    exp = Experiment(cfg, tmp_path / "gen")
    agent = exp.agent
    results = exp.run()
    assert len(agent.estimates) == 2 and all(e.known.sum() > 20 for e in agent.estimates)
    truths = [m.psi.reshape(-1) for m in exp.env.radio_maps]
    for est, truth in zip(agent.estimates, truths):  # each map holds its own city's truth
        np.testing.assert_allclose(est.measured[est.known], truth[est.known], atol=1e-6)

    feats = np.concatenate([f[e.known] for f, e in zip(agent.features, agent.estimates)])
    resid = np.concatenate([e.measured[e.known] - p[e.known] for e, p in zip(agent.estimates, agent.shown_psi)])
    np.testing.assert_allclose(agent.correction, fit_correction(feats, resid, agent.start, cfg.agent.map_ridge))
    assert set(results["final"]["cities"]) == {"town_a", "town_b"}
    assert agent.greedy_actor.for_city(1).estimates == [agent.estimates[1]]
    again = Experiment(dataclasses.replace(cfg, resume=True), tmp_path / "gen")
    for e1, e2 in zip(agent.estimates, again.agent.estimates):
        np.testing.assert_array_equal(e1.measured, e2.measured)
    again.close()


@pytest.mark.parametrize(
    "argv, message",
    [
        (
            ["+strategy=scratch", "agent=ddqn", "agent.network=twin_correction"],
            "is the mapping learner's model of where the prior errs",
        ),
        (["+strategy=scratch", "env.measurements=0"], "learns the map from the UAV's measurements"),
        (
            ["+strategy=scratch", "cities=[york,ottawa]", "library.register=none"],
            "observes with env.obs_mode=crop only",
        ),
    ],
)
def test_the_command_line_refuses_what_it_cannot_do_before_anything_runs(monkeypatch, tmp_path, argv, message):
    run = tmp_path / "run"
    args = ["city=synthetic_a", "env=twin", "agent=mapping", *argv, f"hydra.run.dir={run}"]
    if "agent=ddqn" in argv:
        args = [a for a in args if a != "agent=mapping"]
    out = exit_message(monkeypatch, uav_tl.train.main, *args)
    assert message in out and "\n" not in out.strip()
    assert not (run / "results.json").exists()
