"""`UAVWorld`: the radio-map world as a natively batched TorchRL environment.

``batch_size=[N]`` UAVs fly at once; every step is a handful of tensor operations over all
of them (see :mod:`uav_tl.env.dynamics`), with no Python loop over UAVs.

* Moves: 4 actions (N/S/E/W) of length speed x step time at a fixed altitude.
* An episode starts at a cell centre in the launch area, aims at a target set by the moving
  users of the target area (:mod:`uav_tl.env.users`), terminates on reaching the target
  (within one step) or on leaving the map, and is truncated after ``max_steps`` moves.
* Per-episode record, reported in every step's output: ``episode_steps`` (S), ``outage_count``
  (Gamma: visited cells whose mean SINR is at or below the outage threshold), ``psi_sum``,
  ``cost`` (sum of 1 + w_r psi, the planner's cost) and ``success``.
* A reset tensordict may carry ``init_position`` and ``init_target`` ([N, 2], metres) to fly
  given launch/target pairs (evaluation does this).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

from uav_tl.cities.catalog import CityConfig, city_config_of
from uav_tl.env import dynamics as dyn
from uav_tl.env.config import WorldConfig, paper_world  # noqa: F401  (paper_world: re-exported)
from uav_tl.env.users import Area, MovingUsers, MultiCityUsers
from uav_tl.radio import CityMap, RadioConfig, city_map_for
from uav_tl.radio.radio_map import RadioMap
from uav_tl.ranges import check_ranges

STAT_KEYS = ("episode_steps", "outage_count", "psi_sum", "cost", "success")


def geometry_of(radio_map: RadioMap, cfg: WorldConfig) -> dyn.Geometry:
    ny, nx = radio_map.shape
    geo = dyn.Geometry(
        x0=radio_map.origin[0],
        y0=radio_map.origin[1],
        cell=radio_map.cell_size,
        nx=nx,
        ny=ny,
        step=cfg.step_length,
        altitude=radio_map.altitude,
    )
    dyn.check_step_fits_grid(geo)
    return geo


def validate_world(
    radio_map: RadioMap, cfg: WorldConfig, launch: Area, target: Area, prior_map: RadioMap | None = None
) -> dyn.Geometry:
    """Checks shared by every backend; returns the map's geometry. ``prior_map``: the map the policy
    observes when ``env.prior`` is not ``truth`` (:mod:`uav_tl.radio.twin`), on the true map's grid."""
    check_ranges(cfg, "env.")
    if cfg.obs_mode == "crop" and cfg.crop_cells % 2 == 0:
        raise ValueError(f"env.crop_cells must be odd (the crop is centred on the UAV), got {cfg.crop_cells}")
    if cfg.prior != "truth" and prior_map is None:
        raise ValueError(
            f"env.prior={cfg.prior}: the world needs that prior map beside the true one (from_city and the "
            "training runs make it; a world of your own maps takes prior_map=...)"
        )
    if prior_map is not None and (prior_map.shape != radio_map.shape or prior_map.origin != radio_map.origin):
        raise ValueError(
            f"the prior map ({prior_map.shape} cells from {prior_map.origin}) does not lie on the true map's grid "
            f"({radio_map.shape} cells from {radio_map.origin})"
        )
    launch.check_within("launch area", radio_map.extent)
    target.check_within("target area", radio_map.extent)
    return geometry_of(radio_map, cfg)


def draw_launches(
    rng: np.random.Generator, n: int, launch_area: Area, geo: dyn.Geometry, explore_starts: float = 0.0
) -> np.ndarray:
    """``n`` launch positions (cell centres): in the launch area, or with probability
    ``explore_starts`` each, anywhere on the map."""
    origin = (geo.x0, geo.y0)
    launch = launch_area.sample_cell_centres(rng, n, origin, geo.cell)
    if explore_starts > 0:
        anywhere = rng.random(n) < explore_starts
        cells = rng.integers(0, (geo.nx, geo.ny), size=(int(anywhere.sum()), 2))
        launch[anywhere] = np.asarray(origin) + (cells + 0.5) * geo.cell
    return launch


