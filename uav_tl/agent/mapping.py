"""A model-based per-city learner for the twin task: it learns the city's true radio map from what
the UAV measures, and flies the cheapest route on what it has learned (``agent.algorithm=mapping``).

The UAV is given the operator's prior of the map (``env.prior``) and measures the truth's psi of
every cell it flies through (``env.measurements``). The learner keeps, for each city it flies (one;
several for a generalist, which shares one correction model between them):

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

What it learns is each city's map; what of it carries to another city is **how the prior erred**
there. Its model (its "network", ``network_weights()``) is a :class:`~uav_tl.agent.correction.TwinCorrection`
fitted on the cells its flights measured (ridge regression of the residual on features an operator
has for any city, shrunk toward the model it started from), which the model library stores, FedAvg
averages and a transfer strategy (naive, selection, M_G) loads: a learner started from a
correction plans on the prior corrected by it (``docs/twin.md``, "Learners").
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
from uav_tl.agent.correction import TwinCorrection, cell_features, design, fit_correction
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

    def set_prior(self, prior_psi: np.ndarray) -> None:
        """Plan the unmeasured cells on another prior (a corrected one); measurements are kept."""
        prior = np.clip(np.asarray(prior_psi, np.float64).reshape(-1), 0.0, 1.0)
        if prior.shape != self.prior.shape:
            raise ValueError(f"a prior of {prior.size} cells for a map of {self.prior.size}")
        self.prior = prior
        self.version += 1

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
    ``position`` and ``target`` (and ``city_index`` over several cities), writes ``action``. The
    cost-to-go of a target is one Dijkstra, kept per row until the row's target, city or estimate
    changes; choosing the moves is batched (one pass per city, none per UAV).

    ``estimates`` and ``planners``: one per city, in the world's order (one: a city's learner);
    :meth:`for_city` is the planner of one of them, which the evaluation of each city flies."""

    out_keys = ["action"]

    def __init__(self, estimates: list[MapEstimate], planners: list[OptimalPlanner]):
        super().__init__()
        if len(estimates) != len(planners) or not estimates:
            raise ValueError("a route planner needs one planner per estimate")
        self.estimates, self.planners = list(estimates), list(planners)
        self.k = len(estimates)
        self.in_keys = ["position", "target"] + (["city_index"] if self.k > 1 else [])
        self._version = [-1] * self.k
        self._step_cost: list = [None] * self.k
        self._cells = max(e.prior.size for e in self.estimates)
        self._rows: dict = {"targets": None, "ctg": None, "version": None, "city": None}
        self._moves = np.asarray(dyn.MOVES)
        self._single: dict[int, "RoutePlanner"] = {}

    def for_city(self, city: int) -> "RoutePlanner":
        """The greedy planner of city ``city`` alone (the same estimate: it sees every measurement)."""
        if self.k == 1:
            return self
        if city not in self._single:
            p = self.planners[city]
            self._single[city] = RoutePlanner([self.estimates[city]], [OptimalPlanner(p.map, p.step, p.w_r)])
        return self._single[city]

    def _refresh(self) -> None:
        for c, (est, planner) in enumerate(zip(self.estimates, self.planners)):
            if self._version[c] != est.version:
                psi = est.psi()
                planner.set_psi(psi)
                self._step_cost[c] = 1.0 + planner.w_r * psi
                self._version[c] = est.version

    def forward(self, td: TensorDictBase) -> TensorDictBase:
        self._refresh()
        pos = td["position"].detach().cpu().numpy().astype(np.float64).reshape(-1, 2)
        tgt = td["target"].detach().cpu().numpy().astype(np.float64).reshape(-1, 2)
        n, rows = len(pos), self._rows
        if self.k > 1:
            city = td["city_index"].detach().cpu().numpy().astype(np.int64).reshape(-1)
        else:
            city = np.zeros(n, np.int64)
        if rows["ctg"] is None or rows["ctg"].shape[0] != n:
            rows.update(
                targets=np.full((n, 2), np.nan),
                ctg=np.zeros((n, self._cells)),
                version=np.full(n, -1),
                city=np.full(n, -1),
            )
        version = np.asarray(self._version)[city]
        stale = np.flatnonzero((rows["targets"] != tgt).any(-1) | (rows["version"] != version) | (rows["city"] != city))
        for i in stale:  # one C-level Dijkstra per new target (or per row once its estimate changed)
            ctg = self.planners[city[i]].cost_to_go(tgt[i])
            rows["ctg"][i, : ctg.size] = ctg
        rows["targets"][stale], rows["version"][stale], rows["city"][stale] = tgt[stale], version[stale], city[stale]
        scores = np.full((n, len(self._moves)), np.inf)
        for c in np.unique(city):
            r = np.flatnonzero(city == c)
            geo, step_cost = self.planners[c].geo, self._step_cost[c]
            for a, mv in enumerate(self._moves):
                nxt = pos[r] + mv * geo.step
                idx = dyn.cell_index(np, geo, nxt)
                score = step_cost[idx] + rows["ctg"][r, idx]
                scores[r, a] = np.where(dyn.inside(geo, nxt), score, np.inf)
        action = torch.as_tensor(scores.argmin(1), dtype=torch.int64, device=td["position"].device)
        td.set("action", action.reshape(td["position"].shape[:-1]))
        return td


