"""The gymnasium env ``uav_tl/RadioMap-v0``: gymnasium's and SB3's checkers, ``make`` keywords, the
episode limit, ``is_success``, rendering, and registration the gymnasium way (``import uav_tl.env``,
``"uav_tl.env:uav_tl/RadioMap-v0"`` in fresh spawned workers)."""

import os
import subprocess
import sys
import textwrap
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from uav_tl.cities.catalog import CityConfig, CityError, build_city
from uav_tl.env import RewardParams, UserModel, WorldConfig
from uav_tl.env import render as draw
from uav_tl.env.config import paper_world
from uav_tl.env.gym_env import ENV_ID, RadioMapGymEnv
from uav_tl.env.registration import GYM_ENTRY_POINT, GYM_MAX_EPISODE_STEPS
from uav_tl.radio import RadioConfig, procedural_radio_map

N, S, E, W = 0, 1, 2, 3
ANALYTIC = RadioConfig(channel="analytic")  # a built-in city's map without ray tracing (about a second)


def make(**kwargs):
    kwargs.setdefault("city", "york")
    kwargs.setdefault("radio", ANALYTIC)
    return gym.make(ENV_ID, **kwargs)


def run_python(code: str, timeout: float = 300) -> subprocess.CompletedProcess:
    """``code`` in a fresh interpreter of this environment, outside the checkout (nothing imported
    from this process, the checkout not on the path)."""
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    return subprocess.run(
        [sys.executable, "-c", textwrap.dedent(code)],
        capture_output=True,
        text=True,
        timeout=timeout,
        cwd=os.path.dirname(sys.executable),
        env=env,
    )


# checkers -----------------------------------------------------------------------------------
@pytest.mark.parametrize("obs_mode", ["paper", "relative", "patch"])
def test_gymnasium_checker(obs_mode):
    env = make(obs_mode=obs_mode, render_mode="rgb_array")
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # gymnasium's checker reports through warnings
        check_env(env.unwrapped)  # the render mode included, and re-made through the spec
    check_env(gym.make(ENV_ID, cfg=WorldConfig(obs_mode=obs_mode)).unwrapped)  # the default city


@pytest.mark.parametrize("obs_mode", ["paper", "patch"])
def test_stable_baselines3_checker(obs_mode):
    sb3_checker = pytest.importorskip("stable_baselines3.common.env_checker")
    env = make(obs_mode=obs_mode, render_mode="rgb_array")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        sb3_checker.check_env(env.unwrapped, warn=True)


# make(...) keywords ---------------------------------------------------------------------------
def test_make_keywords_reach_the_world():
    env = make(obs_mode="relative", reward={"w_r": 0.8, "edge": "exit"}, explore_starts=0.0, users={"n_users": 5})
    u = env.unwrapped
    assert u.city_name == "york" and u.radio_map.provenance.channel_model.startswith("3gpp")
    assert u.observation_space.shape == (8,)
    assert u.cfg.reward == RewardParams(w_r=0.8, edge="exit") and u.cfg.users == UserModel(n_users=5)
    assert u.cfg.explore_starts == 0.0
    # the city's own areas, as UAVWorld.from_city and the command line fly it
    york = build_city(CityConfig(name="york", source="builtin"))
    assert u.launch_area == york.launch_area and u.target_area == york.target_area and u.target_area.width == 400
    # reward: a scheme name keeps the other parameters of cfg, a RewardParams replaces them
    assert make(reward="paper", cfg=paper_world()).unwrapped.cfg.reward == paper_world().reward
    assert make(reward="paper").unwrapped.cfg.reward == RewardParams(kind="paper")
    assert make(reward=RewardParams(w_r=1.0)).unwrapped.cfg.reward.w_r == 1.0
    # a CityConfig works as well as a name
    assert make(city=CityConfig(name="york", source="builtin")).unwrapped.city_name == "york"


