"""A model-based per-city learner for the twin task: it learns the city's true radio map from what
the UAV measures, and flies the cheapest route on what it has learned (``agent.algorithm=mapping``).

The UAV is given the operator's prior of the map (``env.prior``) and measures the truth's psi of
every cell it flies through (``env.measurements``). The learner keeps, for one city:

* the **measured map**: the truth's psi of every cell some training flight has measured (the map
  is static, so one measurement of a cell is its value);
* for the cells not measured yet, the prior **corrected by the residuals** truth - prior of the
  measured cells around them (a Gaussian of ``agent.map_length_m``: a twin's errors are spatially
  correlated), made **optimistic** by ``agent.map_optimism``, a psi that fades as measurements
  near the cell accumulate (:class:`MapEstimate`).

Its policy flies greedily on the exact cost-to-go of that estimate (Dijkstra over the world's
move lattice, 1 + w_r psi per cell entered, :class:`~uav_tl.env.planner.OptimalPlanner`), with
TorchRL's ``EGreedyModule`` for a few random moves. A route the estimate prices too cheaply is
flown, measured and then priced right, so the routes it keeps are the ones that are cheap on the
truth; the optimism extends that to places a pessimistic prior would keep it from (in the built-in
cities the prior mostly under-predicts outage, and T_adapt barely depends on it: docs/twin.md).
Nothing of the truth reaches it except through the measurements in its observations.

What it learns is one city's map, so it is a per-city learner (``strategy=scratch``): it has no
network to transfer, store in the model library or average (``docs/twin.md``, "Learners").
"""

from __future__ import annotations

import math

import numpy as np
import torch
from scipy.ndimage import gaussian_filter
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase, TensorDictSequential
from torchrl.data import TensorSpec

from uav_tl.agent.config import AgentConfig
from uav_tl.agent.exploration import EpsilonSchedule, make_explorer
from uav_tl.env import dynamics as dyn
from uav_tl.env.planner import OptimalPlanner
from uav_tl.ranges import check_ranges


class MapEstimate:
    """What the learner believes the city's psi is, cell by cell (``[ny * nx]``, float64).

    Measured cells hold their measurement. An unmeasured cell x holds

        clip(prior(x) + K*e(x) / (shrink + K*m(x)) - optimism * shrink / (shrink + K*m(x)), 0, 1)

    with e the residuals truth - prior at the measured cells (0 elsewhere), m the indicator of
    measured cells, and K* a Gaussian filter of ``length_m`` normalised to 1 at its centre (so
    K*m counts the measurements near x, each weighted by its distance). ``length_m`` 0: no
    correction of unmeasured cells, only optimism."""

    def __init__(self, prior_psi: np.ndarray, cell_m: float, length_m: float, optimism: float, shrink: float):
        self.shape = tuple(prior_psi.shape)
        self.prior = np.asarray(prior_psi, np.float64).reshape(-1)
        self.sigma = float(length_m) / float(cell_m)
        self.optimism, self.shrink = float(optimism), float(shrink)
        self.measured = np.full(self.prior.shape, np.nan)
        self.version = 0  # bumped whenever a measurement changes the estimate

    @property
    def known(self) -> np.ndarray:
        return ~np.isnan(self.measured)

    def add(self, cells: np.ndarray, values: np.ndarray) -> int:
        """Fold measurements (flat cell indices, the truth's psi there) in; the number of new cells."""
        cells = np.asarray(cells, np.int64)
        new = np.isnan(self.measured[cells])
        if not new.any():
            return 0
        self.measured[cells[new]] = np.clip(np.asarray(values, np.float64)[new], 0.0, 1.0)
        self.version += 1
        return int(np.unique(cells[new]).size)

    def _near(self, field: np.ndarray) -> np.ndarray:
        if self.sigma <= 0:
            return field
        peak = 2.0 * math.pi * self.sigma**2  # a unit impulse's filtered peak is 1 / (2 pi sigma^2)
        return gaussian_filter(field.reshape(self.shape), self.sigma, mode="constant").reshape(-1) * peak

    def psi(self) -> np.ndarray:
        known = self.known
        residual = np.where(known, self.measured - self.prior, 0.0)
        near = self._near(known.astype(np.float64))
        den = self.shrink + near
        correction = self._near(residual) / den if self.sigma > 0 else 0.0
        est = np.clip(self.prior + correction - self.optimism * self.shrink / den, 0.0, 1.0)
        return np.where(known, self.measured, est)

    def state_dict(self) -> dict:
        return {"measured": torch.from_numpy(self.measured.copy()), "version": self.version}

    def load_state_dict(self, state: dict) -> None:
        measured = state["measured"].numpy().astype(np.float64).reshape(-1)
        if measured.shape != self.measured.shape:
            raise ValueError(
                f"the learned map holds {measured.size} cells, this city's map {self.measured.size}: "
                "a mapping learner resumes only in its own city"
            )
        self.measured, self.version = measured, int(state["version"])


