"""The world the UAV flies in: a radio map, launch and target areas, moving users."""

from uav_tl.env.dynamics import OBS_MODES, REWARDS, RewardParams
from uav_tl.env.users import Area, UserModel
from uav_tl.env.world import STAT_KEYS, UAVWorld, WorldConfig

__all__ = ["OBS_MODES", "REWARDS", "STAT_KEYS", "Area", "RewardParams", "UAVWorld", "UserModel", "WorldConfig"]

from uav_tl.env import gym_env as _gym_env  # noqa: E402,F401  (registers uav_tl/RadioMap-v0)
