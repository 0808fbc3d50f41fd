"""The same world for one UAV as a gymnasium env: ``gymnasium.make("uav_tl/RadioMap-v0")``.

It calls the very functions the batched TorchRL world calls (:mod:`uav_tl.env.dynamics`),
with numpy arrays, so users of other RL libraries fly an identical world::

    env = gymnasium.make("uav_tl/RadioMap-v0", city="york", obs_mode="patch", reward="shaped",
                         seed=0, render_mode="rgb_array")

* ``city``: a built-in city's name (``uav_tl.cities.catalog.builtin_names()``, e.g. ``"york"``)
  or a :class:`~uav_tl.cities.CityConfig`, flown with its radio map and its launch and target
  areas, exactly as ``UAVWorld.from_city`` and ``python -m uav_tl.train city=...`` fly it;
  ``radio``: the :class:`~uav_tl.radio.RadioConfig` of its map (default: the ``auto`` channel, a
  shipped or cached ray-traced map, else ray tracing, else the analytic channel;
  ``RadioConfig(channel="analytic")`` never ray traces). Without ``city`` (and without
  ``radio_map``) the env flies the default city ``"synthetic_a"``, the command line's default:
  a 960 m x 630 m log-distance map with correlated shadowing, no buildings, made in code.
* Or a map of one's own: ``radio_map`` (a :class:`~uav_tl.radio.RadioMap`) and optionally
  ``launch_area`` / ``target_area`` (default: the paper's areas placed on the map,
  ``uav_tl.cities.city.default_areas``); they also override a city's areas.
* ``cfg``: a :class:`~uav_tl.env.WorldConfig` (default ``WorldConfig()``); any of its fields as a
  keyword overrides it: ``obs_mode`` (``paper``, ``relative``, ``patch``, ``crop``), ``max_steps``,
  ``explore_starts``, ``speed``, ... ``reward`` is a scheme name (``"shaped"`` or ``"paper"``:
  ``RewardParams.kind``, the other reward parameters kept), a dict of ``RewardParams`` fields to
  change (``{"w_r": 0.8, "edge": "exit"}``) or a :class:`~uav_tl.env.RewardParams`; ``users`` a
  dict of ``UserModel`` fields or a :class:`~uav_tl.env.UserModel`. ``cfg=paper_world()`` is the
  paper's task as written.
* ``seed``: seeds the first ``reset()`` that is given no seed of its own.
* ``render_mode="rgb_array"``: ``render()`` returns the frame, ``H x W x 3`` uint8
  (:mod:`uav_tl.env.render`, ``render_scale`` pixels per map cell, by default enough for 384
  pixels along the longer side).

Episodes: ``gymnasium.make`` wraps the env in a ``TimeLimit`` at ``max_episode_steps`` =
``WorldConfig().max_steps`` (100), where the env truncates itself too. A run with other
``max_steps`` passes the same number as ``max_episode_steps`` to ``gymnasium.make`` (the shorter
of the two cuts). ``info`` carries the episode's record (``episode_steps``, ``outage_count``,
``psi_sum``, ``cost``), ``success`` and its copy ``is_success`` (read by SB3's ``Monitor`` and
``EvalCallback``) on every step.
"""

from __future__ import annotations

import dataclasses

import gymnasium as gym
import numpy as np

from uav_tl.cities.catalog import CityConfig, city_config_of
from uav_tl.cities.city import default_areas
from uav_tl.cities.geometry import Window
from uav_tl.env import dynamics as dyn
from uav_tl.env import render as draw
from uav_tl.env.config import RewardParams, UserModel, WorldConfig
from uav_tl.env.registration import GYM_ENV_ID, register_gym_env
from uav_tl.env.users import Area, MovingUsers
from uav_tl.env.world import city_world, draw_launches, validate_world
from uav_tl.radio import RadioConfig
from uav_tl.radio.radio_map import RadioMap

ENV_ID = GYM_ENV_ID
RENDER_FPS = 10  # a 100-step episode plays in 10 s (one step is step_time = 1 s of flight)
WORLD_FIELDS = tuple(f.name for f in dataclasses.fields(WorldConfig))


