"""The dueling Q network: Q(s, a) = V(s) + A(s, a) - mean_a A(s, a)."""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import nn


class DuelingQNetwork(nn.Module):
    def __init__(self, obs_dim: int, n_actions: int, hidden: Sequence[int] = (128, 128)):
        super().__init__()
        self.obs_dim, self.n_actions, self.hidden = int(obs_dim), int(n_actions), tuple(int(h) for h in hidden)
        layers, width = [], self.obs_dim
        for h in self.hidden:
            layers += [nn.Linear(width, h), nn.ReLU()]
            width = h
        self.trunk = nn.Sequential(*layers)
        self.value = nn.Linear(width, 1)
        self.advantage = nn.Linear(width, self.n_actions)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        z = self.trunk(obs)
        adv = self.advantage(z)
        return self.value(z) + adv - adv.mean(-1, keepdim=True)

    def signature(self) -> dict:
        """What a checkpoint must match to be loaded into this network."""
        return {"obs_dim": self.obs_dim, "hidden": list(self.hidden), "n_actions": self.n_actions}