def test_the_default_city_is_synthetic_a():
    """No city: the command line's default city, the shadowing map ``synthetic_a``, by name too."""
    default = gym.make(ENV_ID).unwrapped
    named = gym.make(ENV_ID, city="synthetic_a").unwrapped
    assert default.city_name == named.city_name == "synthetic_a"
    np.testing.assert_array_equal(default.radio_map.psi, named.radio_map.psi)
    assert default.radio_map.shape == (126, 192) and default.observation_space.shape == (33,)


def test_seed_seeds_the_first_reset():
    a, b = make(seed=7), make(seed=7)
    obs_a, _ = a.reset()
    obs_b, _ = b.reset()
    np.testing.assert_array_equal(obs_a, obs_b)
    np.testing.assert_array_equal(obs_a, make().reset(seed=7)[0])
    assert not np.array_equal(a.reset()[0], obs_a)  # later resets go on from there


def test_the_old_constructor_still_works():
    rm = procedural_radio_map(seed=5)
    env = RadioMapGymEnv(rm, WorldConfig(obs_mode="paper"))  # the paper's areas placed on the map
    assert env.launch_area.cx == 150 and env.target_area.cx == 700
    assert env.reset(seed=0)[0].shape == (5,)


def test_bad_make_arguments_fail_in_one_line():
    with pytest.raises(CityError, match=r"unknown city 'atlantis'; built-in cities: synthetic_a, .*york"):
        gym.make(ENV_ID, city="atlantis")
    with pytest.raises(TypeError, match="got an unexpected keyword argument 'obs_mod'; world settings"):
        gym.make(ENV_ID, obs_mod="patch")
    with pytest.raises(TypeError, match="unexpected keyword argument 'frameskip'"):  # what TorchRL's GymEnv retries on
        gym.make(ENV_ID, frameskip=1)
    with pytest.raises(ValueError, match="env.obs_mode='pixels' is not one of paper, relative, patch"):
        gym.make(ENV_ID, obs_mode="pixels")
    with pytest.raises(ValueError, match="env.reward.kind='dense' is not one of paper, shaped"):
        gym.make(ENV_ID, reward="dense")
    with pytest.raises(TypeError, match="reward: unknown field.* wr"):
        gym.make(ENV_ID, reward={"wr": 1.0})
    with pytest.raises(ValueError, match="render_mode='human_eye' is not supported; render modes: rgb_array"):
        RadioMapGymEnv(render_mode="human_eye")
    with pytest.raises(ValueError, match="either radio_map \\(and prior_map\\) or city"):
        RadioMapGymEnv(procedural_radio_map(), city="york")


# episodes -------------------------------------------------------------------------------------
def zigzag(env, n: int):
    """Reset to a far target and fly east-west ``n`` times (never reaching it); the last step's output."""
    env.reset(seed=0, options={"launch": [102.5, 102.5], "target": [800.0, 500.0]})
    out = None
    for i in range(n):
        out = env.step(E if i % 2 == 0 else W)
        if i < n - 1:
            assert not (out[2] or out[3]), f"the episode ended early, at step {i + 1}"
    return out


def test_max_episode_steps_is_the_worlds_and_both_cut_there():
    assert gym.spec(ENV_ID).max_episode_steps == WorldConfig().max_steps == GYM_MAX_EPISODE_STEPS == 100
    env = gym.make(ENV_ID)
    assert env.spec.max_episode_steps == 100
    _, _, terminated, truncated, info = zigzag(env, 100)
    assert truncated and not terminated and info["episode_steps"] == 100
    # the env alone cuts at the same step
    _, _, terminated, truncated, _ = zigzag(env.unwrapped, 100)
    assert truncated and not terminated
    # another length: max_steps to the env and max_episode_steps to make, the same number
    env = gym.make(ENV_ID, max_steps=30, max_episode_steps=30)
    assert env.spec.max_episode_steps == 30
    assert zigzag(env, 30)[3] and zigzag(env.unwrapped, 30)[3]


def test_is_success_on_every_step():
    env = gym.make(ENV_ID, explore_starts=0.0)
    _, info = env.reset(seed=0, options={"launch": [102.5, 102.5], "target": [162.5, 102.5]})
    assert info["is_success"] is False and info["success"] is False
    _, _, terminated, _, info = env.step(E)
    assert not terminated and info["is_success"] is False
    _, reward, terminated, _, info = env.step(E)  # 20 m from the target: reached
    assert terminated and info["is_success"] is True and info["success"] is True


