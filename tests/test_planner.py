import itertools

import numpy as np
import pytest
from conftest import make_map

from uav_tl.env import Area, RewardParams, WorldConfig
from uav_tl.env import dynamics as dyn
from uav_tl.env.planner import OptimalPlanner, evaluation_pairs
from uav_tl.env.world import geometry_of


def brute_force_cost(radio_map, cfg, start, target, depth):
    """Fly every action sequence of length ``depth`` (batched numpy); the cheapest one that reaches."""
    geo = geometry_of(radio_map, cfg)
    seqs = np.array(list(itertools.product(range(4), repeat=depth)))
    pos = np.repeat(np.asarray(start, dtype=np.float64)[None], len(seqs), 0)
    tgt = np.repeat(np.asarray(target, dtype=np.float64)[None], len(seqs), 0)
    alive = np.ones(len(seqs), dtype=bool)
    cost = np.zeros(len(seqs))
    best = np.inf
    moves = np.asarray(dyn.MOVES)
    psi, outage = radio_map.psi.reshape(-1), radio_map.outage().reshape(-1)
    for t in range(depth):
        pos, _, reached, left, _, _, c = dyn.transition(np, geo, cfg.reward, pos, tgt, seqs[:, t], moves, psi, outage)
        cost = cost + np.where(alive, c, 0.0)
        if (alive & reached).any():
            best = min(best, cost[alive & reached].min())
        alive &= ~(reached | left)
    return best


@pytest.mark.parametrize("seed", range(6))
def test_planner_matches_brute_force(seed):
    rng = np.random.default_rng(seed)
    psi = rng.uniform(0, 1, size=(6, 6)) ** 2
    radio_map = make_map(psi)
    cfg = WorldConfig(speed=5.0, reward=RewardParams(w_r=0.8))  # one cell per step
    planner = OptimalPlanner(radio_map, cfg.step_length, cfg.reward.w_r)
    for _ in range(4):
        while True:
            a, b = rng.integers(0, 6, size=2), rng.integers(0, 6, size=2)
            manhattan = np.abs(a - b).sum()
            if 2 <= manhattan <= 5:
                break
        start, target = (a + 0.5) * 5.0, (b + 0.5) * 5.0
        expected = brute_force_cost(radio_map, cfg, start, target, depth=8)  # covers every optimal path here
        got = planner.optimal_costs(start[None], target[None])[0]
        assert got == pytest.approx(expected, abs=1e-9)


def test_off_grid_target_and_uniform_map():
    radio_map = make_map(np.zeros((40, 40)))
    planner = OptimalPlanner(radio_map, 20.0, 0.8)
    # on a map without outage the optimum is the number of moves into the 20 m goal disc
    cost = planner.optimal_costs(np.array([[12.5, 12.5]]), np.array([[101.0, 12.5]]))[0]
    assert cost == 4.0  # 12.5 -> 92.5 m is 4 moves; 92.5 is within 20 m of 101


def test_evaluation_pairs_are_seeded_and_apart():
    la, ta = Area(150, 150, 200, 200), Area(700, 380, 400, 400)
    a1, b1 = evaluation_pairs(la, ta, 100, 7, (0.0, 0.0), 5.0, 20.0)
    a2, b2 = evaluation_pairs(la, ta, 100, 7, (0.0, 0.0), 5.0, 20.0)
    np.testing.assert_array_equal(a1, a2)
    np.testing.assert_array_equal(b1, b2)
    assert (np.linalg.norm(a1 - b1, axis=1) > 40.0).all()


@pytest.mark.parametrize("seed", range(3))
def test_shaped_reward_has_the_planners_optimum(seed):
    """Solved exactly, the shaped reward flies the planner's optimal cost: shaping keeps the optimum."""
    from uav_tl.env.planner import reward_optimal_episode
    from uav_tl.radio import procedural_radio_map

    radio_map = procedural_radio_map(width_m=320, height_m=240, n_stations=3, seed=seed)
    cfg = WorldConfig()
    planner = OptimalPlanner(radio_map, cfg.step_length, cfg.reward.w_r)
    launches, targets = evaluation_pairs(
        Area(60, 60, 100, 100),
        Area(230, 160, 150, 150),
        5,
        seed,
        radio_map.origin,
        radio_map.cell_size,
        cfg.step_length,
    )
    optimum = planner.optimal_costs(launches, targets)
    for launch, target, best in zip(launches, targets, optimum):
        reached, cost = reward_optimal_episode(radio_map, cfg, launch, target)
        assert reached and cost == pytest.approx(best, rel=1e-3)
