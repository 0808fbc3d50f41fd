"""The twin task: the policy observes a prior of the map and what the UAV measures of the truth, and
pays for the truth. The worlds (batched, several cities, gymnasium) show the prior and sense the
truth alike; the priors are made on the truth's grid; the no-learning planners over the prior are
exact where the prior is the truth. That no planner on the default prior meets the criterion in any
task city is checked with the twin columns of ``cities list`` (tests/test_cities_cli.py)."""

import dataclasses
import json

import numpy as np
import pytest
import torch
from tensordict import TensorDict

from uav_tl.cities import Area
from uav_tl.cities.catalog import CityConfig
from uav_tl.env import MultiCityWorld, UAVWorld, WorldConfig
from uav_tl.env import dynamics as dyn
from uav_tl.env.baselines import LookaheadPolicy, OptimalPolicy, PriorDijkstraPolicy, ReplanningPolicy
from uav_tl.env.gym_env import RadioMapGymEnv
from uav_tl.radio import RadioConfig, city_map_for, twin_report
from uav_tl.radio.procedural import procedural_radio_map
from uav_tl.radio.twin import site_errors
from uav_tl.training.evaluation import EvalConfig, Evaluator

CITY = CityConfig(name="synthetic_small", width_m=480, height_m=320, n_stations=3, map_seed=2)
LAUNCH, TARGET = Area(80, 80, 100, 100), Area(380, 220, 160, 160)  # centres and sides, metres
TWIN = WorldConfig(prior="analytic", measurements=3, explore_starts=0.0)


@pytest.fixture(scope="module")
def twin_city():
    return city_map_for(CITY, RadioConfig(), prior="analytic")


def test_a_shadowing_citys_prior_is_its_map_without_the_shadowing(twin_city):
    truth, prior = twin_city.radio_map, twin_city.prior
    plain = procedural_radio_map(width_m=480, height_m=320, n_stations=3, seed=2, k_factor=10.0, shadowing_db=0.0)
    assert prior.shape == truth.shape and prior.origin == truth.origin
    np.testing.assert_array_equal(prior.psi, plain.psi)
    np.testing.assert_array_equal(prior.stations, truth.stations)
    assert not np.array_equal(prior.psi, truth.psi)
    rep = twin_report(truth, prior)
    assert abs(rep["corr_prior_truth"]) < 0.9 and rep["outage_misread_share"] > 0  # 8 dB of shadowing unseen
    assert prior.extra["prior"] == "analytic"
    assert city_map_for(CITY, RadioConfig()).prior is None  # env.prior=truth: the policy sees the truth


def test_the_twin_world_shows_the_prior_senses_the_truth_and_charges_the_truth(twin_city):
    truth, prior = twin_city.radio_map, twin_city.prior
    w = UAVWorld(truth, TWIN, LAUNCH, TARGET, num_envs=6, seed=0, prior_map=prior)
    td = w.reset()
    geo, k = w.geo, TWIN.patch_size
    for _ in range(5):
        pos = td["position"].numpy().astype(np.float64)
        obs = td["observation"].numpy()
        # the patch (the last k^2 features) reads the prior; the measurements (before it) the truth
        padded, offsets, pad = dyn.pad_psi(geo, prior.psi, k, 4)
        idx = dyn.cell_index(np, geo, pos, pad)
        np.testing.assert_allclose(obs[:, -k * k :], padded[idx[:, None] + offsets], atol=1e-6)
        here = truth.psi.reshape(-1)[dyn.cell_index(np, geo, pos)]
        np.testing.assert_allclose(obs[:, 8], here, atol=1e-6)
        before = obs[:, 8:11].copy()
        td["action"] = torch.randint(0, 4, (6,))
        out = w.step(td)["next"]
        new = out["position"].numpy().astype(np.float64)
        cell = dyn.cell_index(np, geo, new)
        np.testing.assert_allclose(out["observation"][:, 9:11].numpy(), before[:, :2], atol=1e-6)  # shifted
        cost_now = out["cost"].reshape(-1).numpy()
        assert np.all(cost_now > 0)
        np.testing.assert_allclose(out["psi_sum"].reshape(-1).numpy() > 0, True)
        assert np.allclose(out["observation"][:, 8].numpy(), truth.psi.reshape(-1)[cell], atol=1e-6)
        td = out
    # at launch every slot of the record holds the launch cell's measurement
    fresh = w.reset()["observation"][:, 8:11]
    assert torch.allclose(fresh, fresh[:, :1].expand(-1, 3))


