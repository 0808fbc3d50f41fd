"""Dueling double DQN with multi-step returns and prioritized replay, from TorchRL primitives.

Network: :class:`DuelingQNetwork` inside a ``QValueActor``; exploration: ``EGreedyModule``
on the paper's multiplicative schedule (epsilon x decay per finished episode);
loss: ``DQNLoss(double_dqn=True, delay_value=True)``; target network: ``SoftUpdate`` or a
``HardUpdate`` every few episodes; replay: ``TensorDictPrioritizedReplayBuffer`` with the
terminal-aware n-step transform.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import List

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictSequential
from torchrl.data import LazyTensorStorage, TensorDictPrioritizedReplayBuffer, TensorSpec
from torchrl.modules import EGreedyModule, QValueActor
from torchrl.objectives import DQNLoss, HardUpdate, SoftUpdate

from uav_tl.agent.multistep import TerminalAwareMultiStep
from uav_tl.agent.network import DuelingQNetwork

# what a transition in the replay buffer keeps
TRANSITION_KEYS = (
    "observation",
    "action",
    ("next", "observation"),
    ("next", "reward"),
    ("next", "done"),
    ("next", "terminated"),
    ("next", "truncated"),
)


@dataclass
class AgentConfig:
    hidden: List[int] = field(default_factory=lambda: [128, 128])
    lr: float = 1e-3
    gamma: float = 0.99
    n_steps: int = 30  # multi-step return length (1 = one-step TD)
    buffer_size: int = 100_000
    learning_starts: int = 5_000  # transitions in the buffer before the first update
    batch_size: int = 32
    alpha: float = 0.6  # prioritisation exponent
    beta: float = 0.4  # importance-sampling exponent
    loss: str = "l2"  # l2 | smooth_l1 | l1
    grad_clip: float = 10.0
    target_update: str = "soft"  # soft | hard
    tau: float = 0.01  # soft update rate per gradient step
    hard_update_episodes: int = 5  # hard update period, in finished episodes
    eps_init: float = 1.0
    eps_decay: float = 0.998  # per finished episode
    eps_min: float = 0.05


class DDQNAgent:
    """Owns the networks, the exploration module, the loss, the target updater and the buffer."""

    def __init__(self, cfg: AgentConfig, obs_dim: int, action_spec: TensorSpec, device: str | torch.device = "cpu"):
        if cfg.target_update not in ("soft", "hard"):
            raise ValueError(f"agent.target_update must be 'soft' or 'hard', got {cfg.target_update!r}")
        self.cfg, self.device = cfg, torch.device(device)
        self.net = DuelingQNetwork(obs_dim, action_spec.space.n, cfg.hidden).to(self.device)
        self.actor = QValueActor(self.net, in_keys=["observation"], spec=action_spec)
        self.explorer = EGreedyModule(action_spec, eps_init=cfg.eps_init, eps_end=cfg.eps_min, annealing_num_steps=1)
        self.policy = TensorDictSequential(self.actor, self.explorer)
        self.loss = DQNLoss(self.actor, loss_function=cfg.loss, delay_value=True, double_dqn=True, action_space=action_spec)
        self.loss.make_value_estimator(gamma=cfg.gamma)
        if cfg.target_update == "soft":
            self.target_updater = SoftUpdate(self.loss, tau=cfg.tau)
        else:
            self.target_updater = HardUpdate(self.loss, value_network_update_interval=1)
        self.optimizer = torch.optim.Adam(self.loss.parameters(), lr=cfg.lr)
        self.buffer = self.make_buffer()
        self._last_hard_update_episode = 0

    def make_buffer(self) -> TensorDictPrioritizedReplayBuffer:
        c = self.cfg
        transform = TerminalAwareMultiStep(c.n_steps, c.gamma, flatten=True) if c.n_steps > 1 else None
        return TensorDictPrioritizedReplayBuffer(
            alpha=c.alpha,
            beta=c.beta,
            storage=LazyTensorStorage(c.buffer_size, device=self.device),
            batch_size=c.batch_size,
            priority_key="td_error",
            transform=transform,
        )

    # exploration ------------------------------------------------------------------------
    @property
    def epsilon(self) -> float:
        return float(self.explorer.eps)

    def set_epsilon_for(self, episodes: int, eps_init: float | None = None) -> float:
        """The paper's schedule: eps = max(eps_min, eps_init * decay ** episodes)."""
        eps0 = self.cfg.eps_init if eps_init is None else eps_init
        eps = max(self.cfg.eps_min, eps0 * self.cfg.eps_decay**episodes)
        self.explorer.eps.fill_(eps)
        return eps

    # learning ---------------------------------------------------------------------------
    def store(self, rollout: TensorDictBase) -> None:
        """Add a collected ``[N, T]`` rollout to the replay buffer (n-step windows if n > 1)."""
        data = rollout.select(*TRANSITION_KEYS)
        self.buffer.extend(data if self.cfg.n_steps > 1 else data.reshape(-1))

    @property
    def ready(self) -> bool:
        return len(self.buffer) >= max(self.cfg.learning_starts, self.cfg.batch_size)

    def update(self) -> float:
        """One gradient step on a prioritized batch; returns the loss."""
        batch = self.buffer.sample()
        loss = self.loss(batch)["loss"]
        self.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        if self.cfg.grad_clip > 0:
            torch.nn.utils.clip_grad_norm_(self.loss.value_network_params.values(True, True), self.cfg.grad_clip)
        self.optimizer.step()
        self.buffer.update_tensordict_priority(batch)
        if self.cfg.target_update == "soft":
            self.target_updater.step()
        return float(loss.detach())

    def on_episodes(self, episodes: int) -> None:
        """Hard target updates every ``hard_update_episodes`` finished episodes."""
        if self.cfg.target_update == "hard" and episodes - self._last_hard_update_episode >= self.cfg.hard_update_episodes:
            self.target_updater.step()
            self._last_hard_update_episode = episodes

    # persistence ------------------------------------------------------------------------
    def state_dict(self) -> dict:
        return {
            "network": self.net.signature(),
            "loss": self.loss.state_dict(),
            "optimizer": self.optimizer.state_dict(),
            "epsilon": self.epsilon,
            "last_hard_update_episode": self._last_hard_update_episode,
            "buffer": self.buffer.state_dict(),
        }

    def load_state_dict(self, state: dict) -> None:
        self.loss.load_state_dict(state["loss"])
        self.optimizer.load_state_dict(state["optimizer"])
        self.explorer.eps.fill_(state["epsilon"])
        self._last_hard_update_episode = state["last_hard_update_episode"]
        if state.get("buffer") is not None:
            self.buffer.load_state_dict(state["buffer"])