def city_world(city: str | CityConfig | None, radio: RadioConfig | None = None, prior: str = "truth") -> CityMap:
    """A city's radio map and launch and target areas (:func:`city_config_of`; ``radio``: the default
    ``auto`` channel unless given) and the map its policy observes (``prior``, an ``env.prior``), as
    :meth:`UAVWorld.from_city` and the gymnasium env's ``city=`` fly it."""
    return city_map_for(city_config_of(city), radio, prior)


def move_spec(shape=(), device=None) -> Categorical:
    """The world's action spec: the index of one of its moves (:data:`~uav_tl.env.dynamics.MOVES`).
    Agents built without a world (a library model's zero-shot evaluation, a figure) take it from here."""
    return Categorical(len(dyn.MOVES), shape=shape, dtype=torch.int64, device=device)


class UAVWorld(EnvBase):
    batch_locked = True

    def __init__(
        self,
        radio_map: RadioMap,
        cfg: WorldConfig,
        launch_area: Area,
        target_area: Area,
        num_envs: int = 1,
        seed: int = 0,
        device: str | torch.device = "cpu",
        prior_map: RadioMap | None = None,
    ):
        super().__init__(device=device, batch_size=torch.Size([num_envs]))
        self.geo = validate_world(radio_map, cfg, launch_area, target_area, prior_map)
        self.radio_map, self.cfg = radio_map, cfg
        self.prior_map = prior_map  # what the policy observes; None: the truth (an oracle)
        observed = radio_map if prior_map is None else prior_map
        self.launch_area, self.target_area = launch_area, target_area
        self.n = num_envs
        dev = self.device
        self._psi = torch.as_tensor(radio_map.psi.reshape(-1), device=dev)
        self._outage = torch.as_tensor(radio_map.outage().reshape(-1), device=dev)
        self._moves = torch.tensor(dyn.MOVES, dtype=torch.float32, device=dev)
        stride = cfg.patch_stride_cells or int(round(self.geo.step / self.geo.cell))
        padded, offsets, self._pad = dyn.pad_psi(self.geo, observed.psi, cfg.patch_size, stride)
        self._psi_padded = torch.as_tensor(padded, device=dev)
        self._patch_offsets = torch.as_tensor(offsets, device=dev)
        self._crop = self._coarse = None
        self._scratch: dict = {}  # the crop's gather buffers (dyn.crop_features)
        if cfg.obs_mode == "crop":
            as_torch = lambda c: dataclasses.replace(  # noqa: E731
                c, windows=torch.as_tensor(c.windows, device=dev), offsets=torch.as_tensor(c.offsets, device=dev)
            )
            views = [
                as_torch(dyn.crop_table(self.geo, observed.psi, cfg.crop_cells, spacing, mean_m))
                for spacing, mean_m in dyn.view_spacings(cfg)
            ]
            self._crop, self._coarse = views[0], (views[1] if len(views) > 1 else None)
        self._make_specs()
        self._set_seed(seed)

    # specs ------------------------------------------------------------------------------
    @classmethod
    def from_city(
        cls,
        city,
        cfg: WorldConfig | None = None,
        num_envs: int = 1,
        seed: int = 0,
        device: str | torch.device = "cpu",
        radio: RadioConfig | None = None,
    ) -> "UAVWorld":
        """The world of a city: a built-in city's name (``"york"``) or a :class:`CityConfig`, its
        radio map (``radio``: the default ``auto`` channel unless given), the prior its policy observes
        (``cfg.prior``) and its launch and target areas, e.g. ``UAVWorld.from_city("york", num_envs=64)``
        (:func:`city_world`)."""
        cfg = cfg if cfg is not None else WorldConfig()
        cm = city_world(city, radio, cfg.prior)
        return cls(
            cm.radio_map,
            cfg,
            cm.launch_area,
            cm.target_area,
            num_envs=num_envs,
            seed=seed,
            device=device,
            prior_map=cm.prior,
        )

    @classmethod
    def from_cities(
        cls,
        cities,
        cfg: WorldConfig | None = None,
        num_envs: int = 1,
        seed: int = 0,
        device: str | torch.device = "cpu",
        radio: RadioConfig | None = None,
    ) -> "MultiCityWorld":
        """One batched world over several cities (names or :class:`CityConfig`, as :meth:`from_city`
        takes): each UAV flies one of them, drawn uniformly per episode, e.g.
        ``UAVWorld.from_cities(["york", "ottawa"], WorldConfig(obs_mode="crop"), num_envs=1024)``
        (:class:`MultiCityWorld`)."""
        cfg = cfg if cfg is not None else WorldConfig(obs_mode="crop")
        maps = [city_world(c, radio, cfg.prior) for c in cities]
        return MultiCityWorld(
            [(cm.radio_map, cm.launch_area, cm.target_area, cm.prior) for cm in maps],
            cfg,
            num_envs=num_envs,
            seed=seed,
            device=device,
        )

    def _make_specs(self) -> None:
        n, d = self.n, dyn.obs_dim_of(self.cfg)
        dev = self.device
        col = (n, 1)
        self.observation_spec = Composite(
            observation=Unbounded((n, d), dtype=torch.float32, device=dev),
            position=Unbounded((n, 2), dtype=torch.float32, device=dev),
            target=Unbounded((n, 2), dtype=torch.float32, device=dev),
            episode_steps=Bounded(0, self.cfg.max_steps, col, dtype=torch.int64, device=dev),
            outage_count=Bounded(0, self.cfg.max_steps, col, dtype=torch.int64, device=dev),
            psi_sum=Unbounded(col, dtype=torch.float32, device=dev),
            cost=Unbounded(col, dtype=torch.float32, device=dev),
            success=Categorical(2, col, dtype=torch.bool, device=dev),
            shape=(n,),
            device=dev,
        )
        self.action_spec = move_spec((n,), dev)
        self.reward_spec = Unbounded(col, dtype=torch.float32, device=dev)
        self.full_done_spec = Composite(
            done=Categorical(2, col, dtype=torch.bool, device=dev),
            terminated=Categorical(2, col, dtype=torch.bool, device=dev),
            truncated=Categorical(2, col, dtype=torch.bool, device=dev),
            shape=(n,),
            device=dev,
        )

    def _set_seed(self, seed: int | None):
        seed = 0 if seed is None else int(seed)
        self.rng = np.random.default_rng(seed)
        self.users = MovingUsers(self.target_area, self.cfg.users, self.n, self.rng)
        z = lambda dtype: torch.zeros(self.n, dtype=dtype, device=self.device)  # noqa: E731
        self._pos = torch.zeros(self.n, 2, device=self.device)
        self._target = torch.zeros(self.n, 2, device=self.device)
        self._steps, self._outages = z(torch.int64), z(torch.int64)
        self._psi_sum, self._cost, self._success = z(torch.float32), z(torch.float32), z(torch.bool)
        self._meas = torch.zeros(self.n, self.cfg.measurements, device=self.device)
        return seed

    _STATE = ("_pos", "_target", "_steps", "_outages", "_psi_sum", "_cost", "_success", "_meas")

    def world_state(self) -> dict:
        """Everything that decides the world's future: each UAV's state, the hotspots' centres and
        the random generator (tensors, numbers and strings only: it goes into checkpoints)."""
        return {
            "tensors": {k.lstrip("_"): getattr(self, k).clone() for k in self._STATE},
            "users": torch.from_numpy(self.users.centres.copy()),
            "rng": self.rng.bit_generator.state,
        }

    def load_world_state(self, state: dict) -> None:
        for k in self._STATE:
            if k == "_meas" and "meas" not in state["tensors"] and not self._meas.numel():
                continue  # a checkpoint of a world without measurements, written before they existed
            getattr(self, k).copy_(state["tensors"][k.lstrip("_")])
        self.users.centres[:] = state["users"].numpy()
        self.rng.bit_generator.state = state["rng"]

    # dynamics ---------------------------------------------------------------------------
    # The state tensors above are private: every tensor handed out is a copy (or freshly computed and
    # not kept), because callers such as TorchRL's collector write into returned tensors in place
    # (``zero_()``, ``update(..., inplace=True)``) and ``_reset`` writes into the state in place.
    def _observe(self, pos: torch.Tensor, target: torch.Tensor, measured: torch.Tensor | None = None) -> torch.Tensor:
        """The observation of UAVs at ``pos`` flying to ``target`` with the measurement record
        ``measured`` (default: every UAV's own, ``self._meas``)."""
        measured = self._meas if measured is None else measured
        return dyn.observe(
            torch,
            self.geo,
            self.cfg.obs_mode,
            pos,
            target,
            self._psi_padded,
            self._patch_offsets,
            self._pad,
            self._crop,
            self._coarse,
            self._scratch_for(pos),
            measured if self.cfg.measurements else None,
            self.cfg.position_features,
        )

    def _measure_launch(self, slots, pos: torch.Tensor, geo: dyn.Geometry) -> None:
        """A UAV's measurement record at launch: the truth's psi of its launch cell, in every slot."""
        if self.cfg.measurements:
            self._meas[slots] = (
                self._psi[dyn.cell_index(torch, geo, pos)].unsqueeze(-1).expand(-1, self.cfg.measurements)
            )

    def _scratch_for(self, pos: torch.Tensor) -> dict | None:
        """The crop's gather buffers, kept for a whole batch's observation (a partial reset's few
        rows gather into fresh tensors, so as not to resize them)."""
        return self._scratch if pos.shape[0] == self.n else None

    def _reset_observation(self, slots, idx: np.ndarray, obs_of_rows) -> torch.Tensor:
        """The observation a reset returns: every row's after a full reset; after a partial one
        (``slots``), the reset rows' (``obs_of_rows()``) and the other rows left unset, because
        TorchRL's ``reset`` keeps the caller's rows that were not reset (or pads them with 0 when the
        caller has none) and never reads them. So a partial reset gathers only its own rows, and
        neither it nor a step copies or fills a whole observation (at N = 8192 with a 31 x 31 crop,
        63 MB a step)."""
        if len(idx) == self.n:
            return self._observe(self._pos, self._target, self._meas)
        obs = torch.empty(self.n, self.observation_spec["observation"].shape[-1], device=self.device)
        if len(idx):
            obs[slots] = obs_of_rows()
        return obs

    def _state(self, observation: torch.Tensor) -> dict:
        """The current state keyed as in the specs: copies, and ``observation`` (computed afresh and
        not kept) as it is."""
        return {
            "observation": observation,
            "position": self._pos.clone(),
            "target": self._target.clone(),
            "episode_steps": self._steps.unsqueeze(-1).clone(),
            "outage_count": self._outages.unsqueeze(-1).clone(),
            "psi_sum": self._psi_sum.unsqueeze(-1).clone(),
            "cost": self._cost.unsqueeze(-1).clone(),
            "success": self._success.unsqueeze(-1).clone(),
        }

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        mask = None if tensordict is None else tensordict.get("_reset", None)
        given_pos = None if tensordict is None else tensordict.get("init_position", None)
        given_tgt = None if tensordict is None else tensordict.get("init_target", None)
        if mask is None:
            slots, idx = slice(None), np.arange(self.n)
        else:
            slots = mask.reshape(self.n).nonzero().squeeze(-1)
            idx = slots.cpu().numpy()
        if len(idx):
            if given_pos is not None:
                pos = given_pos.to(self._pos)[slots]
            else:
                launch = draw_launches(self.rng, len(idx), self.launch_area, self.geo, self.cfg.explore_starts)
                pos = torch.as_tensor(launch, dtype=torch.float32, device=self.device)
            if given_tgt is not None:
                tgt = given_tgt.to(self._target)[slots]
            else:
                tgt = torch.as_tensor(self.users.next_targets(idx), dtype=torch.float32, device=self.device)
            self._pos[slots] = pos
            self._target[slots] = tgt
            for buf in (self._steps, self._outages, self._psi_sum, self._cost, self._success):
                buf[slots] = 0
            self._measure_launch(slots, pos, self.geo)
        out = self._state(self._reset_observation(slots, idx, lambda: self._observe(pos, tgt, self._meas[slots])))
        false = torch.zeros(self.n, 1, dtype=torch.bool, device=self.device)
        out.update(done=false, terminated=false.clone(), truncated=false.clone())
        return TensorDict(out, batch_size=self.batch_size, device=self.device)

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        action = tensordict.get("action").reshape(self.n)
        pos, reward, reached, left, psi, in_outage, cost = dyn.transition(
            torch, self.geo, self.cfg.reward, self._pos, self._target, action, self._moves, self._psi, self._outage
        )
        self._pos = pos
        self._steps += 1
        self._outages += in_outage
        self._psi_sum += psi
        self._cost += cost
        self._success = reached
        if self.cfg.measurements:
            self._meas = dyn.measure(torch, self._meas, psi)
        terminated = reached | left
        truncated = (self._steps >= self.cfg.max_steps) & ~terminated
        out = self._state(self._observe(pos, self._target, self._meas))
        out.update(
            reward=reward.unsqueeze(-1).to(torch.float32),
            done=(terminated | truncated).unsqueeze(-1),
            terminated=terminated.unsqueeze(-1),
            truncated=truncated.unsqueeze(-1),
        )
        return TensorDict(out, batch_size=self.batch_size, device=self.device)


