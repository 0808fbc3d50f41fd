"""One batched world over several cities (``UAVWorld.from_cities``, ``MultiCityWorld``)."""

import numpy as np
import pytest
import torch
from conftest import make_map
from tensordict import TensorDict
from torchrl.envs.utils import check_env_specs

from uav_tl.env import Area, UAVWorld, WorldConfig
from uav_tl.env import dynamics as dyn
from uav_tl.env.world import MultiCityWorld

CROP = WorldConfig(obs_mode="crop", crop_cells=9)
E = 2


def clear_and_outage(n=64, seed=0, cfg=CROP, k_clear=1):
    """City 0: 40 x 40 cells of 5 m, psi = 0; city 1: 30 x 50 cells of 10 m, all outage (psi = 1)."""
    clear = make_map(np.zeros((40, 40)))
    dark = make_map(np.ones((30, 50)), cell=10.0)
    cities = [(clear, Area(50, 50, 40, 40), Area(150, 150, 40, 40))] * k_clear
    cities.append((dark, Area(100, 100, 60, 60), Area(350, 150, 100, 100)))
    return MultiCityWorld(cities, cfg, num_envs=n, seed=seed)


def within(xy: torch.Tensor, area: Area) -> bool:
    lo, hi = torch.as_tensor(area.lo, dtype=xy.dtype), torch.as_tensor(area.hi, dtype=xy.dtype)
    return bool(((xy >= lo) & (xy <= hi)).all())


def test_specs_and_a_rollout():
    env = clear_and_outage(16)
    check_env_specs(env)
    traj = env.rollout(30, break_when_any_done=False)
    assert traj["next", "observation"].shape == (16, 30, dyn.obs_dim("crop", 5, 9))


def test_every_city_is_flown_about_uniformly_and_the_draw_is_seeded():
    env = clear_and_outage(256, k_clear=3)  # 4 cities
    counts = np.zeros(4)
    for _ in range(20):
        counts += np.bincount(env.reset()["city_index"].reshape(-1).numpy(), minlength=4)
    share = counts / counts.sum()
    assert (share > 0.2).all() and (share < 0.3).all()
    a = clear_and_outage(32, seed=3).reset()
    b = clear_and_outage(32, seed=3).reset()
    c = clear_and_outage(32, seed=4).reset()
    for key in ("city_index", "position", "target", "observation"):
        assert torch.equal(a[key], b[key])
    assert not torch.equal(a["city_index"], c["city_index"])


def test_each_uav_reads_and_pays_its_own_city():
    env = clear_and_outage(64, cfg=WorldConfig(obs_mode="crop", crop_cells=9, explore_starts=0.0))
    td = env.reset()
    city = td["city_index"].reshape(-1)
    assert 0 < int(city.sum()) < 64
    obs = td["observation"]
    k2 = 9 * 9
    psi, mask = obs[:, 6 : 6 + k2], obs[:, 6 + k2 :]
    on_map = mask == 0
    # on the map, the outage city reads psi = 1 and the clear city psi = 0
    assert (psi[city == 1][on_map[city == 1]] == 1).all()
    assert (psi[city == 0][on_map[city == 0]] == 0).all()
    # launches lie in each city's own launch area
    pos = td["position"]
    for c in (0, 1):
        assert within(pos[city == c], env.launch_areas[c])
    td["action"] = torch.full((64,), E)
    out = env.step(td)["next"]
    psi_sum = out["psi_sum"].reshape(-1)
    assert (psi_sum[city == 1] == 1).all() and (psi_sum[city == 0] == 0).all()
    assert (out["outage_count"].reshape(-1)[city == 1] == 1).all()
    # the per-step cost 1 + w_r psi: the outage city pays w_r more
    cost = out["cost"].reshape(-1)
    assert torch.allclose(cost[city == 1], torch.tensor(1 + CROP.reward.w_r))


def test_targets_come_from_each_citys_users():
    env = clear_and_outage(128)
    for _ in range(5):
        td = env.reset()
        city, tgt = td["city_index"].reshape(-1), td["target"]
        assert within(tgt[city == 0], env.target_areas[0]) and within(tgt[city == 1], env.target_areas[1])
        assert not within(tgt[city == 0], env.target_areas[1])


def test_given_cities_and_pairs_fly_as_one_city_world_does():
    """A UAV given city 0 sees exactly what a one-city world of that map shows for the same pair."""
    env = clear_and_outage(2, cfg=WorldConfig(obs_mode="crop", crop_cells=9, explore_starts=0.0))
    pos = torch.tensor([[52.5, 52.5], [105.0, 105.0]])
    tgt = torch.tensor([[152.5, 152.5], [400.0, 200.0]])
    td = env.reset(TensorDict(init_position=pos, init_target=tgt, city_index=torch.tensor([[0], [1]]), batch_size=[2]))
    single = UAVWorld(env.radio_maps[1], env.cfg, env.launch_areas[1], env.target_areas[1], num_envs=1)
    one = single.reset(TensorDict(init_position=pos[1:], init_target=tgt[1:], batch_size=[1]))
    torch.testing.assert_close(td["observation"][1:], one["observation"])
    td["action"] = torch.tensor([E, E])
    one["action"] = torch.tensor([E])
    a, b = env.step(td)["next"], single.step(one)["next"]
    for key in ("observation", "reward", "position", "cost"):
        torch.testing.assert_close(a[key][1:], b[key])


def test_world_state_round_trip_includes_the_city():
    env = clear_and_outage(32, seed=1)
    td = env.reset()
    td["action"] = torch.randint(0, 4, (32,), generator=torch.Generator().manual_seed(0))
    _, td = env.step_and_maybe_reset(td)
    state = env.world_state()
    assert torch.equal(state["tensors"]["city"], td["city_index"].reshape(-1))
    assert state["users"].shape == (2, 32, 2)
    other = clear_and_outage(32, seed=9)
    other.reset()
    other.load_world_state(state)
    a, b = env.reset(), other.reset()  # the same future: cities, launches and targets
    for key in ("city_index", "position", "target", "observation"):
        assert torch.equal(a[key], b[key])


def test_other_observation_modes_are_refused_in_one_line():
    with pytest.raises(ValueError, match="obs_mode=crop only") as err:
        clear_and_outage(4, cfg=WorldConfig(obs_mode="patch"))
    assert "\n" not in str(err.value)


def test_partial_resets_observe_every_row_in_its_own_city():
    """As in one city's world (test_env.py): after each partial reset every row observes its own
    position and target on its own city's map, whether it was reset (perhaps into another city) or not."""
    env = clear_and_outage(16, cfg=WorldConfig(obs_mode="crop", crop_cells=5, max_steps=6))
    gen = torch.Generator().manual_seed(0)
    td, switched = env.reset(), 0
    for _ in range(25):
        city = td["city_index"].clone()
        td["action"] = torch.randint(0, 4, (16,), generator=gen)
        data, td = env.step_and_maybe_reset(td)
        switched += int((td["city_index"] != city).sum())
        torch.testing.assert_close(td["observation"], env._observe(td["position"], td["target"]))
    assert switched > 0