def test_the_costs_are_the_truths_whatever_the_prior(twin_city):
    truth, prior = twin_city.radio_map, twin_city.prior
    oracle = dataclasses.replace(TWIN, prior="truth", measurements=0)
    a = UAVWorld(truth, TWIN, LAUNCH, TARGET, num_envs=8, seed=3, prior_map=prior)
    b = UAVWorld(truth, oracle, LAUNCH, TARGET, num_envs=8, seed=3)
    ta, tb = a.reset(), b.reset()
    gen = torch.Generator().manual_seed(0)
    for _ in range(12):
        act = torch.randint(0, 4, (8,), generator=gen)
        ta["action"], tb["action"] = act, act.clone()
        ta, tb = a.step(ta)["next"], b.step(tb)["next"]
        for key in ("position", "cost", "psi_sum", "outage_count", "reward"):
            assert torch.equal(ta[key], tb[key]), key


def test_the_gymnasium_env_and_the_batched_world_fly_the_same_twin(twin_city):
    cfg = dataclasses.replace(TWIN, obs_mode="crop", crop_cells=7, crop_cell_m=20.0)
    gym_env = RadioMapGymEnv(twin_city.radio_map, cfg, LAUNCH, TARGET, prior_map=twin_city.prior)
    world = UAVWorld(twin_city.radio_map, cfg, LAUNCH, TARGET, num_envs=1, prior_map=twin_city.prior)
    obs, _ = gym_env.reset(seed=0)
    td = world.reset(
        TensorDict(
            init_position=torch.as_tensor(gym_env.pos[None], dtype=torch.float32),
            init_target=torch.as_tensor(gym_env.target[None], dtype=torch.float32),
            batch_size=[1],
        )
    )
    np.testing.assert_allclose(obs, td["observation"][0].numpy(), atol=1e-5)
    for a in (2, 2, 0, 2, 0, 0, 3):
        obs, reward, *_ = gym_env.step(a)
        td["action"] = torch.tensor([a])
        td = world.step(td)["next"]
        np.testing.assert_allclose(obs, td["observation"][0].numpy(), atol=1e-5)
        assert reward == pytest.approx(float(td["reward"]), abs=1e-5)


def test_a_world_of_several_cities_shows_each_its_prior(twin_city):
    other = CityConfig(name="synthetic_b", width_m=400, height_m=300, n_stations=2, map_seed=5)
    second = city_map_for(other, RadioConfig(), prior="analytic")
    cfg = dataclasses.replace(TWIN, obs_mode="crop", crop_cells=7, crop_cell_m=20.0)
    cities = [
        (twin_city.radio_map, LAUNCH, TARGET, twin_city.prior),
        (second.radio_map, second.launch_area, second.target_area, second.prior),
    ]
    multi = MultiCityWorld(cities, cfg, num_envs=8, seed=1)
    td = multi.reset()
    for c, (truth, launch, target, prior) in enumerate(cities):
        rows = (td["city_index"].reshape(-1) == c).nonzero().reshape(-1)
        if not len(rows):
            continue
        one = UAVWorld(truth, cfg, launch, target, num_envs=len(rows), prior_map=prior)
        ref = one.reset(
            TensorDict(init_position=td["position"][rows], init_target=td["target"][rows], batch_size=[len(rows)])
        )
        torch.testing.assert_close(td["observation"][rows], ref["observation"])


def test_a_world_refuses_a_missing_or_misplaced_prior(twin_city, tmp_path):
    with pytest.raises(ValueError, match="env.prior=analytic: the world needs that prior map"):
        UAVWorld(twin_city.radio_map, TWIN, LAUNCH, TARGET)
    small = procedural_radio_map(width_m=400, height_m=320, n_stations=3, seed=2)
    with pytest.raises(ValueError, match="does not lie on the true map's grid"):
        UAVWorld(twin_city.radio_map, TWIN, LAUNCH, TARGET, prior_map=small)
    with pytest.raises(ValueError, match="has no geometry to predict its map from"):
        saved = twin_city.radio_map.save(tmp_path / "saved.npz")
        city_map_for(CityConfig(name="saved", source="file", radio_map_file=str(saved)), prior="analytic")


def test_the_measurements_survive_a_world_state_round_trip(twin_city):
    a = UAVWorld(twin_city.radio_map, TWIN, LAUNCH, TARGET, num_envs=4, seed=2, prior_map=twin_city.prior)
    td = a.reset()
    for _ in range(3):
        td["action"] = torch.tensor([0, 2, 2, 1])
        td = a.step(td)["next"]
    b = UAVWorld(twin_city.radio_map, TWIN, LAUNCH, TARGET, num_envs=4, seed=9, prior_map=twin_city.prior)
    b.load_world_state(a.world_state())
    td["action"] = torch.tensor([2, 2, 0, 0])
    ta, tb = a.step(td.clone())["next"], b.step(td.clone())["next"]
    assert torch.equal(ta["observation"], tb["observation"])


