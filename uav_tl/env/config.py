"""The world's typed config (``env.*``): :class:`WorldConfig`, its reward (:class:`RewardParams`)
and its users (:class:`UserModel`), with the names of the observation modes and rewards.

Nothing here imports torch or numpy, so the command line reads its schema without loading the
world (:mod:`uav_tl.env.world`, :mod:`uav_tl.env.dynamics` and :mod:`uav_tl.env.users` use
these and re-export them).
"""

from __future__ import annotations

from dataclasses import dataclass, field

from uav_tl.radio.config import PRIORS
from uav_tl.ranges import bounded

OBS_MODES = ("paper", "relative", "patch", "crop")
REWARDS = ("paper", "shaped")


@dataclass
class RewardParams:
    kind: str = bounded("shaped", choices=REWARDS)  # "paper" or "shaped"
    # weight of the outage probability (the paper's 0.8: env=paper; docs/task.md, "The objective")
    w_r: float = bounded(5.0, ge=0)
    gamma: float = bounded(0.995, gt=0, le=1)  # discount, for potential-based shaping (= agent.gamma)
    # paper: R = -d - w_r psi - step_penalty + R_goal [reached] - C_out [left]
    step_penalty: float = bounded(1.0, ge=0)
    r_goal: float = bounded(2000.0, ge=0)
    c_out: float = bounded(10000.0, ge=0)
    distance_unit_m: float = bounded(1.0, gt=0)
    # shaped: scale * (-(1 + w_r psi) + gamma Phi(s') - Phi(s) + bonus [reached] - penalty [left]),
    # Phi = -distance / step length, and Phi = 0 at the goal so the optimum is unchanged.
    goal_bonus: float = bounded(2.0, ge=0)
    exit_penalty: float = bounded(
        100.0, ge=0
    )  # must beat the discounted cost of the longest route: 30 (1 + w_r) / 1.8 (docs/task.md, "The objective")
    # the map's edge: "fence" refuses the move (the UAV stays where it is and pays that cell's cost), a
    # geofence; "exit" ends the episode with the exit penalty (the paper's C_out), which a learner
    # can prefer to a long route through outage (docs/task.md, "The map's edge")
    edge: str = bounded("fence", choices=("fence", "exit"))
    scale: float = bounded(0.1, gt=0)


@dataclass
class UserModel:
    """The moving users of the target area (:mod:`uav_tl.env.users`)."""

    n_users: int = bounded(20, ge=1)
    spread_m: float = bounded(40.0, ge=0)
    drift_m: float = bounded(60.0, ge=0)


@dataclass
class WorldConfig:
    speed: float = bounded(20.0, gt=0)  # m/s (V_max)
    step_time: float = bounded(1.0, gt=0)  # s per move
    max_steps: int = bounded(100, ge=1)
    # paper | relative | patch (relative + psi around the UAV) | crop (target offset + a metric psi crop)
    obs_mode: str = bounded("patch", choices=OBS_MODES)
    patch_size: int = bounded(5, ge=1)
    patch_stride_cells: int = bounded(0, ge=0)  # 0: one step
    # crop: crop_cells x crop_cells sample points crop_cell_m apart around the UAV (odd: centred on it),
    # whatever the map's cell size (31 x 10 m: 300 m across, docs/world.md "The crop observation")
    crop_cells: int = bounded(31, ge=1)
    crop_cell_m: float = bounded(10.0, gt=0)
    # crop: a coarse view as well (0: none): crop_cells x crop_cells points this far apart, each the
    # mean psi and off-map share of the square of that side around it, and the target's point in it
    # (docs/world.md "The coarse view")
    crop_coarse_m: float = bounded(0.0, ge=0)
    # exploring starts: the share of episodes that launch from a uniformly drawn cell of the whole map
    # instead of the launch area, so that a learner meets the target area early; evaluation flies its
    # own launch/target pairs whatever this is (docs/task.md, "The learner")
    explore_starts: float = bounded(0.5, ge=0, le=1)
    # the map the policy observes (its patch or crop): the truth (an oracle), or the operator's prior of it,
    # a prediction that is wrong in places (uav_tl.radio.twin); costs always come from the truth
    prior: str = bounded("truth", choices=PRIORS)
    # what the UAV measures of the truth: the psi of the cell it is in and of the cells it was in before,
    # newest first (this many values; 0: none), observed after the offsets (docs/twin.md, "What the UAV measures")
    measurements: int = bounded(0, ge=0, le=64)
    # relative / patch: sin and cos of the position (from the map's centre) along x and y at this many
    # wavelengths, POSITION_WAVELENGTHS_M apart on a log scale (0: none): what lets a per-city learner
    # remember where the truth differs from what it is shown (docs/twin.md, "What the UAV measures")
    position_features: int = bounded(0, ge=0, le=16)
    reward: RewardParams = field(default_factory=RewardParams)
    users: UserModel = field(default_factory=UserModel)

    @property
    def step_length(self) -> float:
        return self.speed * self.step_time


def twin_world() -> WorldConfig:
    """The twin task (``env=twin``): the policy is shown the operator's analytic prior of the map and
    measures the truth's psi of its last four cells; it flies through, and pays for, the truth."""
    return WorldConfig(prior="analytic", measurements=4)


def paper_world() -> WorldConfig:
    """The paper's task as written (``env=paper``): absolute observations, its reward, w_r = 0.8,
    every episode launched in the launch area, and leaving the map ends the episode."""
    return WorldConfig(obs_mode="paper", reward=RewardParams(kind="paper", w_r=0.8, edge="exit"), explore_starts=0.0)
