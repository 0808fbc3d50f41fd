"""The mapping learner's model of where the prior errs (``uav_tl.agent.correction``): its features,
its fit, that two cities' models average into one, and that a learner stores it, another city's
learner starts from it, the model library files it and a transfer strategy picks it."""

import dataclasses
import json

import numpy as np
import pytest
import torch
from conftest import small_config

from uav_tl.agent import make_agent
from uav_tl.agent.config import mapping_agent
from uav_tl.agent.correction import FEATURES, TwinCorrection, cell_features, design, fit_correction
from uav_tl.cities.catalog import CityConfig
from uav_tl.continual.fedavg import aggregate
from uav_tl.env import move_spec
from uav_tl.env.config import twin_world
from uav_tl.library import check_weights, open_library
from uav_tl.radio import RadioConfig, city_map_for
from uav_tl.training import Experiment
from uav_tl.transfer.strategies import run_experiment


@pytest.fixture(scope="module")
def twin_city():
    return city_map_for(small_config().city, RadioConfig(), prior="analytic")  # no geometry (shadowing)


@pytest.fixture(scope="module")
def heights(twin_city):
    """Blocks of buildings 10-60 m tall on the map's grid (the shadowing map has none of its own)."""
    ny, nx = twin_city.prior.psi.shape
    rng = np.random.default_rng(1)
    h = np.zeros((ny, nx))
    for _ in range(12):
        y, x = rng.integers(0, ny - 6), rng.integers(0, nx - 6)
        h[y : y + 6, x : x + 6] = rng.uniform(10, 60)
    return h


def test_every_feature_is_bounded_so_a_model_does_not_extrapolate_in_another_city(twin_city, heights):
    x = cell_features(twin_city.prior, heights)
    assert (x[:, FEATURES.index("height")] > 0).any()
    assert x.shape == (twin_city.prior.psi.size, len(FEATURES))
    assert np.isfinite(x).all() and x.min() >= 0.0 and x.max() <= 1.0
    bare = cell_features(twin_city.prior)  # a map without geometry: no buildings
    assert (bare[:, FEATURES.index("height")] == 0).all()
    np.testing.assert_array_equal(bare[:, 0], twin_city.prior.psi.reshape(-1))
    with pytest.raises(ValueError, match="heights' grid"):
        cell_features(twin_city.prior, np.zeros((3, 3)))


def test_the_fit_recovers_a_residual_the_features_explain_and_shrinks_toward_its_start(twin_city, heights):
    x = cell_features(twin_city.prior, heights)
    rng = np.random.default_rng(0)
    w_true = rng.normal(0, 0.1, 1 + 2 * len(FEATURES))
    y = design(x) @ w_true
    fitted = fit_correction(x, y, np.zeros_like(w_true), ridge=1e-12)
    np.testing.assert_allclose(design(x) @ fitted, y, atol=1e-6)  # what the cells say, exactly
    start = rng.normal(0, 0.1, w_true.size)
    np.testing.assert_array_equal(fit_correction(x[:0], y[:0], start, ridge=0.01), start)  # no cells: the start
    np.testing.assert_allclose(fit_correction(x, y, start, ridge=1e9), start, atol=1e-6)  # no trust in the cells
    model = TwinCorrection()
    model.weight.data = torch.as_tensor(fitted, dtype=torch.float32)
    np.testing.assert_allclose(model(torch.as_tensor(x)).numpy(), y, atol=1e-4)  # forward is predict
    np.testing.assert_allclose(model.predict(x), y, atol=1e-4)


def test_two_cities_models_average_into_the_average_of_their_predictions(twin_city, heights):
    """Fixed scales, no per-city statistics: FedAvg of two corrections predicts the mean of theirs."""
    x = cell_features(twin_city.prior, heights)
    a, b = TwinCorrection(), TwinCorrection()
    a.weight.data.uniform_(-0.2, 0.2)
    b.weight.data.uniform_(-0.2, 0.2)
    merged = TwinCorrection()
    merged.load_state_dict(aggregate(a.state_dict(), b.state_dict(), 0.3, 0.7))
    np.testing.assert_allclose(merged.predict(x), 0.3 * a.predict(x) + 0.7 * b.predict(x), atol=1e-5)