# rendering ------------------------------------------------------------------------------------
def uav_pixel(img: np.ndarray) -> np.ndarray:
    """(row, column) centroid of the UAV marker's colour."""
    rows, cols = np.nonzero(np.all(img == draw.UAV_RGB, axis=-1))
    assert len(rows), "no UAV pixel in the frame"
    return np.array([rows.mean(), cols.mean()])


def test_render_draws_the_uav_path_and_target():
    env = make(render_mode="rgb_array", seed=0, explore_starts=0.0)
    u = env.unwrapped
    env.reset()
    img = env.render()
    ny, nx = u.radio_map.shape
    s = u.render_scale
    assert img.dtype == np.uint8 and img.shape == (ny * s, nx * s, 3) and max(img.shape) >= 384
    assert np.all(img == draw.TARGET_RGB, axis=-1).any() and np.all(img == draw.LAUNCH_AREA_RGB, axis=-1).any()
    before = uav_pixel(img)
    env.step(E)
    env.step(N)
    after = uav_pixel(env.render())
    per_step = u.geo.step / u.geo.cell * s  # pixels per move
    np.testing.assert_allclose(after - before, [-per_step, per_step], atol=1.0)  # north is up
    assert np.all(env.render() == draw.PATH_RGB, axis=-1).sum() >= per_step  # the path flown
    assert env.render().shape == img.shape and gym.make(ENV_ID, render_mode="rgb_array", render_scale=1).unwrapped


def test_render_without_a_render_mode_warns_and_returns_none():
    env = gym.make(ENV_ID)
    env.reset(seed=0)
    with pytest.warns(UserWarning, match="without specifying any render mode"):
        assert env.render() is None


def test_rgb_array_list_is_gymnasiums_collection():
    env = gym.make(ENV_ID, render_mode="rgb_array_list")  # gymnasium's RenderCollection over rgb_array
    env.reset(seed=0)
    env.step(E)
    frames = env.render()
    assert len(frames) == 2 and frames[0].dtype == np.uint8


# registration: gymnasium's conventions, in fresh interpreters too ------------------------------
MODULE_ID = f"uav_tl.env:{ENV_ID}"  # gymnasium imports uav_tl.env first, then makes the id


def run_script(tmp_path, code: str, timeout: float = 300) -> subprocess.CompletedProcess:
    """``code`` as a script file in a fresh interpreter of this environment, outside the checkout: a
    spawned worker imports the script again as its main module (what ``if __name__ == "__main__"``
    guards), as multiprocessing's spawn does for every script."""
    script = tmp_path / "script.py"
    script.write_text(textwrap.dedent(code))
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    return subprocess.run(
        [sys.executable, str(script)], capture_output=True, text=True, timeout=timeout, cwd=tmp_path, env=env
    )


def test_import_uav_tl_env_registers_the_id():
    spec = gym.spec(ENV_ID)
    assert (spec.entry_point, spec.max_episode_steps) == (GYM_ENTRY_POINT, GYM_MAX_EPISODE_STEPS)


def test_the_twin_id_is_the_same_env_on_the_twin_task():
    """``uav_tl/RadioMapTwin-v0``: the policy is shown the prior and its last four measurements of the
    truth; the costs are the truth's. A keyword still reaches the world."""
    import uav_tl.env

    env = gym.make("uav_tl/RadioMapTwin-v0", city="synthetic_a")
    w = env.unwrapped.cfg
    assert (w.prior, w.measurements) == (uav_tl.env.twin_world().prior, uav_tl.env.twin_world().measurements)
    obs, _ = env.reset(seed=0)
    assert obs.shape == (33 + 4,)
    assert gym.make("uav_tl/RadioMapTwin-v0", city="synthetic_a", measurements=2).unwrapped.cfg.measurements == 2


