import numpy as np
import pytest
import torch
from conftest import make_map
from tensordict import TensorDict
from torchrl.envs import Compose, ObservationNorm, RewardSum, StepCounter, TransformedEnv
from torchrl.envs.utils import check_env_specs

from uav_tl.env import Area, RewardParams, UAVWorld, WorldConfig, move_spec
from uav_tl.env import dynamics as dyn
from uav_tl.env.gym_env import RadioMapGymEnv  # the gymnasium env's own tests: test_gym.py
from uav_tl.radio import procedural_radio_map

N, S, E, W = 0, 1, 2, 3
LAUNCH, TARGET = Area(50, 50, 40, 40), Area(150, 150, 40, 40)


def world(radio_map, n=2, **cfg):
    return UAVWorld(radio_map, WorldConfig(**cfg), LAUNCH, TARGET, num_envs=n)


def fly(env, starts, targets, actions):
    """Reset to given pairs, then apply ``actions`` ([T, N]); returns the list of step outputs."""
    n = len(starts)
    td = env.reset(
        TensorDict(
            init_position=torch.tensor(starts, dtype=torch.float32),
            init_target=torch.tensor(targets, dtype=torch.float32),
            batch_size=[n],
        )
    )
    outs = []
    for a in actions:
        td["action"] = torch.tensor(a)
        td = env.step(td)
        outs.append(td["next"].clone())
        td = td["next"]
    return outs


@pytest.mark.parametrize("obs_mode", ["paper", "relative", "patch"])
@pytest.mark.parametrize("n", [1, 64])
def test_torchrl_specs(obs_mode, n):
    env = UAVWorld(
        procedural_radio_map(),
        WorldConfig(obs_mode=obs_mode),
        Area(150, 150, 200, 200),
        Area(700, 380, 400, 400),
        num_envs=n,
    )
    check_env_specs(env)


def test_shaped_reward_progress_goal_and_exit(flat_map):
    env = world(flat_map, reward=RewardParams(edge="exit"))  # the default edge is the fence (next tests)
    # UAV 0 flies east towards a target 100 m away; UAV 1 leaves the map to the west.
    out = fly(env, [[52.5, 52.5], [12.5, 52.5]], [[152.5, 52.5], [152.5, 52.5]], [[E, W]])[0]
    r = out["reward"].squeeze(-1)
    assert r[0].item() == pytest.approx(0.1 * (-1 + 0.995 * (-80 / 20) + 100 / 20), abs=1e-5)
    # leaving: psi counts as 1 off the map, the exit penalty applies, and Phi(s') is kept
    assert r[1].item() == pytest.approx(0.1 * (-(1 + 5.0) + 0.995 * (-160 / 20) + 140 / 20 - 100), abs=1e-5)
    assert out["terminated"].squeeze(-1).tolist() == [False, True]
    assert out["success"].squeeze(-1).tolist() == [False, False]

    out = fly(env, [[112.5, 52.5], [52.5, 52.5]], [[152.5, 52.5], [152.5, 52.5]], [[E, N]])[0]
    # one step to within 20 m: reached, Phi(goal) = 0, goal bonus
    assert out["reward"][0].item() == pytest.approx(0.1 * (-1 + 2 + 2), abs=1e-5)
    assert out["terminated"].squeeze(-1).tolist() == [True, False]
    assert out["success"].squeeze(-1).tolist() == [True, False]


def test_paper_reward_as_written(flat_map):
    env = world(flat_map, reward=RewardParams(kind="paper", w_r=0.8, edge="exit"))  # env=paper
    out = fly(env, [[52.5, 52.5], [12.5, 52.5]], [[152.5, 52.5], [152.5, 52.5]], [[E, W]])[0]
    assert out["reward"][0].item() == pytest.approx(-80 - 0 - 1)
    assert out["reward"][1].item() == pytest.approx(-160 - 0.8 - 1 - 10000)
    out = fly(env, [[112.5, 52.5]] * 2, [[152.5, 52.5]] * 2, [[E, W]])[0]
    assert out["reward"][0].item() == pytest.approx(-20 - 1 + 2000)


def test_outage_count_psi_sum_and_cost():
    psi = np.zeros((40, 40), dtype=np.float32)
    psi[10, 14] = 0.9  # the cell at x = 72.5, y = 52.5
    sinr = np.where(psi > 0.5, -2.0, 10.0)
    env = world(make_map(psi, sinr))
    outs = fly(env, [[52.5, 52.5]] * 2, [[192.5, 192.5]] * 2, [[E, N], [W, S]])
    last = outs[-1]
    assert last["episode_steps"].squeeze(-1).tolist() == [2, 2]
    assert last["outage_count"].squeeze(-1).tolist() == [1, 0]
    assert last["psi_sum"][0].item() == pytest.approx(0.9)
    assert last["cost"][0].item() == pytest.approx(2 + 5.0 * 0.9)
    assert last["cost"][1].item() == pytest.approx(2.0)