class RoutePlanner(TensorDictModuleBase):
    """Greedy on the exact cost-to-go of a :class:`MapEstimate` to each row's target: reads
    ``position`` and ``target``, writes ``action``. The cost-to-go of a target is one Dijkstra,
    kept per row until the row's target or the estimate changes; choosing the moves is batched."""

    in_keys = ["position", "target"]
    out_keys = ["action"]

    def __init__(self, estimate: MapEstimate, planner: OptimalPlanner):
        super().__init__()
        self.estimate, self.planner = estimate, planner
        self._version = -1
        self._step_cost = None
        self._rows: dict = {"targets": None, "ctg": None, "version": None}
        self._moves = np.asarray(dyn.MOVES)

    def _refresh(self) -> None:
        if self._version != self.estimate.version:
            psi = self.estimate.psi()
            self.planner.set_psi(psi)
            self._step_cost = 1.0 + self.planner.w_r * psi
            self._version = self.estimate.version

    def forward(self, td: TensorDictBase) -> TensorDictBase:
        self._refresh()
        pos = td["position"].detach().cpu().numpy().astype(np.float64).reshape(-1, 2)
        tgt = td["target"].detach().cpu().numpy().astype(np.float64).reshape(-1, 2)
        n, rows = len(pos), self._rows
        if rows["ctg"] is None or rows["ctg"].shape[0] != n:
            rows.update(
                targets=np.full((n, 2), np.nan), ctg=np.zeros((n, self._step_cost.size)), version=np.full(n, -1)
            )
        stale = np.flatnonzero((rows["targets"] != tgt).any(-1) | (rows["version"] != self._version))
        for i in stale:  # one C-level Dijkstra per new target (or per row once the estimate changed)
            rows["ctg"][i] = self.planner.cost_to_go(tgt[i])
        rows["targets"][stale], rows["version"][stale] = tgt[stale], self._version
        geo, scores = self.planner.geo, np.full((n, len(self._moves)), np.inf)
        for a, mv in enumerate(self._moves):
            nxt = pos + mv * geo.step
            idx = dyn.cell_index(np, geo, nxt)
            score = self._step_cost[idx] + rows["ctg"][np.arange(n), idx]
            scores[:, a] = np.where(dyn.inside(geo, nxt), score, np.inf)
        action = torch.as_tensor(scores.argmin(1), dtype=torch.int64, device=td["position"].device)
        td.set("action", action.reshape(td["position"].shape[:-1]))
        return td