def test_nothing_registers_the_id_behind_the_users_back():
    """No ``.pth`` file and no import hook: a fresh interpreter that imports gymnasium knows no
    uav_tl id, and interpreter start imported nothing of uav_tl."""
    out = run_python(
        """
        import sys
        hooks = [type(f).__module__ for f in sys.meta_path if "uav_tl" in type(f).__module__]
        assert not hooks and "_uav_tl_gymnasium" not in sys.modules, hooks
        import gymnasium
        print("uav_tl/RadioMap-v0" in gymnasium.registry, "uav_tl" in sys.modules)
        """
    )
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["False", "False"]


def test_make_with_the_module_prefix():
    env = gym.make(MODULE_ID)
    obs, info = env.reset(seed=1)
    assert obs.shape == (33,) and info["episode_steps"] == 0 and env.spec.max_episode_steps == 100


@pytest.mark.slow
def test_a_fresh_interpreter_makes_the_module_id():
    out = run_python(
        """
        import gymnasium
        env = gymnasium.make("uav_tl.env:uav_tl/RadioMap-v0", obs_mode="relative")
        obs, info = env.reset(seed=0)
        print(type(env.unwrapped).__name__, obs.shape[0], env.spec.max_episode_steps)
        """
    )
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["RadioMapGymEnv", "8", "100"]


SB3_SPAWN = """
import sys
{prelude}
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.vec_env import SubprocVecEnv

if __name__ == "__main__":
    venv = make_vec_env({env_id!r}, n_envs=2, seed=0, vec_env_cls=SubprocVecEnv,
                        vec_env_kwargs={{"start_method": "spawn"}},
                        env_kwargs={{"city": "york", "radio": None, "obs_mode": "relative"}})
    obs = venv.reset()
    for _ in range(3):
        obs, reward, done, infos = venv.step([2, 3])
    print(obs.shape, "is_success" in infos[0], "uav_tl.env.world" in sys.modules)
    venv.close()
"""


@pytest.mark.slow
@pytest.mark.parametrize(
    "prelude, env_id",
    [
        ("", MODULE_ID),  # the main process never imports uav_tl: each worker does, from the id
        ("import uav_tl.env", ENV_ID),  # the script's import runs again in each spawned worker
        ("import gymnasium, uav_tl.env\ngymnasium.register_envs(uav_tl.env)", ENV_ID),  # ale-py's idiom
    ],
    ids=["module-id", "import", "register_envs"],
)
def test_stable_baselines3_subprocess_vec_env_under_spawn(tmp_path, prelude, env_id):
    """SB3's SubprocVecEnv with ``start_method="spawn"``: its workers are fresh interpreters."""
    pytest.importorskip("stable_baselines3")
    out = run_script(tmp_path, SB3_SPAWN.format(prelude=prelude, env_id=env_id))
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["(2,", "8)", "True", "False"]


@pytest.mark.slow
def test_gymnasium_async_vector_env_with_the_module_id():
    out = run_python(
        """
        import gymnasium
        envs = gymnasium.make_vec("uav_tl.env:uav_tl/RadioMap-v0", num_envs=2, vectorization_mode="async",
                                  vector_kwargs={"context": "spawn"})
        obs, info = envs.reset(seed=0)
        obs, *_ = envs.step([0, 1])
        print(obs.shape)
        envs.close()
        """
    )
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "(2, 33)"


@pytest.mark.slow
def test_torchrl_gym_env_with_the_module_id():
    """TorchRL's GymEnv: it first tries ``frameskip=`` (the env refuses it in Python's own words, so
    TorchRL drops it), and ``num_envs=2`` runs gymnasium's AsyncVectorEnv, whose workers are fresh
    interpreters: the bare id would be unknown there, the module id imports uav_tl.env."""
    out = run_python(
        """
        from torchrl.envs import GymEnv
        env = GymEnv("uav_tl.env:uav_tl/RadioMap-v0", num_envs=2)
        td = env.rollout(3)
        print(tuple(td["next", "observation"].shape), "is_success" in td["next"].keys())
        env.close()
        """
    )
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip().splitlines()[-1].split() == ["(2,", "3,", "33)", "True"]  # TorchRL logs to stdout
