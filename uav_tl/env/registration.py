"""The world's gymnasium ids, registered by ``import uav_tl.env``: ``uav_tl/RadioMap-v0`` (the
world's own defaults, ``WorldConfig()``: the policy observes the true map) and
``uav_tl/RadioMapTwin-v0`` (the twin task, the training runs' default: the same env with
``prior="analytic", measurements=4``, the policy shown the operator's prior and what it measured;
give it a ``city``, whose prior it makes). Any world setting is a keyword of ``make`` for either.

gymnasium's own conventions, nothing installed beside the package: ``import uav_tl.env`` (or
``gymnasium.register_envs(uav_tl.env)``) registers the id in this interpreter, and the
``"module:id"`` form, ``gymnasium.make("uav_tl.env:uav_tl/RadioMap-v0")``, imports ``uav_tl.env``
first, so it works in fresh interpreters too (the spawned workers of SB3's ``SubprocVecEnv`` and of
gymnasium's ``AsyncVectorEnv``). The entry point is a string, so registering loads neither the env's
module nor torch.
"""

from __future__ import annotations

import gymnasium as gym

from uav_tl.env.config import WorldConfig, twin_world

GYM_ENV_ID = "uav_tl/RadioMap-v0"
GYM_TWIN_ENV_ID = "uav_tl/RadioMapTwin-v0"
GYM_TWIN_KWARGS = {"prior": twin_world().prior, "measurements": twin_world().measurements}
GYM_ENTRY_POINT = "uav_tl.env.gym_env:RadioMapGymEnv"
# gymnasium.make wraps the env in a TimeLimit at the world's own episode length (the env cuts
# there itself too, so both agree; `max_steps=N` to the env wants `max_episode_steps=N` to make)
GYM_MAX_EPISODE_STEPS = WorldConfig().max_steps


def register_gym_env() -> None:
    """Registers ``uav_tl/RadioMap-v0`` and ``uav_tl/RadioMapTwin-v0`` unless they are registered
    already (idempotent)."""
    for env_id, kwargs in ((GYM_ENV_ID, {}), (GYM_TWIN_ENV_ID, GYM_TWIN_KWARGS)):
        if env_id not in gym.registry:
            gym.register(
                id=env_id, entry_point=GYM_ENTRY_POINT, max_episode_steps=GYM_MAX_EPISODE_STEPS, kwargs=dict(kwargs)
            )