class MappingAgent(EpsilonSchedule):
    """The :class:`~uav_tl.agent.Agent` of ``agent.algorithm=mapping`` (module docstring)."""

    def __init__(
        self,
        cfg: AgentConfig,
        obs_dim: int,
        action_spec: TensorSpec,
        device: str | torch.device = "cpu",
        patch_size: int = 0,
        env_cfg=None,
        observed_map=None,
    ):
        """``observed_map``: the map the UAV is shown (the world's prior, or the truth on the oracle
        task); ``env_cfg``: the world's config (its step, outage weight and measurements)."""
        check_ranges(cfg, "agent.")
        if observed_map is None or env_cfg is None:
            raise ValueError("agent.algorithm=mapping plans on one city's map: it needs the world it flies in")
        errors = cfg.world_errors(env_cfg.measurements, several_cities=False)
        if errors:
            raise ValueError(errors[0])
        self.cfg, self.env_cfg, self.device = cfg, env_cfg, torch.device(device)
        scalars, _, _ = dyn.obs_layout(
            env_cfg.obs_mode,
            env_cfg.patch_size,
            env_cfg.crop_cells,
            env_cfg.crop_coarse_m,
            env_cfg.measurements,
            env_cfg.position_features,
        )
        self._measured_at = scalars - env_cfg.measurements  # the newest measurement's feature
        self.estimate = MapEstimate(
            observed_map.psi, observed_map.cell_size, cfg.map_length_m, cfg.map_optimism, cfg.map_shrink
        )
        self.planner = OptimalPlanner(observed_map, env_cfg.step_length, env_cfg.reward.w_r)
        self.greedy_actor = RoutePlanner(self.estimate, self.planner)
        # the exploring policy keeps its own rows' routes (it flies other UAVs than the evaluation)
        self.actor = RoutePlanner(self.estimate, OptimalPlanner(observed_map, env_cfg.step_length, env_cfg.reward.w_r))
        self.explorer = make_explorer(cfg, action_spec)
        self.policy = TensorDictSequential(self.actor, self.explorer)
        self.signature = self.signature_for_run(cfg, env_cfg)

    @staticmethod
    def signature_for_run(cfg: AgentConfig, env_cfg) -> dict:
        """What the learner is, for checkpoints: a learned map, with the settings that shape it."""
        return {
            "kind": "map",
            "length_m": float(cfg.map_length_m),
            "optimism": float(cfg.map_optimism),
            "shrink": float(cfg.map_shrink),
        }

    # learning ---------------------------------------------------------------------------
    def learn(self, rollout: TensorDictBase, frames_per_update: int, updates: bool = True) -> list[float]:
        """Fold the rollout's measurements into the map (``updates`` False: keep it as it is). No
        gradient steps, so no losses."""
        if updates:
            nxt = rollout["next"]
            pos = nxt["position"].reshape(-1, 2).cpu().numpy().astype(np.float64)
            psi = nxt["observation"][..., self._measured_at].reshape(-1).cpu().numpy()
            geo = self.planner.geo
            on_map = dyn.inside(geo, pos)
            self.estimate.add(dyn.cell_index(np, geo, pos[on_map]), psi[on_map])
        return []

    def on_episodes(self, episodes: int) -> None:
        pass

    # transfer: nothing of it carries to another city -----------------------------------------
    def network_signature(self) -> dict:
        return dict(self.signature)

    def network_weights(self) -> dict[str, torch.Tensor]:
        return {}  # a city's measured map is not a model for another city: nothing to store or average

    def load_network(self, weights: dict[str, torch.Tensor], source: str = "source model") -> None:
        raise ValueError(
            f"agent.algorithm=mapping learns one city's map and cannot start from {source}: "
            "use strategy=scratch (docs/twin.md)"
        )

    def set_trunk_frozen(self, frozen: bool) -> None:
        pass

    def set_lr_scale(self, scale: float) -> None:
        pass

    @property
    def cells_measured(self) -> int:
        return int(self.estimate.known.sum())

    # persistence ------------------------------------------------------------------------
    def state_dict(self) -> dict:
        return {"network": self.network_signature(), "map": self.estimate.state_dict(), "epsilon": self.epsilon}

    def load_state_dict(self, state: dict) -> None:
        self.estimate.load_state_dict(state["map"])
        self.set_epsilon(float(state["epsilon"]))
