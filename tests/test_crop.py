"""The egocentric metric crop observation (``env.obs_mode=crop``, docs/world.md "The crop observation")."""

import numpy as np
import pytest
import torch
from conftest import make_map
from tensordict import TensorDict
from torchrl.envs.utils import check_env_specs

from uav_tl.env import Area, UAVWorld, WorldConfig
from uav_tl.env import dynamics as dyn
from uav_tl.env.gym_env import RadioMapGymEnv

LAUNCH, TARGET = Area(50, 50, 40, 40), Area(150, 150, 40, 40)
S = dyn.CROP_SCALARS


def crop_of(obs: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
    """(psi, off-map mask), each k x k (rows south to north, columns west to east)."""
    img = np.asarray(obs)[S:].reshape(2, k, k)
    return img[0], img[1]


def observe(radio_map, positions, targets, **cfg):
    env = UAVWorld(radio_map, WorldConfig(obs_mode="crop", **cfg), LAUNCH, TARGET, num_envs=len(positions))
    td = env.reset(
        TensorDict(
            init_position=torch.tensor(positions, dtype=torch.float32),
            init_target=torch.tensor(targets, dtype=torch.float32),
            batch_size=[len(positions)],
        )
    )
    return td["observation"].numpy()


def test_layout_is_scalars_then_two_channels():
    assert dyn.obs_layout("crop", 5, 31) == (6, 2, 31)
    assert dyn.obs_dim("crop", 5, 31) == 6 + 2 * 31 * 31
    assert dyn.obs_dim("patch", 5) == 33 and dyn.obs_layout("relative", 5) == (8, 0, 0)
    assert dyn.image_layout(6 + 2 * 9, 3) == (6, 2) and dyn.image_layout(33, 5) == (8, 1)


def test_a_known_crop_on_a_hand_made_map():
    # 40 x 40 cells of 5 m; psi of cell (iy, ix) = (iy * 40 + ix) / 1600, unique per cell
    psi = (np.arange(1600, dtype=np.float64).reshape(40, 40) / 1600).astype(np.float32)
    m = make_map(psi)
    obs = observe(m, [[102.5, 52.5]], [[152.5, 92.5]], crop_cells=5, crop_cell_m=10.0)[0]
    off = np.array([50.0, 40.0])
    np.testing.assert_allclose(obs[:2], off / 500, rtol=1e-6)
    np.testing.assert_allclose(obs[2:4], np.tanh(off / 100), rtol=1e-6)
    np.testing.assert_allclose(obs[4:6], np.tanh(off / 20), rtol=1e-6)
    got, mask = crop_of(obs, 5)
    # the UAV is in cell (10, 20); points 10 m = 2 cells apart
    rows, cols = 10 + 2 * np.arange(-2, 3), 20 + 2 * np.arange(-2, 3)
    np.testing.assert_allclose(got, psi[np.ix_(rows, cols)])
    assert not mask.any()


def test_off_map_points_are_masked_and_read_outage():
    m = make_map(np.zeros((40, 40)))
    obs = observe(m, [[2.5, 197.5]], [[100.0, 100.0]], crop_cells=5, crop_cell_m=10.0)[0]
    got, mask = crop_of(obs, 5)
    # UAV in the north-west corner cell: columns west of it and rows north of it are off the map
    expect = np.zeros((5, 5), bool)
    expect[:, :2] = True  # west
    expect[3:, :] = True  # north (rows run south to north)
    np.testing.assert_array_equal(mask, expect)
    np.testing.assert_array_equal(got, expect.astype(np.float32))  # psi = 1 off the map, 0 on it


def test_the_crop_is_metric_whatever_the_cell_size():
    rng = np.random.default_rng(0)
    field = rng.random((20, 20)).astype(np.float32)  # one field at 10 m resolution, 200 m across
    coarse = make_map(field, cell=10.0)
    fine = make_map(np.repeat(np.repeat(field, 2, 0), 2, 1), cell=5.0)
    pos = [[105.0, 65.0], [15.0, 185.0]]  # cell centres of the 10 m map (inside the same cells of the 5 m one)
    fine_pos = [[107.5, 67.5], [17.5, 187.5]]
    tgt = [[150.0, 150.0], [150.0, 150.0]]
    a = observe(coarse, pos, tgt, crop_cells=31, crop_cell_m=10.0)
    b = observe(fine, fine_pos, tgt, crop_cells=31, crop_cell_m=10.0)
    np.testing.assert_array_equal(a[:, S:], b[:, S:])
    assert a[1, S + 31 * 31 :].any()  # the corner UAV sees off-map cells


def test_torch_world_and_gym_env_give_the_same_crop():
    psi = np.random.default_rng(1).random((40, 40)).astype(np.float32)
    m = make_map(psi)
    positions = [[2.5, 2.5], [102.5, 52.5], [197.5, 117.5]]
    targets = [[152.5, 152.5], [60.0, 70.0], [10.0, 190.0]]
    world = observe(m, positions, targets)
    env = RadioMapGymEnv(m, WorldConfig(obs_mode="crop"), LAUNCH, TARGET)
    for i, (p, t) in enumerate(zip(positions, targets)):
        obs, _ = env.reset(seed=0, options={"launch": p, "target": t})
        assert env.observation_space.contains(obs)
        np.testing.assert_allclose(obs, world[i], rtol=1e-6, atol=1e-7)


def test_crop_env_specs_and_a_short_rollout():
    from uav_tl.radio import procedural_radio_map

    env = UAVWorld(
        procedural_radio_map(), WorldConfig(obs_mode="crop"), Area(150, 150, 200, 200), Area(700, 380, 400, 400), 8
    )
    check_env_specs(env)
    traj = env.rollout(20, break_when_any_done=False)
    obs = traj["next", "observation"]
    assert obs.shape == (8, 20, 6 + 2 * 31 * 31)
    assert obs.abs().max() <= 3.0


def test_even_crop_sizes_are_refused(flat_map):
    with pytest.raises(ValueError, match="crop_cells must be odd"):
        UAVWorld(flat_map, WorldConfig(obs_mode="crop", crop_cells=4), LAUNCH, TARGET)


def test_the_last_observation_of_a_uav_that_left_the_map_is_exact():
    from uav_tl.env import RewardParams

    m = make_map(np.zeros((40, 40)))
    cfg = WorldConfig(obs_mode="crop", crop_cells=5, reward=RewardParams(edge="exit"))
    env = UAVWorld(m, cfg, LAUNCH, TARGET, num_envs=1)
    td = env.reset(
        TensorDict(
            init_position=torch.tensor([[2.5, 102.5]]), init_target=torch.tensor([[100.0, 100.0]]), batch_size=[1]
        )
    )
    td["action"] = torch.tensor([3])  # west, off the map: x = -17.5
    out = env.step(td)["next"]
    assert out["terminated"].all()
    _, mask = crop_of(out["observation"][0].numpy(), 5)
    # sample points at x = -37.5, -27.5, -17.5, -7.5 (off) and 2.5 (on the map)
    expect = np.zeros((5, 5))
    expect[:, :4] = 1
    np.testing.assert_array_equal(mask, expect)
    gym_env = RadioMapGymEnv(m, cfg, LAUNCH, TARGET)
    gym_env.reset(seed=0, options={"launch": [2.5, 102.5], "target": [100.0, 100.0]})
    obs, *_ = gym_env.step(3)
    np.testing.assert_allclose(obs, out["observation"][0].numpy(), rtol=1e-6, atol=1e-7)


# -- the coarse view (env.crop_coarse_m) -------------------------------------------------------------


def coarse_of(obs: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(mean psi, mean off-map share, target point) of the coarse view, each k x k."""
    img = np.asarray(obs)[S:].reshape(5, k, k)
    return img[2], img[3], img[4]


def test_the_coarse_view_adds_three_channels():
    assert dyn.obs_layout("crop", 5, 15, 80.0) == (6, 5, 15)
    assert dyn.obs_dim_of(WorldConfig(obs_mode="crop", crop_cells=15, crop_coarse_m=80.0)) == 6 + 5 * 225
    assert dyn.obs_dim_of(WorldConfig(obs_mode="patch", crop_coarse_m=80.0)) == 33  # a crop option only
    assert dyn.image_layout(6 + 5 * 9, 3) == (6, 5)


def test_a_known_coarse_view_on_a_hand_made_map():
    psi = (np.arange(1600, dtype=np.float64).reshape(40, 40) / 1600).astype(np.float32)
    m = make_map(psi)
    # UAV in cell (1, 20), by the southern edge; coarse points 20 m = 4 cells apart, each the mean of the
    # 5 x 5 cells (25 m) around it
    obs = observe(m, [[102.5, 7.5]], [[145.0, -33.0]], crop_cells=5, crop_cell_m=10.0, crop_coarse_m=20.0)[0]
    mean, share, target = coarse_of(obs, 5)
    padded = np.pad(psi, 12, constant_values=1.0)  # off the map reads psi 1
    offmap = np.pad(np.zeros_like(psi), 12, constant_values=1.0)
    for r, iy in enumerate(1 + 4 * np.arange(-2, 3)):
        for c, ix in enumerate(20 + 4 * np.arange(-2, 3)):
            square = np.s_[iy + 10 : iy + 15, ix + 10 : ix + 15]
            np.testing.assert_allclose(mean[r, c], padded[square].mean(), rtol=1e-5)
            np.testing.assert_allclose(share[r, c], offmap[square].mean(), rtol=1e-5)
    np.testing.assert_allclose(share[:, 0], [1.0, 1.0, 0.2, 0.0, 0.0])  # rows run south to north
    # the target is 42.5 m east and 40.5 m south: 2 points east, 2 south (the view's south-east corner)
    expect = np.zeros((5, 5))
    expect[0, 4] = 1
    np.testing.assert_array_equal(target, expect)


def test_a_target_beyond_the_coarse_view_is_marked_on_its_edge():
    m = make_map(np.zeros((40, 40)))
    far = [[102.5 + 5000.0, 102.5 + 2500.0], [102.5 + 5000.0, 102.5 + 30.0], [102.5 - 600.0, 102.5 - 1000.0]]
    obs = observe(m, [[102.5, 102.5]] * 3, far, crop_cells=5, crop_coarse_m=20.0)
    views = [coarse_of(o, 5)[2] for o in obs]
    assert all(v.sum() == 1 for v in views)
    # drawn in along the bearing: east-north-east to the east edge one point north, due east to the
    # east edge's middle, south-south-west to the south edge one point west
    assert views[0][3, 4] == 1 and views[1][2, 4] == 1 and views[2][0, 1] == 1


def test_the_coarse_view_is_the_same_in_every_world():
    from uav_tl.env import MultiCityWorld

    psi = np.random.default_rng(2).random((40, 40)).astype(np.float32)
    m = make_map(psi)
    cfg = dict(obs_mode="crop", crop_cells=7, crop_cell_m=10.0, crop_coarse_m=30.0)
    positions = [[2.5, 2.5], [102.5, 52.5], [197.5, 117.5]]
    targets = [[152.5, 152.5], [60.0, 70.0], [10.0, 190.0]]
    world = observe(m, positions, targets, **{k: v for k, v in cfg.items() if k != "obs_mode"})
    env = RadioMapGymEnv(m, WorldConfig(**cfg), LAUNCH, TARGET)
    for i, (p, t) in enumerate(zip(positions, targets)):
        obs, _ = env.reset(seed=0, options={"launch": p, "target": t})
        assert env.observation_space.contains(obs)
        np.testing.assert_allclose(obs, world[i], rtol=1e-6, atol=1e-6)
    other = make_map(np.ones((30, 20), np.float32), cell=10.0)
    multi = MultiCityWorld([(other, LAUNCH, TARGET), (m, LAUNCH, TARGET)], WorldConfig(**cfg), num_envs=3)
    td = multi.reset(
        TensorDict(
            init_position=torch.tensor(positions),
            init_target=torch.tensor(targets),
            city_index=torch.ones(3, 1, dtype=torch.int64),
            batch_size=[3],
        )
    )
    np.testing.assert_allclose(td["observation"].numpy(), world, rtol=1e-6, atol=1e-6)
    check_env_specs(multi)
