"""The typed config of continual learning (:class:`CLConfig`, ``cl.*``) and its quick setting.

Nothing here imports torch: the command lines read the schema, and ``python -m uav_tl.oran deploy
--quick`` the quick setting, without loading the learner (:mod:`uav_tl.continual.fedavg`).
"""

from __future__ import annotations

from dataclasses import dataclass

from omegaconf import OmegaConf

from uav_tl import CONF_DIR
from uav_tl.ranges import bounded

WEIGHTINGS = ("similarity", "equal", "none")
QUICK_CL_FILE = CONF_DIR / "cl" / "quick.yaml"


@dataclass
class CLConfig:
    rounds: int = bounded(1000, ge=1)  # the paper's
    local_episodes: int = bounded(10, ge=1)  # per client per round
    aggregate_every: int = bounded(1, ge=1)  # E
    eval_every: int = bounded(100, ge=1)  # K rounds
    weighting: str = bounded(
        "similarity", choices=WEIGHTINGS
    )  # similarity | equal (FedAvg) | none (no CL: clients never averaged)
    n_steps: int = bounded(10, ge=1)  # the paper's
    learning_starts: int = bounded(1000, ge=0)
    eps_init: float = bounded(0.5, ge=0, le=1)
    eps_decay: float = bounded(0.99, gt=0, le=1)  # per round
    num_envs: int = bounded(16, ge=1)
    frames_per_env: int = bounded(16, ge=1)
    frames_per_update: int = bounded(16, ge=1)
    checkpoint_every_rounds: int = bounded(10, ge=1)


def quick_cl() -> dict:
    """The one quick setting (``cl=quick``, ``conf/cl/quick.yaml``): what it changes of :class:`CLConfig`."""
    return OmegaConf.to_container(OmegaConf.load(QUICK_CL_FILE))