class MappingAgent(EpsilonSchedule):
    """The :class:`~uav_tl.agent.Agent` of ``agent.algorithm=mapping`` (module docstring).

    Over several cities at once (a :class:`~uav_tl.env.MultiCityWorld`: a generalist) it keeps one
    measured map per city and **one** correction model, refitted on the measured cells of every
    city: what it learns to carry to a city it never flew is how the prior errs, from the features
    an operator has for any city (no position of any map's cells)."""

    def __init__(
        self,
        cfg: AgentConfig,
        obs_dim: int,
        action_spec: TensorSpec,
        device: str | torch.device = "cpu",
        patch_size: int = 0,
        env_cfg=None,
        observed_map=None,
        heights=None,
    ):
        """``observed_map``: the map the UAV is shown (the world's prior, or the truth on the oracle
        task), or a list of them, one per city in the world's order (a world of several cities);
        ``env_cfg``: the world's config (its step, outage weight and measurements); ``heights``:
        the city's building heights on the map's grid (None: a map without geometry), which the
        correction model reads, or a list like ``observed_map``'s."""
        check_ranges(cfg, "agent.")
        if observed_map is None or env_cfg is None:
            raise ValueError("agent.algorithm=mapping plans on the cities' maps: it needs the world it flies in")
        maps = list(observed_map) if isinstance(observed_map, (list, tuple)) else [observed_map]
        heights = list(heights) if isinstance(heights, (list, tuple)) else [heights] * len(maps)
        if len(heights) != len(maps) or not maps:
            raise ValueError(f"{len(maps)} maps and {len(heights)} height maps: give one of each per city")
        errors = cfg.world_errors(env_cfg.measurements)
        if errors:
            raise ValueError(errors[0])
        self.cfg, self.env_cfg, self.device = cfg, env_cfg, torch.device(device)
        scalars, _, _ = dyn.obs_layout_of(env_cfg)
        self._measured_at = scalars - env_cfg.measurements  # the newest measurement's feature
        self.estimates = [
            MapEstimate(m.psi, m.cell_size, cfg.map_length_m, cfg.map_optimism, cfg.map_shrink) for m in maps
        ]
        self.shown_psi = [np.asarray(m.psi, np.float64).reshape(-1) for m in maps]  # the priors as given
        self.features = [cell_features(m, h) for m, h in zip(maps, heights)]
        # every cell's regression terms, for the prediction after each refit
        self._design = [design(f) for f in self.features]
        # the model it started from (zeros: none; a transferred or aggregated one), which every refit is
        # shrunk toward, and its model now (the start refitted on what it measured)
        self.start = np.zeros(1 + 2 * self.features[0].shape[1])
        self.correction = self.start.copy()
        step, w_r = env_cfg.step_length, env_cfg.reward.w_r
        self.planners = [OptimalPlanner(m, step, w_r) for m in maps]
        self.greedy_actor = RoutePlanner(self.estimates, self.planners)
        # the exploring policy keeps its own rows' routes (it flies other UAVs than the evaluation)
        self.actor = RoutePlanner(self.estimates, [OptimalPlanner(m, step, w_r) for m in maps])
        self.explorer = make_explorer(cfg, action_spec)
        self.policy = TensorDictSequential(self.actor, self.explorer)
        self.signature = self.signature_for_run(cfg, env_cfg)

    @property
    def estimate(self) -> MapEstimate:
        """The first (a city's learner: its only) city's estimate."""
        return self.estimates[0]

    @staticmethod
    def signature_for_run(cfg: AgentConfig, env_cfg) -> dict:
        """What the learner stores, transfers and checks checkpoints against: its correction model
        (the same in every city, so one city's model loads into another's learner)."""
        return TwinCorrection.signature_for()

    # learning ---------------------------------------------------------------------------
    def learn(self, rollout: TensorDictBase, frames_per_update: int, updates: bool = True) -> list[float]:
        """Fold the rollout's measurements into the map and (``agent.map_refit``) refit the correction
        on every cell measured so far. No gradient steps, so no losses. ``updates`` False (a
        transferred start's prefill: "store, do not update") withholds nothing here: a measurement is
        what a replay buffer would store, and the refit is anchored at the model the run started
        from, so it cannot wipe a transferred model out the way early gradient steps can."""
        nxt = rollout["next"]
        pos = nxt["position"].reshape(-1, 2).cpu().numpy().astype(np.float64)
        psi = nxt["observation"][..., self._measured_at].reshape(-1).cpu().numpy()
        if len(self.estimates) > 1:
            city = nxt["city_index"].reshape(-1).cpu().numpy().astype(np.int64)
        else:
            city = np.zeros(len(pos), np.int64)
        new = 0
        for c in np.unique(city):
            geo = self.planners[c].geo
            rows = city == c
            on_map = rows & dyn.inside(geo, pos)
            new += self.estimates[c].add(dyn.cell_index(np, geo, pos[on_map]), psi[on_map])
        if new and self.cfg.map_refit:
            self._apply_correction(self.fitted_correction())
        return []

    def on_episodes(self, episodes: int) -> None:
        pass

    def set_epsilon_for(self, episodes: int, eps_init: float | None = None) -> float:
        """Its own schedule whatever ``eps_init`` says: fine-tuning's higher starting epsilon (the
        paper's 0.5 after a transfer) re-opens a Q-learner's exploration; this learner explores by
        planning on what it has not measured, and random moves only slow it."""
        return super().set_epsilon_for(episodes, None)

    # transfer: the model of where the prior errs ------------------------------------------
    def network_signature(self) -> dict:
        return dict(self.signature)

    def fitted_correction(self) -> np.ndarray:
        """The correction's weights fitted on every cell measured so far, in every city (residual =
        measured psi - the prior as given), shrunk toward the model the learner started from
        (``agent.map_ridge``)."""
        features, residual = [], []
        for est, shown, feat in zip(self.estimates, self.shown_psi, self.features):
            known = est.known
            features.append(feat[known])
            residual.append(est.measured[known] - shown[known])
        return fit_correction(np.concatenate(features), np.concatenate(residual), self.start, self.cfg.map_ridge)

    def network_weights(self) -> dict[str, torch.Tensor]:
        """Its model of where the prior errs: the start refitted on what it measured after every
        rollout (``agent.map_refit``; with the refit off, fitted now). What the model library stores
        and FedAvg averages; the measured map itself belongs to this city alone."""
        weight = self.correction if self.cfg.map_refit else self.fitted_correction()
        return {"weight": torch.as_tensor(weight, dtype=torch.float32)}

    def load_network(self, weights: dict[str, torch.Tensor], source: str = "source model") -> None:
        """Start from ``source``'s correction (a transferred or an aggregated model): the unmeasured
        cells are planned on the prior it corrects, and later refits are shrunk toward it. What this
        learner measured stays measured."""
        self.start = self._checked(weights, source)
        self._apply_correction(self.start.copy())

    @staticmethod
    def _checked(weights: dict[str, torch.Tensor], source: str) -> np.ndarray:
        """``weights`` as a correction's float64 weight vector; ValueError (one line) unless they are one."""
        try:
            TwinCorrection().load_state_dict(dict(weights), strict=True)
        except (RuntimeError, TypeError, ValueError) as err:
            first = str(err).strip().splitlines()
            raise ValueError(
                f"{source} is not a twin correction model ({', '.join(first[1:2] or first[:1]).strip()}): "
                "agent.algorithm=mapping starts only from another mapping learner's model"
            ) from None
        weight = weights["weight"].detach().double().cpu().numpy().reshape(-1).copy()
        if not np.isfinite(weight).all():
            raise ValueError(f"{source}: the correction's weights hold NaN or inf")
        return weight

    def _apply_correction(self, weight: np.ndarray) -> None:
        """Make ``weight`` the model now: plan the unmeasured cells on the prior as given plus what it predicts."""
        self.correction = np.asarray(weight, np.float64)
        for est, shown, terms in zip(self.estimates, self.shown_psi, self._design):
            est.set_prior(shown + terms @ self.correction)

    def set_trunk_frozen(self, frozen: bool) -> None:
        pass

    def set_lr_scale(self, scale: float) -> None:
        pass

    @property
    def cells_measured(self) -> int:
        return int(sum(e.known.sum() for e in self.estimates))

    # persistence ------------------------------------------------------------------------
    def state_dict(self) -> dict:
        return {
            "network": self.network_signature(),
            "maps": [e.state_dict() for e in self.estimates],
            "correction_start": torch.from_numpy(self.start.copy()),
            "correction": torch.from_numpy(self.correction.copy()),
            "epsilon": self.epsilon,
        }

    def load_state_dict(self, state: dict) -> None:
        self.start = self._checked({"weight": state["correction_start"]}, "the checkpoint's start model")
        self._apply_correction(self._checked({"weight": state["correction"]}, "the checkpoint's model"))
        maps = state["maps"]
        if len(maps) != len(self.estimates):
            raise ValueError(
                f"the checkpoint holds the maps of {len(maps)} cities, this run flies {len(self.estimates)}: "
                "a mapping learner resumes only over its own cities"
            )
        for est, m in zip(self.estimates, maps):
            est.load_state_dict(m)
        self.set_epsilon(float(state["epsilon"]))