def test_truncation_after_max_steps(flat_map):
    env = world(flat_map, n=1, max_steps=3)
    outs = fly(env, [[52.5, 52.5]], [[192.5, 192.5]], [[E], [W], [E]])
    assert [o["truncated"].item() for o in outs] == [False, False, True]
    assert not any(o["terminated"].item() for o in outs)
    assert outs[-1]["done"].item()


def test_targets_follow_the_moving_users(flat_map):
    env = world(flat_map, n=256)
    a = env.reset()["target"].clone()
    b = env.reset()["target"].clone()
    lo, hi = torch.tensor(TARGET.lo, dtype=torch.float32), torch.tensor(TARGET.hi, dtype=torch.float32)
    assert ((a >= lo) & (a <= hi)).all() and ((b >= lo) & (b <= hi)).all()
    moved = (a - b).norm(dim=-1)
    assert moved.mean() > 5.0  # the hotspot drifts between episodes ...
    assert moved.mean() < 40.0 * 1.5  # ... by about drift / sqrt(n_users) + drift, not arbitrarily
    pos = env.reset()["position"]
    assert ((pos - 2.5) % 5.0 == 0).all()  # launches at cell centres


def test_batched_world_and_gym_env_agree():
    """Both backends call the same dynamics: same pairs and actions give the same rewards and observations."""
    rm = procedural_radio_map(seed=5)
    cfg = WorldConfig(obs_mode="patch")
    launch, target = Area(150, 150, 200, 200), Area(700, 380, 400, 400)
    env = UAVWorld(rm, cfg, launch, target, num_envs=1)
    genv = RadioMapGymEnv(rm, cfg, launch, target)
    start, goal = [102.5, 187.5], [640.0, 333.3]
    obs, _ = genv.reset(seed=0, options={"launch": start, "target": goal})
    rng = np.random.default_rng(0)
    actions = rng.choice([E, N, E, E, S], size=30)
    outs = fly(env, [start], [goal], [[a] for a in actions])
    for a, out in zip(actions, outs):
        obs, reward, term, trunc, info = genv.step(a)
        np.testing.assert_allclose(out["observation"][0].numpy(), obs, rtol=1e-5, atol=1e-5)
        assert out["reward"].item() == pytest.approx(reward, rel=1e-5, abs=1e-6)
        assert out["terminated"].item() == term
        if term:
            break


def test_bad_inputs_raise_clear_errors(flat_map):
    with pytest.raises(ValueError, match="env.obs_mode='pixels' is not one of paper, relative, patch"):
        world(flat_map, obs_mode="pixels")
    with pytest.raises(ValueError, match="launch area .* lies outside the map"):
        UAVWorld(flat_map, WorldConfig(), Area(-50, 50, 200, 200), TARGET)
    with pytest.raises(ValueError, match="target area .* lies outside the map"):
        UAVWorld(flat_map, WorldConfig(), LAUNCH, Area(190, 190, 400, 400))
    with pytest.raises(ValueError, match="whole number of 5 m cells"):
        world(flat_map, step_time=0.33)
    with pytest.raises(ValueError, match="env.reward.kind='dense' is not one of paper, shaped"):
        world(flat_map, reward=RewardParams(kind="dense"))


def test_returned_tensors_do_not_alias_the_state(flat_map):
    """TorchRL's collector writes into returned tensors in place: they must be copies."""
    env = world(flat_map)
    td = env.reset()
    start = td["position"].clone()
    for k in ("observation", "position", "target", "episode_steps", "cost"):
        td[k].zero_()
    td["action"] = torch.tensor([E, N])
    out = env.step(td)["next"]
    assert torch.equal(out["position"], start + torch.tensor([[20.0, 0.0], [0.0, 20.0]]))
    assert out["episode_steps"].squeeze(-1).tolist() == [1, 1]
    out["position"].zero_()
    assert torch.equal(env.step(out.set("action", torch.tensor([W, S])))["next", "position"], start)


def test_fence_refuses_a_move_off_the_map(flat_map):
    env = world(flat_map)  # the default edge
    out = fly(env, [[52.5, 52.5], [12.5, 52.5]], [[152.5, 52.5], [152.5, 52.5]], [[E, W]])[0]
    assert out["position"][1].tolist() == [12.5, 52.5]  # it stayed
    assert out["terminated"].squeeze(-1).tolist() == [False, False]
    assert out["cost"][1].item() == pytest.approx(1.0)  # the cost of the cell it stays in (psi = 0 here)
    with pytest.raises(ValueError, match="env.reward.edge='wall' is not one of fence, exit"):
        world(flat_map, reward=RewardParams(edge="wall"))


