"""What the rest of uav-tl asks of a learner: the :class:`Agent` interface, the :data:`AGENTS`
registry (``agent.algorithm``) and :func:`make_agent`, the one place an agent is built.

The training loop, checkpoints, transfer, the library, federated averaging, the figures and the
O-RAN dispatch talk to this interface only; :class:`~uav_tl.agent.ddqn.DDQNAgent` is its one
algorithm today, with any network of :data:`~uav_tl.agent.network.NETWORKS`. A second algorithm
is a module with a class that has these methods, its entry in :data:`~uav_tl.agent.config.AGENTS`
(``uav_tl/agent/config.py``) and the settings it reads in :class:`~uav_tl.agent.config.AgentConfig`
(``docs/extending.md``).
"""

from __future__ import annotations

import inspect
from typing import Optional, Protocol, runtime_checkable

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torchrl.data import TensorSpec

from uav_tl.agent.config import AGENTS
from uav_tl.agent.network import signature_for
from uav_tl.env.dynamics import MOVES, obs_dim_of, obs_layout


class Diverged(ArithmeticError):
    """What :meth:`Agent.learn` raises when a gradient step meets a loss or td-errors that are not
    finite (e.g. ``agent.lr=1e6``): the Q-network diverged. :class:`~uav_tl.agent.DDQNAgent` raises
    it before the step and before the td-errors become priorities (the prioritized sampler's sums
    would overflow), so the replay buffer stays usable; the training run stops learning, finishes
    and says so (:class:`uav_tl.training.Experiment`: ``results["diverged"]``). ``losses``: those of
    the steps :meth:`Agent.learn` took before it."""

    losses: list = []


@runtime_checkable
class Agent(Protocol):
    policy: TensorDictModuleBase  # acts while training (with exploration)
    greedy_actor: TensorDictModuleBase  # the policy that is evaluated, stored and served

    # exploration
    @property
    def epsilon(self) -> float: ...

    def set_epsilon(self, eps: float) -> float: ...

    def set_epsilon_for(self, episodes: int, eps_init: Optional[float] = None) -> float: ...

    # learning
    def learn(self, rollout: TensorDictBase, frames_per_update: int, updates: bool = True) -> list[float]: ...

    def on_episodes(self, episodes: int) -> None: ...

    # transfer and fine-tuning
    def network_signature(self) -> dict: ...

    def network_weights(self) -> dict[str, torch.Tensor]: ...

    def load_network(self, weights: dict[str, torch.Tensor], source: str = "source model") -> None: ...

    def set_trunk_frozen(self, frozen: bool) -> None: ...

    def set_lr_scale(self, scale: float) -> None: ...

    # persistence (tensors, numbers and strings only: checkpoints load with weights_only=True)
    def state_dict(self) -> dict: ...

    def load_state_dict(self, state: dict) -> None: ...


def observation_layout(env_cfg) -> tuple[int, int]:
    """(features per observation, side of the map image at its end or 0) of a world config: the
    patch's side (``obs_mode=patch``) or the crop's (``obs_mode=crop``); the scalar features and the
    image's channels follow from these two (:func:`uav_tl.env.dynamics.obs_layout`, ``image_layout``)."""
    _, channels, side = obs_layout(env_cfg.obs_mode, env_cfg.patch_size, env_cfg.crop_cells, env_cfg.crop_coarse_m)
    return obs_dim_of(env_cfg), side if channels else 0


def network_signature_for(agent_cfg, env_cfg) -> dict:
    """The signature of the network a run with these settings builds (checked before it is built); an
    algorithm without a Q-network (``mapping``) describes what it learns instead (its ``signature_for_run``)."""
    own = getattr(AGENTS.get(agent_cfg.algorithm), "signature_for_run", None)
    if own is not None:
        return own(agent_cfg, env_cfg)
    dim, patch = observation_layout(env_cfg)
    return signature_for(agent_cfg.network, agent_cfg, dim, patch, len(MOVES), env=env_cfg)


def make_agent(
    agent_cfg, env_cfg, action_spec: TensorSpec, device: str | torch.device = "cpu", observed_map=None, heights=None
) -> Agent:
    """The agent ``agent.algorithm`` names, with the network ``agent.network`` names, for this observation.
    ``observed_map``: the map the UAV is shown (the prior, or the truth), and ``heights``: the city's
    building heights on its grid, for an algorithm whose constructor takes them (``mapping`` plans on
    the map and corrects it from the geometry); a Q-learner reads the map only through its observations."""
    dim, patch = observation_layout(env_cfg)
    cls = AGENTS.get(agent_cfg.algorithm)
    takes = inspect.signature(cls).parameters
    extra = {k: v for k, v in (("observed_map", observed_map), ("heights", heights)) if k in takes}
    return cls(agent_cfg, dim, action_spec, device=device, patch_size=patch, env_cfg=env_cfg, **extra)