def test_the_site_database_errors_are_seeded_per_city():
    errors = RadioConfig().prior_errors
    az, tilt = site_errors("york", 8, errors)
    az2, tilt2 = site_errors("york", 8, errors)
    np.testing.assert_array_equal(az, az2)
    assert np.all(np.abs(az) <= errors.azimuth_deg) and np.allclose(tilt, errors.tilt_bias_deg)
    assert not np.array_equal(az, site_errors("ottawa", 8, errors)[0])


def _pairs_eval(truth, prior, world=None, n=24):
    world = world or dataclasses.replace(TWIN, measurements=0)
    return Evaluator(
        truth, world, LAUNCH, TARGET, EvalConfig(n_pairs=n, seed=7), keep_costs_to_go=True, prior_map=prior
    )


def test_planning_on_a_prior_that_is_the_truth_is_the_optimum(twin_city):
    truth = twin_city.radio_map
    ev = _pairs_eval(truth, truth)
    opt = ev.evaluate(OptimalPolicy(ev.planner, ev.costs_to_go))
    for policy in (
        PriorDijkstraPolicy(truth, 20.0, 5.0, ev.targets),
        ReplanningPolicy(truth, truth, 20.0, 5.0, ev.targets, length_m=50.0),
    ):
        m = ev.evaluate(policy)
        assert m["success_rate"] == 1.0
        assert m["gain_share"] == pytest.approx(opt["gain_share"], abs=1e-6)
        assert m["regret_ratio"] == pytest.approx(1.0, abs=1e-6)


def test_replanning_corrects_the_prior_where_the_uav_measured(twin_city):
    truth, prior = twin_city.radio_map, twin_city.prior
    ev = _pairs_eval(truth, prior, n=4)
    pol = ReplanningPolicy(prior, truth, 20.0, 5.0, ev.targets, length_m=1.0, shrink=1e-9, tol=0.0)
    ev.evaluate(pol)
    row = pol.rows[0]
    lat = row["lattice"]
    cells = lat["cells"]
    measured = [c for c in row["measured"]]
    where = {int(c): j for j, c in enumerate(cells)}
    assert len(measured) > 3
    for c in measured:  # a kernel narrower than a move and no shrinkage: a measured cell reads its measurement
        assert row["psi_lat"][where[c]] == pytest.approx(truth.psi.reshape(-1)[c], abs=1e-6)
    unmeasured = np.setdiff1d(cells, measured)
    np.testing.assert_allclose(
        row["psi_lat"][[where[int(c)] for c in unmeasured]], prior.psi.reshape(-1)[unmeasured], atol=1e-6
    )


def test_the_lookahead_never_turns_back_and_prefers_the_clear_cells(flat_map):
    psi = np.zeros((40, 40), np.float32)
    psi[:, 12:16] = 1.0  # a wall of outage east of the UAV, but for a clear gap in the north
    psi[30:34, 12:16] = 0.0
    from conftest import make_map

    rm = make_map(psi)
    pos = torch.tensor([[42.5, 142.5]])  # cell (8, 28): the gap lies north-east
    td = TensorDict(position=pos, target=torch.tensor([[182.5, 182.5]]), batch_size=[1])
    assert int(LookaheadPolicy(rm, 20.0, 5.0, 1)(td.clone())["action"]) == 0  # north: east is outage
    assert int(LookaheadPolicy(rm, 20.0, 5.0, 3)(td.clone())["action"]) == 0
    with pytest.raises(ValueError, match="1 to 12 moves"):
        LookaheadPolicy(rm, 20.0, 5.0, 0)


def test_route_costs_of_the_optimum_are_the_optimal_costs(twin_city):
    from uav_tl.env.baselines import route_costs

    ev = _pairs_eval(twin_city.radio_map, twin_city.radio_map)
    flown = route_costs(
        OptimalPolicy(ev.planner, ev.costs_to_go), twin_city.radio_map.psi.reshape(-1), 5.0, ev.launches, ev.targets
    )
    np.testing.assert_allclose(flown, ev.optimal_cost, rtol=1e-6)  # psi is float32


def test_a_training_run_on_the_twin_records_its_prior(tmp_path):
    from conftest import small_config

    from uav_tl.training import Experiment

    cfg = small_config()
    cfg.env.prior, cfg.env.measurements, cfg.env.position_features = "analytic", 4, 2
    results = Experiment(cfg, tmp_path).run()
    assert results["prior"]["name"] == "analytic"
    assert -1 <= results["prior"]["corr_prior_truth"] <= 1
    saved = json.loads((tmp_path / "config.json").read_text())  # the run's config, beside its results
    assert saved["env"]["prior"] == "analytic" and saved["radio"]["prior_errors"]["tilt_bias_deg"] == -2.0
    oracle = small_config()
    assert Experiment(oracle, tmp_path / "oracle").run()["prior"] is None