def test_a_learner_stores_what_it_measured_and_another_city_starts_from_it(tmp_path, twin_city):
    cfg = small_config(max_episodes=60)
    cfg.env, cfg.agent = dataclasses.replace(twin_world(), explore_starts=0.0), mapping_agent()
    cfg.library.register, cfg.library.history = "none", False
    exp = Experiment(cfg, tmp_path / "a", city_map=twin_city)
    exp.run()
    agent = exp.agent
    weights = agent.network_weights()
    check_weights(agent.network_signature(), weights)  # what the model library takes
    known = agent.estimate.known
    residual = twin_city.radio_map.psi.reshape(-1)[known] - twin_city.prior.psi.reshape(-1)[known]
    fitted = design(agent.features[0][known]) @ weights["weight"].double().numpy()
    assert np.mean((fitted - residual) ** 2) < np.mean(residual**2)  # it explains some of what it measured
    # refit after every rollout: the unmeasured cells are planned on the prior it corrects
    unknown = ~known
    np.testing.assert_allclose(
        agent.estimate.prior[unknown],
        np.clip(agent.shown_psi[0] + design(agent.features[0]) @ weights["weight"].double().numpy(), 0, 1)[unknown],
        atol=1e-5,
    )
    other_cfg = dataclasses.replace(cfg.city, name="synthetic_other", map_seed=5)
    other = city_map_for(other_cfg, RadioConfig(), prior="analytic")
    fresh = make_agent(mapping_agent(), twin_world(), move_spec(), observed_map=other.prior)
    np.testing.assert_allclose(fresh.estimate.prior, other.prior.psi.reshape(-1), atol=1e-6)  # no model: as given
    fresh.load_network(weights, source="synthetic_small's model")
    expected = np.clip(
        other.prior.psi.reshape(-1) + design(fresh.features[0]) @ weights["weight"].double().numpy(), 0, 1
    )
    np.testing.assert_allclose(fresh.estimate.prior, expected, atol=1e-6)
    assert not fresh.estimate.known.any()  # another city's model, none of its measurements
    torch.testing.assert_close(fresh.network_weights()["weight"], weights["weight"])  # nothing measured: the start
    state = fresh.state_dict()
    again = make_agent(mapping_agent(), twin_world(), move_spec(), observed_map=other.prior)
    again.load_state_dict(state)
    np.testing.assert_array_equal(again.estimate.psi(), fresh.estimate.psi())


def test_the_library_files_a_mapping_learners_model_and_naive_transfer_starts_from_it(tmp_path):
    """Scratch in one built-in city registers its correction; naive transfer in another picks it,
    flies it zero-shot, records it and converges; the entry is a twin_correction of finite weights."""
    lib = tmp_path / "library"

    def config(city: str, strategy: str, register: str):
        cfg = small_config(max_episodes=600, num_envs=32)
        cfg.city = CityConfig(name=city, source="builtin")
        cfg.env, cfg.agent = twin_world(), mapping_agent()
        cfg.eval.every_episodes = 40
        cfg.strategy.name, cfg.strategy.selectable = strategy, "all"
        cfg.library.path, cfg.library.register, cfg.library.history = str(lib), register, True
        return cfg

    first = run_experiment(config("rosslyn", "scratch", "city"), tmp_path / "a")
    (entry,) = open_library(lib).list()
    assert entry.city == "rosslyn" and entry.network == TwinCorrection.signature_for()
    assert torch.isfinite(open_library(lib).load_weights(entry.id)["weight"]).all()
    second = run_experiment(config("ottawa", "naive", "none"), tmp_path / "b")
    assert second["source"]["city"] == "rosslyn" and second["source"]["id"] == entry.id
    assert first["t_adapt_episodes"] is not None and second["t_adapt_episodes"] is not None
    assert second["finetune_dip"]["zero_shot_success"] is not None  # flown zero-shot first, as any transfer
    saved = json.loads((tmp_path / "b" / "results.json").read_text())
    assert saved["source"]["city"] == "rosslyn"
    (record,) = [h for h in open_library(lib).history() if h.target_city == "ottawa"]
    assert record.source_city == "rosslyn" and record.strategy == "naive"