class MultiCityWorld(UAVWorld):
    """``UAVWorld`` over K cities at once: each of its N UAVs flies one city's map, launch and target
    areas and moving users, the city drawn uniformly (from the world's seeded generator) at every
    episode's start; ``city_index`` ([N, 1], in every output) says which.

    The maps are stacked into one flat array of the largest map's shape (each map's first cell at
    ``city * rows * row``): every UAV's geometry (origin, cell size, size) is a tensor gathered by its
    city, so a step is the same tensor code as one city's, with no loop over UAVs or cities. Only
    ``env.obs_mode=crop`` observes the same way on maps of different sizes, so it is the one mode a
    world of several cities takes. A reset tensordict may carry ``city_index`` (with
    ``init_position``/``init_target``, to evaluate per city). ``cities``: ``(radio_map, launch_area,
    target_area)`` per city, or ``(radio_map, launch_area, target_area, prior_map)`` where the policy
    observes a prior (``env.prior``)."""

    def __init__(
        self,
        cities: list[tuple],
        cfg: WorldConfig,
        num_envs: int = 1,
        seed: int = 0,
        device: str | torch.device = "cpu",
    ):
        EnvBase.__init__(self, device=device, batch_size=torch.Size([num_envs]))
        if not cities:
            raise ValueError("a world of several cities needs at least one (radio_map, launch_area, target_area)")
        if cfg.obs_mode != "crop":
            raise ValueError(
                f"a world of several cities observes with env.obs_mode=crop only (got {cfg.obs_mode!r}, which "
                "normalises by one map's size)"
            )
        cities = [(*c, None) if len(c) == 3 else tuple(c) for c in cities]
        if cfg.position_features:
            raise ValueError(
                "a world of several cities observes no absolute position (env.position_features must be 0): a "
                "policy for several cities must not depend on where one map's cells lie"
            )
        self.cfg, self.n, self.k = cfg, num_envs, len(cities)
        self.radio_maps = [c[0] for c in cities]
        self.launch_areas = [c[1] for c in cities]
        self.target_areas = [c[2] for c in cities]
        self.prior_maps = [c[3] for c in cities]  # None: the policy observes the truth
        self.geos = [validate_world(m, cfg, a, t, p) for m, a, t, p in cities]
        self.radio_map = self.launch_area = self.target_area = None  # per city: radio_maps, launch_areas, ...
        dev = self.device
        ny = max(g.ny for g in self.geos)
        nx = max(g.nx for g in self.geos)
        psi = np.ones((self.k, ny, nx), np.float32)
        outage = np.zeros((self.k, ny, nx), bool)
        for c, m in enumerate(self.radio_maps):  # construction only
            h, w = m.shape
            psi[c, :h, :w] = m.psi
            outage[c, :h, :w] = m.outage()
        self._psi = torch.as_tensor(psi.reshape(-1), device=dev)
        self._outage = torch.as_tensor(outage.reshape(-1), device=dev)
        self._moves = torch.tensor(dyn.MOVES, dtype=torch.float32, device=dev)
        self._row, self._map_cells = nx, ny * nx
        self._scratch: dict = {}  # the crop's gather buffers (dyn.crop_features)
        # the crop's tables and (env.crop_coarse_m > 0) the coarse view's: (tables, [K, k] offsets, cells per map)
        psis = [(m if p is None else p).psi for m, p in zip(self.radio_maps, self.prior_maps)]  # observed
        self._views = []
        for spacing, mean_m in dyn.view_spacings(cfg):
            crop = dyn.crop_tables(self.geos, psis, cfg.crop_cells, spacing, mean_m)
            self._views.append(
                (
                    dataclasses.replace(crop, windows=torch.as_tensor(crop.windows, device=dev)),
                    torch.as_tensor(crop.offsets, device=dev),
                    (crop.ny + 2 * crop.pad) * crop.row,
                )
            )
        f32 = lambda v: torch.tensor(v, dtype=torch.float32, device=dev)  # noqa: E731
        i64 = lambda v: torch.tensor(v, dtype=torch.int64, device=dev)  # noqa: E731
        self._x0, self._y0 = f32([g.x0 for g in self.geos]), f32([g.y0 for g in self.geos])
        self._cell, self._alt = f32([g.cell for g in self.geos]), f32([g.altitude for g in self.geos])
        self._nx, self._ny = i64([g.nx for g in self.geos]), i64([g.ny for g in self.geos])
        # numpy copies for drawing launches
        self._np_origin = np.array([[g.x0, g.y0] for g in self.geos])
        self._np_cell = np.array([g.cell for g in self.geos])
        self._np_size = np.array([[g.nx, g.ny] for g in self.geos])
        cell_lo, cell_hi = [], []
        for g, a in zip(self.geos, self.launch_areas):  # Area.sample_cell_centres's cell range, per city
            o = np.array([g.x0, g.y0])
            cell_lo.append(np.ceil((a.lo - o) / g.cell - 0.5))
            cell_hi.append(np.floor((a.hi - o) / g.cell - 0.5))
        self._launch_lo, self._launch_hi = np.stack(cell_lo).astype(np.int64), np.stack(cell_hi).astype(np.int64)
        self._make_specs()
        self._set_seed(seed)

    def _make_specs(self) -> None:
        super()._make_specs()
        self.observation_spec["city_index"] = Categorical(self.k, (self.n, 1), dtype=torch.int64, device=self.device)

    def _set_seed(self, seed: int | None):
        seed = 0 if seed is None else int(seed)
        self.rng = np.random.default_rng(seed)
        self.users = MultiCityUsers(self.target_areas, self.cfg.users, self.n, self.rng)
        z = lambda dtype: torch.zeros(self.n, dtype=dtype, device=self.device)  # noqa: E731
        self._pos = torch.zeros(self.n, 2, device=self.device)
        self._target = torch.zeros(self.n, 2, device=self.device)
        self._steps, self._outages = z(torch.int64), z(torch.int64)
        self._psi_sum, self._cost, self._success = z(torch.float32), z(torch.float32), z(torch.bool)
        self._city = z(torch.int64)
        self._meas = torch.zeros(self.n, self.cfg.measurements, device=self.device)
        self._set_geometry()
        return seed

    _STATE = UAVWorld._STATE + ("_city",)

    # world_state: UAVWorld's, with the per-UAV city among the tensors and the users' hotspots [K, N, 2]

    def load_world_state(self, state: dict) -> None:
        super().load_world_state(state)
        self._set_geometry()

    def _geometry(self, city: torch.Tensor) -> dyn.Geometry:
        """The per-UAV geometry of UAVs flying ``city`` ([n] city indices)."""
        return dyn.Geometry(
            x0=self._x0[city],
            y0=self._y0[city],
            cell=self._cell[city],
            nx=self._nx[city],
            ny=self._ny[city],
            step=self.cfg.step_length,
            altitude=self._alt[city],
            row=self._row,
            base=city * self._map_cells,
        )

    def _set_geometry(self) -> None:
        """What ``_step`` (inherited) reads: the geometry of every UAV's current city."""
        self.geo = self._geometry(self._city)
        self._crop, self._coarse = self._views_of(self._city)

    def _views_of(self, city: torch.Tensor) -> tuple[dyn.Crop, dyn.Crop | None]:
        """The crop and the coarse view (or None) of UAVs flying ``city``."""
        views = [dataclasses.replace(c, offsets=off[city], base=city * block) for c, off, block in self._views]
        return views[0], (views[1] if len(views) > 1 else None)

    def _observe(
        self,
        pos: torch.Tensor,
        target: torch.Tensor,
        measured: torch.Tensor | None = None,
        city: torch.Tensor | None = None,
    ) -> torch.Tensor:
        measured = self._meas if measured is None else measured
        if city is None:
            geo, (crop, coarse) = self.geo, (self._crop, self._coarse)
        else:
            geo, (crop, coarse) = self._geometry(city), self._views_of(city)
        return dyn.observe(
            torch,
            geo,
            self.cfg.obs_mode,
            pos,
            target,
            crop=crop,
            coarse=coarse,
            scratch=self._scratch_for(pos),
            measured=measured if self.cfg.measurements else None,
        )

    def _state(self, observation: torch.Tensor) -> dict:
        out = super()._state(observation)
        out["city_index"] = self._city.unsqueeze(-1).clone()
        return out

    def _draw_launches(self, cities: np.ndarray) -> np.ndarray:
        """Launch cell centres in each slot's city's launch area, or anywhere on its map with
        probability ``explore_starts`` (as :func:`draw_launches`, vectorised over cities)."""
        idx = self.rng.integers(self._launch_lo[cities], self._launch_hi[cities] + 1)
        if self.cfg.explore_starts > 0:
            anywhere = self.rng.random(len(cities)) < self.cfg.explore_starts
            idx[anywhere] = self.rng.integers(0, self._np_size[cities[anywhere]])
        return self._np_origin[cities] + (idx + 0.5) * self._np_cell[cities][:, None]

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        get = (lambda key: None) if tensordict is None else (lambda key: tensordict.get(key, None))
        mask, given_pos, given_tgt, given_city = (
            get("_reset"),
            get("init_position"),
            get("init_target"),
            get("city_index"),
        )
        if mask is None:
            slots, idx = slice(None), np.arange(self.n)
        else:
            slots = mask.reshape(self.n).nonzero().squeeze(-1)
            idx = slots.cpu().numpy()
        if len(idx):
            if given_city is not None:
                city = given_city.reshape(self.n).to(self._city)[slots]
                cities = city.cpu().numpy()
            else:
                cities = self.rng.integers(0, self.k, size=len(idx))
                city = torch.as_tensor(cities, dtype=torch.int64, device=self.device)
            if given_pos is not None:
                pos = given_pos.to(self._pos)[slots]
            else:
                pos = torch.as_tensor(self._draw_launches(cities), dtype=torch.float32, device=self.device)
            if given_tgt is not None:
                tgt = given_tgt.to(self._target)[slots]
            else:
                tgt = torch.as_tensor(self.users.next_targets(idx, cities), dtype=torch.float32, device=self.device)
            self._pos[slots] = pos
            self._target[slots] = tgt
            self._city[slots] = city
            for buf in (self._steps, self._outages, self._psi_sum, self._cost, self._success):
                buf[slots] = 0
            self._set_geometry()
            self._measure_launch(slots, pos, self._geometry(city))
        out = self._state(self._reset_observation(slots, idx, lambda: self._observe(pos, tgt, self._meas[slots], city)))
        false = torch.zeros(self.n, 1, dtype=torch.bool, device=self.device)
        out.update(done=false, terminated=false.clone(), truncated=false.clone())
        return TensorDict(out, batch_size=self.batch_size, device=self.device)
