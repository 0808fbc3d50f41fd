"""The task holds the map to account: the map-blind reference is exact, map-blind policies fail the
convergence criterion in every built-in task city, the optimum passes, and the maps are neither
clear nor a uniform outage sheet."""

import numpy as np
import pytest
import torch
from tensordict import TensorDict

from uav_tl.cities.catalog import CityConfig, area_seed_of, build_city, task_city_names
from uav_tl.env import WorldConfig
from uav_tl.env import dynamics as dyn
from uav_tl.env.baselines import BlindPolicy
from uav_tl.env.planner import blind_costs, grid_of
from uav_tl.radio import RadioConfig, city_map_for
from uav_tl.radio.procedural import procedural_radio_map
from uav_tl.training.evaluation import EvalConfig, Evaluator, task_report


def _brute_force_blind(rm, w_r, a, t, step=20.0):
    """Mean cost over every fewest-steps path, enumerated move by move."""
    geo, _ = grid_of(rm, step)
    goal = lambda p: np.hypot(*(p - t)) <= step + 1e-6 and dyn.inside(geo, p)  # noqa: E731
    paths = [[a]]
    for _ in range(30):
        grown = [p + [p[-1] + np.array(m) * step] for p in paths for m in dyn.MOVES]
        grown = [p for p in grown if dyn.inside(geo, p[-1])]
        hit = [p for p in grown if goal(p[-1])]
        if hit:
            break
        paths = grown
    cost = lambda p: sum(1 + w_r * rm.psi[dyn.cell_xy(np, geo, x)[1], dyn.cell_xy(np, geo, x)[0]] for x in p[1:])  # noqa: E731
    return float(np.mean([cost(p) for p in hit]))


def test_blind_reference_is_the_exact_mean_over_fewest_steps_paths():
    rm = procedural_radio_map(width_m=200, height_m=150, cell_size=5, altitude=100, n_stations=2, seed=3)
    rng = np.random.default_rng(0)
    checked = 0
    while checked < 6:
        a = np.asarray(rm.origin) + (rng.integers(0, [40, 30]) + 0.5) * 5
        t = np.asarray(rm.origin) + rng.uniform([0, 0], [200, 150])
        if not 40 < np.abs(t - a).sum() < 170:  # a few to a few hundred paths
            continue
        want = _brute_force_blind(rm, 5.0, a, t)
        assert blind_costs(rm, 20.0, 5.0, a[None], t[None])[0] == pytest.approx(want, rel=1e-5)
        checked += 1


def test_blind_policies_never_read_the_map():
    td = TensorDict(
        position=torch.tensor([[0.0, 0.0], [0.0, 0.0], [0.0, 0.0]]),
        target=torch.tensor([[100.0, 40.0], [5.0, -60.0], [-100.0, 100.0]]),
        batch_size=[3],
    )
    act = lambda kind: BlindPolicy(kind, 20.0)(td.clone())["action"].tolist()  # noqa: E731
    assert act("axis_greedy") == [2, 1, 3]  # east, south, west (a tie goes east-west)
    assert act("x_then_y") == [2, 1, 3]  # the second pair has no east-west offset left to fly
    assert act("y_then_x") == [0, 1, 0]
    assert set(sum((act("random_staircase") for _ in range(10)), [])) <= {0, 1, 2, 3}


def test_gain_share_scores_blind_zero_optimum_one_failures_minus_one():
    rm = procedural_radio_map(width_m=480, height_m=320, cell_size=5, altitude=100, n_stations=3, seed=2)
    from uav_tl.cities import Area

    ev = Evaluator(rm, WorldConfig(), Area(60, 60, 100, 100), Area(360, 200, 200, 200), EvalConfig(n_pairs=32))
    ok = np.ones(32, dtype=bool)
    assert ev.gain_share(ev.optimal_cost, ok) == pytest.approx(1.0)
    assert ev.gain_share(ev.blind_cost, ok) == pytest.approx(0.0)
    assert ev.gain_share(ev.optimal_cost, ~ok) == pytest.approx(-1.0)
    assert ev.map_gap >= 1.0


def test_observations_read_distances_the_same_on_any_map_size():
    small = dyn.Geometry(x0=0, y0=0, cell=5, nx=40, ny=40, step=20, altitude=100)
    large = dyn.Geometry(x0=-500, y0=-300, cell=5, nx=400, ny=300, step=20, altitude=100)
    for geo in (small, large):
        cx, cy = geo.x0 + geo.width / 2, geo.y0 + geo.height / 2
        pos, tgt = np.array([[cx, cy]]), np.array([[cx + 250.0, cy - 50.0]])
        obs = dyn.observe(np, geo, "relative", pos, tgt)
        assert obs[0, 2:4] == pytest.approx([0.5, -0.1])  # metres / 500, whatever the map