def test_exploring_starts_launch_anywhere_but_evaluation_pairs_are_kept(flat_map):
    from uav_tl.env.world import draw_launches

    env = world(flat_map, n=4)
    rng = np.random.default_rng(0)
    inside = lambda p: (np.abs(p - [LAUNCH.cx, LAUNCH.cy]) <= LAUNCH.width / 2).all(1)  # noqa: E731
    assert inside(draw_launches(rng, 2000, LAUNCH, env.geo, 0.0)).all()
    p = draw_launches(rng, 2000, LAUNCH, env.geo, 0.5)
    lo, hi = np.array(flat_map.origin), np.array(flat_map.origin) + [env.geo.width, env.geo.height]
    assert ((p >= lo) & (p <= hi)).all()
    assert np.allclose((p - lo) % env.geo.cell, env.geo.cell / 2)  # cell centres
    share_outside = 1 - inside(p).mean()
    launch_share = LAUNCH.width * LAUNCH.height / (env.geo.width * env.geo.height)
    assert share_outside == pytest.approx(0.5 * (1 - launch_share), abs=0.04)
    # given start positions (how evaluation flies its pairs) are never replaced
    explore = world(flat_map, n=2, explore_starts=1.0)
    out = fly(explore, [[52.5, 52.5], [62.5, 72.5]], [[152.5, 52.5]] * 2, [[E, N]])[0]
    assert out["position"].tolist() == [[72.5, 52.5], [62.5, 92.5]]
    with pytest.raises(ValueError, match=r"env.explore_starts=1.5 is outside its range \[0, 1\]"):
        world(flat_map, explore_starts=1.5)


def test_from_city_and_torchrl_transforms_keep_the_specs():
    """``UAVWorld.from_city`` builds a city's world in one call; TorchRL's common transforms
    (StepCounter's default key included) stack on it and the specs still hold."""
    world = UAVWorld.from_city("york", num_envs=3, seed=1)
    assert world.batch_size == (3,) and world.radio_map.provenance.channel_model
    env = TransformedEnv(
        world, Compose(StepCounter(), RewardSum(), ObservationNorm(loc=0.0, scale=1.0, in_keys=["observation"]))
    )
    check_env_specs(env)
    td = env.rollout(5, break_when_any_done=False)
    assert td["next", "step_count"].shape == (3, 5, 1) and "episode_steps" in td["next"].keys()
    with pytest.raises(Exception, match="unknown city 'atlantis'"):
        UAVWorld.from_city("atlantis")


@pytest.mark.parametrize("obs_mode", ["patch", "crop"])
def test_partial_resets_observe_every_row_afresh(obs_mode):
    """A step hands out its observation without keeping it and a partial reset gathers only its
    rows: after every ``step_and_maybe_reset`` each row's observation is still the one of its
    position and target, the reset rows' and the others', and the step's own stays the pre-reset one."""
    cfg = WorldConfig(obs_mode=obs_mode, crop_cells=7, max_steps=7)
    env = UAVWorld(procedural_radio_map(), cfg, Area(150, 150, 200, 200), Area(700, 380, 400, 400), num_envs=16)
    gen = torch.Generator().manual_seed(0)
    td, resets, held = env.reset(), 0, []
    for _ in range(30):
        td["action"] = torch.randint(0, 4, (16,), generator=gen)
        data, td = env.step_and_maybe_reset(td)
        held.append((data["next", "observation"], data["next", "observation"].clone()))
        done = data["next", "done"].reshape(-1)
        resets += int(done.sum())
        nxt = data["next"]
        torch.testing.assert_close(td["observation"], env._observe(td["position"], td["target"]))
        torch.testing.assert_close(nxt["observation"], env._observe(nxt["position"], nxt["target"]))
        assert torch.equal(td["observation"][~done], nxt["observation"][~done])
    assert resets > 16  # partial resets did happen (episodes of at most 7 steps)
    assert all(torch.equal(a, b) for a, b in held)  # what was handed out is not written again


def test_the_action_count_is_the_worlds_moves():
    """One source for the number of actions: the world's moves (the batched world, the gymnasium env
    and agents built without a world all read it)."""
    rm = make_map(np.zeros((20, 20)))
    gym_env = RadioMapGymEnv(rm, WorldConfig(), Area(10, 10, 20, 20), Area(70, 70, 20, 20))
    world = UAVWorld(rm, WorldConfig(), Area(10, 10, 20, 20), Area(70, 70, 20, 20), num_envs=2)
    assert move_spec().space.n == len(dyn.MOVES) == gym_env.action_space.n == world.action_spec.space.n
