"""The same world for one UAV as a gymnasium env: ``gymnasium.make("uav_tl/RadioMap-v0")``.

It calls the very functions the batched TorchRL world calls (:mod:`uav_tl.env.dynamics`),
with numpy arrays, so users of other RL libraries fly an identical world.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np

from uav_tl.env import dynamics as dyn
from uav_tl.env.users import Area, MovingUsers
from uav_tl.env.world import WorldConfig, draw_launches, validate_world
from uav_tl.radio.procedural import procedural_radio_map
from uav_tl.radio.radio_map import RadioMap

ENV_ID = "uav_tl/RadioMap-v0"
DEFAULT_LAUNCH = Area(150.0, 150.0, 200.0, 200.0)
DEFAULT_TARGET = Area(700.0, 380.0, 400.0, 400.0)


class RadioMapGymEnv(gym.Env):
    metadata = {"render_modes": []}

    def __init__(
        self,
        radio_map: RadioMap | None = None,
        cfg: WorldConfig | None = None,
        launch_area: Area = DEFAULT_LAUNCH,
        target_area: Area = DEFAULT_TARGET,
    ):
        self.radio_map = radio_map if radio_map is not None else procedural_radio_map()
        self.cfg = cfg if cfg is not None else WorldConfig()
        self.geo = validate_world(self.radio_map, self.cfg, launch_area, target_area)
        self.launch_area, self.target_area = launch_area, target_area
        self._psi = self.radio_map.psi.reshape(-1)
        self._outage = self.radio_map.outage().reshape(-1)
        self._moves = np.asarray(dyn.MOVES, dtype=np.float64)
        stride = self.cfg.patch_stride_cells or int(round(self.geo.step / self.geo.cell))
        self._psi_padded, self._patch_offsets, self._pad = dyn.pad_psi(
            self.geo, self.radio_map.psi, self.cfg.patch_size, stride
        )
        d = dyn.obs_dim(self.cfg.obs_mode, self.cfg.patch_size)
        # every feature is bounded: positions and offsets normalised by the map, tanh, psi
        self.observation_space = gym.spaces.Box(-3.0, 3.0, (d,), np.float32)
        self.action_space = gym.spaces.Discrete(4)
        self.users: MovingUsers | None = None

    def _obs(self) -> np.ndarray:
        return dyn.observe(
            np, self.geo, self.cfg.obs_mode, self.pos, self.target, self._psi_padded, self._patch_offsets, self._pad
        )

    def _info(self) -> dict:
        return {
            "episode_steps": self.steps,
            "outage_count": self.outages,
            "psi_sum": self.psi_sum,
            "cost": self.cost,
            "success": self.success,
        }

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        if self.users is None or seed is not None:
            self.users = MovingUsers(self.target_area, self.cfg.users, 1, self.np_random)
        options = options or {}
        if "launch" in options:
            self.pos = np.asarray(options["launch"], dtype=np.float64)
        else:
            self.pos = draw_launches(self.np_random, 1, self.launch_area, self.geo, self.cfg.explore_starts)[0]
        if "target" in options:
            self.target = np.asarray(options["target"], dtype=np.float64)
        else:
            self.target = self.users.next_targets(np.array([0]))[0]
        self.steps, self.outages, self.psi_sum, self.cost, self.success = 0, 0, 0.0, 0.0, False
        return self._obs(), self._info()

    def step(self, action):
        pos, reward, reached, left, psi, in_outage, cost = dyn.transition(
            np, self.geo, self.cfg.reward, self.pos, self.target, int(action), self._moves, self._psi, self._outage
        )
        self.pos = pos
        self.steps += 1
        self.outages += int(in_outage)
        self.psi_sum += float(psi)
        self.cost += float(cost)
        self.success = bool(reached)
        terminated = bool(reached or left)
        truncated = (not terminated) and self.steps >= self.cfg.max_steps
        return self._obs(), float(reward), terminated, truncated, self._info()


def register_envs() -> None:
    if ENV_ID not in gym.registry:
        gym.register(id=ENV_ID, entry_point="uav_tl.env.gym_env:RadioMapGymEnv")


register_envs()