def _with(base, value, cls, name: str):
    """``value`` for a nested config: an instance of ``cls``, or a dict of fields to change in ``base``."""
    if isinstance(value, cls):
        return value
    if isinstance(value, dict):
        known = [f.name for f in dataclasses.fields(cls)]
        if unknown := sorted(set(value) - set(known)):
            raise TypeError(f"{name}: unknown field(s) {', '.join(unknown)}; {cls.__name__} has {', '.join(known)}")
        return dataclasses.replace(base, **value)
    raise TypeError(f"{name} must be a {cls.__name__} or a dict of its fields, got {type(value).__name__}")


def world_config(cfg: WorldConfig | None = None, **overrides) -> WorldConfig:
    """``cfg`` (default ``WorldConfig()``) with fields replaced by keywords; ``reward`` may be a scheme
    name, a dict of ``RewardParams`` fields or a ``RewardParams``, ``users`` a dict or a ``UserModel``.
    Values are checked against their declared ranges when the env is built."""
    cfg = cfg if cfg is not None else WorldConfig()
    if unknown := sorted(set(overrides) - set(WORLD_FIELDS)):
        # Python's own wording, which wrappers match on (TorchRL's GymEnv retries without "frameskip")
        more = f" (and {', '.join(map(repr, unknown[1:]))})" if len(unknown) > 1 else ""
        raise TypeError(
            f"RadioMapGymEnv.__init__() got an unexpected keyword argument {unknown[0]!r}{more}; world "
            f"settings (WorldConfig): {', '.join(WORLD_FIELDS)}"
        )
    if (reward := overrides.get("reward")) is not None:
        if isinstance(reward, str):
            reward = dataclasses.replace(cfg.reward, kind=reward)
        overrides["reward"] = _with(cfg.reward, reward, RewardParams, "reward")
    if (users := overrides.get("users")) is not None:
        overrides["users"] = _with(cfg.users, users, UserModel, "users")
    return dataclasses.replace(cfg, **{k: v for k, v in overrides.items() if v is not None})