def test_built_in_cities_fly_their_own_ways():
    headings = set()
    for name in task_city_names():
        city = build_city(CityConfig(name=name, source="builtin"))
        assert city.meta["area_seed"] == area_seed_of(name)
        d = np.array([city.target_area.cx - city.launch_area.cx, city.target_area.cy - city.launch_area.cy])
        assert np.hypot(*d) > 150.0
        headings.add(int(((np.degrees(np.arctan2(d[1], d[0])) + 45.0) % 360.0) // 90.0))
    assert headings == {0, 1, 2, 3}  # east, north, west and south all occur (not only east-west)


@pytest.fixture(scope="module")
def reports():
    out = {}
    for name in task_city_names():
        cm = city_map_for(CityConfig(name=name, source="builtin"), RadioConfig(channel="raytrace"))
        assert cm.radio_map.provenance.channel_model == "sionna-rt"  # the shipped ray-traced map
        out[name] = task_report(cm.radio_map, WorldConfig(), cm.launch_area, cm.target_area, EvalConfig())
    return out


@pytest.mark.slow
@pytest.mark.parametrize("name", task_city_names())
def test_the_map_decides_the_path(reports, name):
    rep = reports[name]
    assert 0.15 <= rep["outage_share"] <= 0.85, rep["outage_share"]
    assert rep["map_gap"] >= 1.15, rep["map_gap"]
    failing_blind = {k: v for k, v in rep["policies"].items() if k != "optimum" and v["passes"]}
    assert not failing_blind, failing_blind
    assert rep["policies"]["optimum"]["passes"] and rep["policies"]["optimum"]["success_rate"] == 1.0


@pytest.mark.slow
def test_the_map_gap_is_large_in_half_the_cities(reports):
    gaps = [r["map_gap"] for r in reports.values()]
    assert sum(g >= 1.25 for g in gaps) >= len(gaps) / 2, gaps


def test_city_configs_store_the_area_seeds():
    from pathlib import Path

    from omegaconf import OmegaConf

    conf = Path(__file__).resolve().parents[1] / "conf" / "city"
    for name in task_city_names():
        cfg = OmegaConf.load(conf / f"{name}.yaml")
        assert cfg.area_seed == area_seed_of(name), name


def test_each_city_has_its_own_evaluation_pairs():
    """No two built-in cities' evaluation pairs sit at the same places relative to their areas (one
    seed alone placed them alike in every city whose areas have the same size)."""
    from uav_tl.cities.catalog import builtin_names
    from uav_tl.env.planner import evaluation_pairs

    offsets = {}
    for name in builtin_names():
        city = build_city(CityConfig(name=name, source="builtin"))
        ta = city.target_area
        _, t = evaluation_pairs(
            city.launch_area, ta, 64, EvalConfig().seed, (city.window.x0, city.window.y0), 5.0, 20.0
        )
        offsets[name] = np.round((t - [ta.cx, ta.cy]) / ta.width, 6)  # where the targets sit in the area
    names = list(offsets)
    same = [(m, n) for i, m in enumerate(names) for n in names[i + 1 :] if np.array_equal(offsets[m], offsets[n])]
    assert not same, same


def test_the_rewards_exact_optimum_flies_the_optimal_routes():
    """Solved exactly (value iteration), the default reward reaches every target on near-optimal routes.

    York is the hard case: with gamma = 0.99 its optimum hovers in a clear cell on 1 pair in 8
    rather than cross the outage between it and a far target (a discounted loop costs at most 100
    steps' worth); gamma = 0.995 removes that (checked on five of its pairs).
    """
    from uav_tl.env.planner import OptimalPlanner, evaluation_pairs, reward_optimal_episode

    cm = city_map_for(CityConfig(name="york", source="builtin"), RadioConfig())
    rm, world = cm.radio_map, WorldConfig()
    la, ta = evaluation_pairs(cm.launch_area, cm.target_area, 256, 12345, rm.origin, rm.cell_size, 20.0)
    idx = np.array([32, 112, 160, 0, 64])
    opt = OptimalPlanner(rm, 20.0, world.reward.w_r).optimal_costs(la[idx], ta[idx])
    for i, o in zip(idx, opt):
        reached, cost = reward_optimal_episode(rm, world, la[i], ta[i], iterations=5000, tol=1e-7)
        assert reached and cost <= 1.01 * o, (i, reached, cost, o)


def test_python_worlds_equal_hydras_env_groups():
    """The default world, `paper_world()` and `twin_world()` are the worlds `env=task` / `env=oracle`,
    `env=paper` and `env=twin` compose, and `mapping_agent()` is `agent=mapping`'s learner."""
    from dataclasses import asdict

    from omegaconf import OmegaConf

    from uav_tl.agent.config import mapping_agent
    from uav_tl.env.config import twin_world
    from uav_tl.env.world import paper_world
    from uav_tl.reproduce.protocol import compose_training_config

    worlds = (
        ("env=task", WorldConfig()),
        ("env=oracle", WorldConfig()),
        ("env=paper", paper_world()),
        ("env=twin", twin_world()),
    )
    for override, world in worlds:
        env = OmegaConf.to_container(compose_training_config(["+strategy=scratch", override]).env, resolve=True)
        assert env == asdict(world), override
    agent = compose_training_config(["+strategy=scratch", "env=twin", "agent=mapping"]).agent
    assert OmegaConf.to_container(agent, resolve=True) == asdict(mapping_agent())
