"""A multi-step replay transform that respects terminal states.

Defect in torchrl 0.14.1: ``MultiStepTransform`` moves ``("next", obs)`` to the end of each
n-step window (``t + steps_to_next_obs - 1``) but leaves ``("next", "done" / "terminated" /
"truncated")`` at step t. A window that reaches a terminal state within n steps then has
``terminated = False`` with the terminal observation as its next observation, so the
TD target bootstraps from a state whose value must be zero.

``TerminalAwareMultiStep`` gathers the done keys from the same step as the observation.
It is isolated here so it can be dropped once upstream ships the fix: see
``tests/test_multistep.py``, which fails on the stock transform.
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from torchrl.envs.transforms import MultiStepTransform


class TerminalAwareMultiStep(MultiStepTransform):
    """``MultiStepTransform`` with terminal-aware done keys.

    ``flatten=True`` also flattens the emitted ``[N, T]`` window to ``[N * T]`` so that a
    one-dimensional storage holds transitions, not trajectories.
    """

    def __init__(self, n_steps: int, gamma: float, *, flatten: bool = False, **kwargs):
        super().__init__(n_steps, gamma, **kwargs)
        self.flatten = flatten
        self._last_total = None

    def _inv_call(self, tensordict: TensorDictBase) -> TensorDictBase | None:
        out = super()._inv_call(tensordict)  # buffers the last n steps, returns the earlier ones
        if out is None:
            return None
        out = self._shift_done_keys(out)
        return out.reshape(-1) if self.flatten else out

    def _shift_done_keys(self, out: TensorDictBase) -> TensorDictBase:
        # the window super() used: its buffer of the previous n steps, then the new data
        t_out = out.shape[-1]
        full = self._last_total
        offsets = out.get("steps_to_next_obs") - 1  # [..., T_out, 1]
        time_dim = out.ndim - 1
        idx = torch.arange(t_out, device=offsets.device).expand(out.shape) + offsets.reshape(out.shape)
        nxt = full.get("next")
        for key in self.done_keys:
            src = nxt.get(key, None)
            if src is None:
                continue
            gather_idx = idx.reshape(*idx.shape, *([1] * (src.ndim - idx.ndim))).expand(
                *idx.shape, *src.shape[idx.ndim :]
            )
            out.set(("next", key), torch.gather(src, time_dim, gather_idx))
        return out

    def _append_tensordict(self, data):
        total = super()._append_tensordict(data)
        self._last_total = total
        return total