def test_continual_learning_averages_corrections_and_flies_m_g_zero_shot_in_each_city():
    """FedAvg of two mapping learners: after an aggregation both hold w0 * fit_mg + w_new * fit_new,
    M_G is evaluated in a city as a fresh learner of that city with M_G's weights (nothing measured),
    and the clients keep their own few random moves, not the rounds' epsilon."""
    from uav_tl.continual import CLConfig, ContinualLearner
    from uav_tl.training import EvalConfig
    from uav_tl.training.evaluation import Evaluator

    mg_map = city_map_for(CityConfig(name="rosslyn", source="builtin"), RadioConfig(), prior="analytic")
    new_map = city_map_for(CityConfig(name="ottawa", source="builtin"), RadioConfig(), prior="analytic")
    cl = CLConfig(rounds=2, local_episodes=8, eval_every=2, aggregate_every=1, num_envs=8, frames_per_env=8)
    zero = {"weight": torch.zeros(21)}
    learner = ContinualLearner(
        cl, mg_map, new_map, 0.5, zero, env_cfg=twin_world(), agent_cfg=mapping_agent(), eval_cfg=EvalConfig(n_pairs=8)
    )
    fits = []
    real = learner.aggregate_now
    learner.aggregate_now = lambda: (
        fits.append((learner.mg.agent.fitted_correction(), learner.new.agent.fitted_correction())),
        real(),
    )
    out = learner.run()
    (mg_fit, new_fit) = fits[-1]
    np.testing.assert_allclose(
        out["weights"]["weight"].double().numpy(), learner.w0 * mg_fit + learner.w_new * new_fit, atol=1e-5
    )
    assert learner.mg.agent.epsilon == pytest.approx(mapping_agent().eps_min)  # its own, not cl.eps_init's
    assert learner.mg.agent.estimate.known.any() and learner.new.agent.estimate.known.any()  # each measured its city
    fresh = make_agent(
        mapping_agent(), twin_world(), move_spec(), observed_map=new_map.prior, heights=new_map.city.heights
    )
    fresh.load_network(out["weights"], source="M_G")
    ev = Evaluator(
        new_map.radio_map,
        twin_world(),
        new_map.launch_area,
        new_map.target_area,
        EvalConfig(n_pairs=8),
        prior_map=new_map.prior,
    )
    assert out["log"][-1]["new_city"]["gain_share"] == pytest.approx(ev.evaluate(fresh.greedy_actor)["gain_share"])


def test_the_same_model_fitted_on_whole_maps_corrects_a_prior_it_was_fitted_on(twin_city, heights):
    """fit_on_maps / corrected_prior, what "always the same model" flies: on a truth that is the prior
    plus a residual the features explain, the correction fitted on that map recovers the truth."""
    from uav_tl.agent.correction import corrected_prior, fit_on_maps

    x = cell_features(twin_city.prior, heights)
    w_true = np.zeros(1 + 2 * len(FEATURES))
    w_true[0], w_true[1 + FEATURES.index("height")] = 0.05, 0.2
    psi = np.clip(twin_city.prior.psi.reshape(-1) + design(x) @ w_true, 0, 1).reshape(twin_city.prior.psi.shape)
    truth = dataclasses.replace(twin_city.prior, psi=psi)
    w = fit_on_maps([(twin_city.prior, heights, truth)], ridge=1e-9, cells_per_city=10**9)
    fixed = corrected_prior(twin_city.prior, heights, w)
    assert np.abs(fixed.psi - psi).mean() < 1e-3  # the truth's clipping at 1 is the only misfit
    assert fixed.psi.shape == twin_city.prior.psi.shape and fixed.cell_size == twin_city.prior.cell_size
