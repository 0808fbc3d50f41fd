"""Canaries for the TorchRL private attributes that exact resume rests on (docs/limits.md, "TorchRL
private attributes"): one test per attribute, each failing with a message that names it, so that a
torchrl upgrade which renames or reshapes one says which, instead of a resume that silently differs.

torchrl 0.14.1's own state dicts cover the loss, the optimiser, the storage and the sampler's
settings; what they leave out, uav-tl saves by hand through these attributes:

- ``Collector._carrier``: the collector's current step of every UAV (read and replaced);
- ``ReplayBuffer._sampler``: the prioritized sampler, whose segment-tree types rebuild the trees;
- ``PrioritizedSampler._sum_tree`` / ``_min_tree``: compiled objects, saved as their leaves;
- ``MultiStepTransform._buffer``: the last n steps of each UAV, the open n-step windows;
- ``MultiStepTransform._inv_call`` / ``_append_tensordict``: overridden for the terminal-aware fix.
"""

import numpy as np
import pytest
import torch
from conftest import make_map
from tensordict import TensorDictBase
from torchrl.collectors import Collector
from torchrl.data import PrioritizedSampler
from torchrl.envs.transforms import MultiStepTransform

from uav_tl.agent import AgentConfig, TerminalAwareMultiStep, make_agent
from uav_tl.env import Area, UAVWorld, WorldConfig

N_STEPS = 3


@pytest.fixture(scope="module")
def run():
    """A tiny world, an n-step prioritized agent and its collector, after two collections."""
    env_cfg = WorldConfig(obs_mode="relative")
    env = UAVWorld(make_map(np.zeros((20, 20))), env_cfg, Area(10, 10, 20, 20), Area(70, 70, 20, 20), num_envs=4)
    agent = make_agent(
        AgentConfig(hidden=[8], n_steps=N_STEPS, buffer_size=256, learning_starts=32),
        env_cfg,
        env.action_spec_unbatched,
    )
    collector = Collector(
        env, agent.policy, frames_per_batch=16, total_frames=-1, auto_register_policy_transforms=False
    )
    batches = iter(collector)
    for _ in range(2):
        agent.store(next(batches))
    yield env, agent, collector, batches
    collector.shutdown()


def canary(ok: bool, name: str, what: str) -> None:
    assert ok, (
        f"torchrl changed {name}, which uav-tl's exact resume uses ({what}); see docs/limits.md, "
        "'TorchRL private attributes'"
    )


def test_collector_carrier(run):
    env, _, collector, batches = run
    carrier = getattr(collector, "_carrier", None)
    canary(isinstance(carrier, TensorDictBase), "Collector._carrier", "the UAVs' current step, saved and put back")
    canary(carrier.batch_size == env.batch_size, "Collector._carrier", "its batch size is the world's")
    # replacing it is how a resume puts the UAVs back: the next batch must start from what was set
    replaced = carrier.clone()
    replaced["observation"] = torch.full_like(replaced["observation"], 0.123)
    collector._carrier = replaced
    first = next(batches)[:, 0]["observation"]
    canary(bool((first == 0.123).all()), "Collector._carrier", "the next collection starts from the carrier set")


def test_replay_buffer_sampler(run):
    _, agent, _, _ = run
    sampler = getattr(agent.buffer, "_sampler", None)
    canary(isinstance(sampler, PrioritizedSampler), "ReplayBuffer._sampler", "the prioritized sampler")
    canary("_sampler" in agent.buffer.state_dict(), "ReplayBuffer._sampler", "the key of the buffer's state dict")


@pytest.mark.parametrize("tree", ["_sum_tree", "_min_tree"])
def test_prioritized_sampler_trees(run, tree):
    _, agent, _, _ = run
    name = f"PrioritizedSampler.{tree}"
    saved = agent.buffer.state_dict()["_sampler"]
    canary(tree in saved, name, "a key of the sampler's state dict")
    obj = getattr(agent.buffer._sampler, tree, None)
    canary(
        all(hasattr(obj, a) for a in ("at", "update", "capacity", "size")),
        name,
        "a segment tree read as its leaves (at, capacity, size) and rebuilt from them (update)",
    )
    canary(type(obj)(int(obj.size)).capacity == obj.capacity, name, "its type rebuilds a tree of the same capacity")


def test_multistep_buffer(run):
    _, agent, _, _ = run
    window = getattr(agent._n_step, "_buffer", None)
    canary(isinstance(window, TensorDictBase), "MultiStepTransform._buffer", "the open n-step windows, saved")
    canary(window.shape[-1] == N_STEPS, "MultiStepTransform._buffer", f"the last n = {N_STEPS} steps of each UAV")


@pytest.mark.parametrize("method", ["_inv_call", "_append_tensordict"])
def test_multistep_methods_the_fix_overrides(method):
    """The terminal-aware fix overrides both; each must still be a method that the stock transform
    calls on ``extend``, else the fix would silently stop running."""
    name = f"MultiStepTransform.{method}"
    canary(callable(vars(MultiStepTransform).get(method)), name, "overridden by TerminalAwareMultiStep")
    calls = []

    class Spy(TerminalAwareMultiStep):
        pass

    original = getattr(TerminalAwareMultiStep, method)
    setattr(Spy, method, lambda self, *a, **k: calls.append(method) or original(self, *a, **k))
    env_cfg = WorldConfig(obs_mode="relative")
    env = UAVWorld(make_map(np.zeros((20, 20))), env_cfg, Area(10, 10, 20, 20), Area(70, 70, 20, 20), num_envs=2)
    transform = Spy(N_STEPS, 0.99, flatten=True)
    rollout = env.rollout(6, break_when_any_done=False)
    transform.inv(rollout.select("observation", "action", "next"))
    canary(bool(calls), name, "called by the transform's inv (what a replay buffer's extend runs)")
