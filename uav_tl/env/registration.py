"""The world's gymnasium id, ``uav_tl/RadioMap-v0``, registered by ``import uav_tl.env``.

gymnasium's own conventions, nothing installed beside the package: ``import uav_tl.env`` (or
``gymnasium.register_envs(uav_tl.env)``) registers the id in this interpreter, and the
``"module:id"`` form, ``gymnasium.make("uav_tl.env:uav_tl/RadioMap-v0")``, imports ``uav_tl.env``
first, so it works in fresh interpreters too (the spawned workers of SB3's ``SubprocVecEnv`` and of
gymnasium's ``AsyncVectorEnv``). The entry point is a string, so registering loads neither the env's
module nor torch.
"""

from __future__ import annotations

import gymnasium as gym

from uav_tl.env.config import WorldConfig

GYM_ENV_ID = "uav_tl/RadioMap-v0"
GYM_ENTRY_POINT = "uav_tl.env.gym_env:RadioMapGymEnv"
# gymnasium.make wraps the env in a TimeLimit at the world's own episode length (the env cuts
# there itself too, so both agree; `max_steps=N` to the env wants `max_episode_steps=N` to make)
GYM_MAX_EPISODE_STEPS = WorldConfig().max_steps


def register_gym_env() -> None:
    """Registers ``uav_tl/RadioMap-v0`` unless it is registered already (idempotent)."""
    if GYM_ENV_ID not in gym.registry:
        gym.register(id=GYM_ENV_ID, entry_point=GYM_ENTRY_POINT, max_episode_steps=GYM_MAX_EPISODE_STEPS)
