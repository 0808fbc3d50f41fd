"""The n-step transform must not bootstrap across a terminal state (torchrl 0.14.1 defect)."""

import pytest
import torch
from tensordict import TensorDict
from torchrl.envs.transforms import MultiStepTransform

from uav_tl.agent import TerminalAwareMultiStep

GAMMA = 0.9


def rollout(T=12, end_at=4, truncated=False):
    """One env, T steps; the episode ends at step ``end_at`` (terminal, or a truncation)."""
    obs = torch.arange(T, dtype=torch.float32).unsqueeze(-1)
    end = torch.zeros(T, 1, dtype=torch.bool)
    end[end_at] = True
    return TensorDict(
        {
            "observation": obs,
            "action": torch.zeros(T, dtype=torch.int64),
            "next": {
                "observation": obs + 1,
                "reward": torch.ones(T, 1),
                "done": end.clone(),
                "terminated": end.clone() if not truncated else torch.zeros_like(end),
                "truncated": end.clone() if truncated else torch.zeros_like(end),
            },
        },
        batch_size=[T],
    ).unsqueeze(0)  # [N=1, T]


TRANSFORMS = [
    pytest.param(MultiStepTransform, marks=pytest.mark.xfail(strict=True, reason="torchrl 0.14.1 defect")),
    TerminalAwareMultiStep,
]


@pytest.mark.parametrize("cls", TRANSFORMS)
def test_window_crossing_a_terminal_state_is_terminal(cls):
    n = 6
    out = cls(n, GAMMA).inv(rollout())
    t = 1  # the window 1..6 ends at the terminal step 4
    assert out["steps_to_next_obs"][0, t].item() == 4
    assert out["next", "observation"][0, t].item() == 5.0  # the terminal observation
    assert out["next", "reward"][0, t].item() == pytest.approx(sum(GAMMA**k for k in range(4)))
    assert out["next", "terminated"][0, t].item(), "would bootstrap from the terminal observation"
    assert out["next", "done"][0, t].item()
    # a window wholly inside the next episode does not inherit the terminal flag
    assert not out["next", "terminated"][0, 5].item()


@pytest.mark.parametrize("cls", TRANSFORMS)
def test_td_target_has_no_bootstrap_after_termination(cls):
    from torchrl.objectives.value import TD0Estimator

    n = 6
    out = cls(n, GAMMA).inv(rollout())
    value = torch.nn.Linear(1, 1)
    torch.nn.init.constant_(value.weight, 0.0)
    torch.nn.init.constant_(value.bias, 100.0)  # V = 100 everywhere: any bootstrap shows
    from tensordict.nn import TensorDictModule

    est = TD0Estimator(gamma=GAMMA, value_network=TensorDictModule(value, ["observation"], ["state_value"]))
    target = est.value_estimate(out[0].clone())
    assert target[1].item() == pytest.approx(sum(GAMMA**k for k in range(4)))


def test_truncation_still_bootstraps():
    out = TerminalAwareMultiStep(6, GAMMA).inv(rollout(truncated=True))
    assert not out["next", "terminated"][0, 1].item()
    assert out["next", "truncated"][0, 1].item()
    assert out["next", "observation"][0, 1].item() == 5.0


def test_flatten_and_carry_over_between_extends():
    tr = TerminalAwareMultiStep(3, GAMMA, flatten=True)
    assert tr.inv(rollout(T=2, end_at=1)) is None  # shorter than the window: held back
    out = tr.inv(rollout(T=12, end_at=4))
    assert out.batch_size == torch.Size([11])  # 14 buffered steps, the last 3 held back
