"""Epsilon-greedy exploration on the paper's schedule, shared by the learners: each owns a TorchRL
``EGreedyModule`` (``self.explorer``) and its :class:`~uav_tl.agent.config.AgentConfig` (``self.cfg``)."""

from __future__ import annotations

from torchrl.data import TensorSpec
from torchrl.modules import EGreedyModule


def make_explorer(cfg, action_spec: TensorSpec) -> EGreedyModule:
    """The exploration module, its epsilon set by :class:`EpsilonSchedule` (not annealed by TorchRL)."""
    return EGreedyModule(action_spec, eps_init=cfg.eps_init, eps_end=cfg.eps_min, annealing_num_steps=1)


class EpsilonSchedule:
    """``epsilon`` / ``set_epsilon`` / ``set_epsilon_for`` of the :class:`~uav_tl.agent.Agent` interface."""

    @property
    def epsilon(self) -> float:
        return float(self.explorer.eps)

    def set_epsilon(self, eps: float) -> float:
        self.explorer.eps.fill_(eps)
        return float(eps)

    def set_epsilon_for(self, episodes: int, eps_init: float | None = None) -> float:
        """The paper's schedule: eps = max(eps_min, eps_init * decay ** episodes)."""
        eps0 = self.cfg.eps_init if eps_init is None else eps_init
        return self.set_epsilon(max(self.cfg.eps_min, eps0 * self.cfg.eps_decay**episodes))
