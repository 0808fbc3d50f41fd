"""The world the UAV flies in: a radio map, launch and target areas, moving users.

Names load on first use (:mod:`uav_tl.lazy`): the typed config (:mod:`uav_tl.env.config`) is
read without torch. ``import uav_tl.env`` registers the gymnasium envs ``uav_tl/RadioMap-v0`` and
``uav_tl/RadioMapTwin-v0`` (the twin task) by their entry point, so the env's module loads when an
env is made.
"""

from uav_tl.env.registration import GYM_ENV_ID, GYM_TWIN_ENV_ID, register_gym_env  # noqa: F401  (re-exported)
from uav_tl.lazy import lazy_exports

__getattr__, __dir__, __all__ = lazy_exports(
    __name__,
    {
        "uav_tl.env.config": ["OBS_MODES", "REWARDS", "RewardParams", "UserModel", "WorldConfig", "twin_world"],
        "uav_tl.env.users": ["Area"],
        "uav_tl.env.world": ["MultiCityWorld", "STAT_KEYS", "UAVWorld", "move_spec"],
    },
)

# gymnasium.make("uav_tl.env:uav_tl/RadioMap-v0") imports this package first, in fresh workers too
# (uav_tl.env.registration)
register_gym_env()