class RadioMapGymEnv(gym.Env):
    metadata = {"render_modes": ["rgb_array"], "render_fps": RENDER_FPS}

    def __init__(
        self,
        radio_map: RadioMap | None = None,
        cfg: WorldConfig | None = None,
        launch_area: Area | None = None,
        target_area: Area | None = None,
        *,
        city: str | CityConfig | None = None,
        radio: RadioConfig | None = None,
        prior_map: RadioMap | None = None,
        seed: int | None = None,
        render_mode: str | None = None,
        render_scale: int | None = None,
        **world,
    ):
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(
                f"render_mode={render_mode!r} is not supported; render modes: "
                f"{', '.join(self.metadata['render_modes'])} (or None)"
            )
        self.cfg = world_config(cfg, **world)
        if radio_map is not None:
            if city is not None or radio is not None:
                raise ValueError("give either radio_map (and prior_map) or city (and radio), not both")
            x0, x1, y0, y1 = radio_map.extent
            launch, target = default_areas(Window(x0, y0, x1 - x0, y1 - y0, radio_map.cell_size))
            self.city_name = None
        else:
            city_cfg = city_config_of(city)
            if prior_map is not None:
                raise ValueError("prior_map goes with radio_map; a city's prior is env.prior (prior=...)")
            cm = city_world(city_cfg, radio, self.cfg.prior)
            radio_map, launch, target, prior_map = cm.radio_map, cm.launch_area, cm.target_area, cm.prior
            self.city_name = city_cfg.name
        launch_area = launch_area if launch_area is not None else launch
        target_area = target_area if target_area is not None else target
        self.radio_map = radio_map  # the truth: what the UAV pays for and measures
        self.prior_map = prior_map  # what the policy observes (None: the truth)
        observed = radio_map if prior_map is None else prior_map
        self.geo = validate_world(self.radio_map, self.cfg, launch_area, target_area, prior_map)
        self.launch_area, self.target_area = launch_area, target_area
        self._psi = self.radio_map.psi.reshape(-1)
        self._outage = self.radio_map.outage().reshape(-1)
        self._moves = np.asarray(dyn.MOVES, dtype=np.float64)
        stride = self.cfg.patch_stride_cells or int(round(self.geo.step / self.geo.cell))
        self._psi_padded, self._patch_offsets, self._pad = dyn.pad_psi(
            self.geo, observed.psi, self.cfg.patch_size, stride
        )
        self._crop = self._coarse = None
        if self.cfg.obs_mode == "crop":
            views = [
                dyn.crop_table(self.geo, observed.psi, self.cfg.crop_cells, spacing, mean_m)
                for spacing, mean_m in dyn.view_spacings(self.cfg)
            ]
            self._crop, self._coarse = views[0], (views[1] if len(views) > 1 else None)
        d = dyn.obs_dim_of(self.cfg)
        # every feature is bounded: positions and offsets normalised by the map, tanh, psi
        self.observation_space = gym.spaces.Box(-3.0, 3.0, (d,), np.float32)
        self.action_space = gym.spaces.Discrete(len(dyn.MOVES))
        self.users: MovingUsers | None = None
        self._first_seed = None if seed is None else int(seed)
        self.render_mode = render_mode
        self.render_scale = int(render_scale) if render_scale is not None else draw.default_scale(self.geo)
        if self.render_scale < 1:
            raise ValueError(f"render_scale must be a whole number of pixels per cell >= 1, got {render_scale}")
        self._background: np.ndarray | None = None
        self._path: list[np.ndarray] = []
        self.pos: np.ndarray | None = None
        self.target: np.ndarray | None = None
        self.measured = np.zeros(self.cfg.measurements, np.float32)  # the truth's psi at the last cells, newest first

    def _obs(self) -> np.ndarray:
        return dyn.observe(
            np,
            self.geo,
            self.cfg.obs_mode,
            self.pos,
            self.target,
            self._psi_padded,
            self._patch_offsets,
            self._pad,
            self._crop,
            self._coarse,
            measured=self.measured if self.cfg.measurements else None,
            position_features=self.cfg.position_features,
        )

    def _info(self) -> dict:
        return {
            "episode_steps": self.steps,
            "outage_count": self.outages,
            "psi_sum": self.psi_sum,
            "cost": self.cost,
            "success": self.success,
            "is_success": self.success,  # the key SB3's Monitor and EvalCallback read
        }

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        if seed is None and self._first_seed is not None:
            seed = self._first_seed
        self._first_seed = None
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
        self.measured = np.full(self.cfg.measurements, self._psi[dyn.cell_index(np, self.geo, self.pos)], np.float32)
        if self.render_mode is not None:
            self._path = [self.pos.copy()]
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
        if self.cfg.measurements:
            self.measured = dyn.measure(np, self.measured, psi)
        terminated = bool(reached or left)
        truncated = (not terminated) and self.steps >= self.cfg.max_steps
        if self.render_mode is not None:
            self._path.append(np.asarray(pos, dtype=np.float64).copy())
        return self._obs(), float(reward), terminated, truncated, self._info()

    def render(self):
        """The current frame (``render_mode="rgb_array"``): ``H x W x 3`` uint8, the outage map with
        the launch and target areas, the path flown since the last reset, the target and the UAV
        (:mod:`uav_tl.env.render`). Without a render mode it warns and returns None (gymnasium's
        convention)."""
        if self.render_mode is None:
            gym.logger.warn(
                "You are calling render method without specifying any render mode. You can specify the "
                f'render_mode at initialization, e.g. gymnasium.make("{ENV_ID}", render_mode="rgb_array")'
            )
            return None
        if self._background is None:
            self._background = draw.psi_image(self.radio_map.psi, self.render_scale)
        path = np.stack(self._path) if self._path else None
        return draw.draw_frame(
            self._background, self.geo, self.render_scale, self.launch_area, self.target_area, path, self.target
        )


register_gym_env()  # `import uav_tl.env.gym_env` registers too (uav_tl.env already did: idempotent)
