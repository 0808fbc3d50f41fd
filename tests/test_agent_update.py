"""DDQNAgent.update: grouped prioritized sampling, priority write-back, soft target update, Adam kernel."""

import copy
import io

import numpy as np
import pytest
import torch
from tensordict import TensorDict

from uav_tl.agent import AgentConfig, DDQNAgent
from uav_tl.env import move_spec

N_ENVS, T, OBS = 8, 24, 8


def rollout(seed: int = 0) -> TensorDict:
    """A synthetic [N, T] rollout with the keys the collector produces; a few episodes end."""
    g = torch.Generator().manual_seed(seed)
    obs = torch.randn(N_ENVS, T, OBS, generator=g)
    end = torch.rand(N_ENVS, T, 1, generator=g) < 0.05
    return TensorDict(
        {
            "observation": obs,
            "action": torch.randint(4, (N_ENVS, T), generator=g),
            "next": {
                "observation": obs + 0.1 * torch.randn(N_ENVS, T, OBS, generator=g),
                "reward": torch.randn(N_ENVS, T, 1, generator=g),
                "done": end.clone(),
                "terminated": end.clone(),
                "truncated": torch.zeros_like(end),
            },
        },
        batch_size=[N_ENVS, T],
    )


def make_agent(**kw) -> DDQNAgent:
    torch.manual_seed(0)
    cfg = AgentConfig(
        **{"hidden": [32, 32], "n_steps": 3, "buffer_size": 1000, "learning_starts": 0, "batch_size": 8, **kw}
    )
    agent = DDQNAgent(cfg, OBS, move_spec())
    agent.store(rollout(0))
    agent.store(rollout(1))
    return agent


def tree_priority(agent: DDQNAgent, index: torch.Tensor) -> torch.Tensor:
    return torch.as_tensor(agent.buffer._sampler._sum_tree[index]).clone()


class Counting:
    """Wraps buffer.sample / update_tensordict_priority and counts the calls and rows."""

    def __init__(self, agent: DDQNAgent):
        self.samples, self.priority_rows = [], []
        buf = agent.buffer
        sample, update = buf.sample, buf.update_tensordict_priority

        def counted_sample(*a, **k):
            out = sample(*a, **k)
            self.samples.append(out.shape[0])
            return out

        def counted_update(data):
            self.priority_rows.append(data.shape[0])
            return update(data)

        buf.sample, buf.update_tensordict_priority = counted_sample, counted_update


def adam_steps(agent: DDQNAgent) -> int:
    return int(next(iter(agent.optimizer.state.values()))["step"])


@pytest.mark.parametrize("k", [1, 4])
def test_group_sampling_counts(k):
    agent = make_agent(updates_per_sample=k)
    calls = Counting(agent)
    for _ in range(3 * k):
        agent.update()
    b = agent.cfg.batch_size
    assert calls.samples == [k * b] * 3  # one prioritized sample per k gradient steps
    assert calls.priority_rows == [k * b] * 3  # one priority write-back per group, all its rows
    assert adam_steps(agent) == 3 * k  # one optimizer step per update()


def test_partial_group_is_flushed_on_store_and_unused_rows_are_left_alone():
    agent = make_agent(updates_per_sample=4)
    calls = Counting(agent)
    agent.update()
    group = agent._group
    index = group["index"]
    before = tree_priority(agent, index)
    agent.update()  # 2 of 4 batches used
    agent.store(rollout(2))  # new data: the used rows go back, the rest of the group is dropped
    b = agent.cfg.batch_size
    assert calls.priority_rows == [2 * b]
    after = tree_priority(agent, index)
    s = agent.buffer._sampler
    expected = (group["td_error"][: 2 * b].squeeze(-1) + s._eps) ** s._alpha
    used_once = torch.tensor(
        [(index[: 2 * b] == i).sum() == 1 and (index[2 * b :] == i).sum() == 0 for i in index[: 2 * b]]
    )
    torch.testing.assert_close(after[: 2 * b][used_once], expected[used_once])
    unused_only = torch.tensor([(index[: 2 * b] == i).sum() == 0 for i in index[2 * b :]])
    torch.testing.assert_close(after[2 * b :][unused_only], before[2 * b :][unused_only])  # not zeroed
    agent.update()  # a fresh group
    assert calls.samples == [4 * b, 4 * b]


def test_priorities_change_and_follow_the_new_td_error():
    agent = make_agent(updates_per_sample=2)
    agent.update()
    group = agent._group
    index = group["index"]
    before = tree_priority(agent, index)
    agent.update()  # end of the group: write-back
    assert agent._group is None
    after = tree_priority(agent, index)
    assert not torch.allclose(before, after)
    td = group["td_error"].squeeze(-1)
    assert (td > 0).all()  # every row of the group got its td_error from the loss
    last = {int(i): n for n, i in enumerate(index)}  # a duplicate keeps its latest td_error
    rows = torch.tensor(sorted(last.values()))
    s = agent.buffer._sampler
    torch.testing.assert_close(after[rows], (td[rows] + s._eps) ** s._alpha)


def test_selected_batch_gives_the_loss_of_the_full_sample():
    agent = make_agent(updates_per_sample=1)
    full = agent.buffer.sample()
    view = full.select(*agent._loss_keys, strict=False).clone()
    a = agent.loss(full)["loss"]
    b = agent.loss(view)["loss"]
    torch.testing.assert_close(a, b)
    torch.testing.assert_close(full["td_error"], view["td_error"])


def test_loss_decreases_on_a_fixed_batch():
    agent = make_agent(updates_per_sample=4, lr=3e-3)
    fixed = agent.buffer.sample()
    agent.buffer.sample = lambda *a, **k: fixed.clone()
    first = [agent.update() for _ in range(4)]
    for _ in range(150):
        agent.update()
    last = [agent.update() for _ in range(4)]
    assert sum(last) < 0.5 * sum(first)


def test_soft_update_moves_the_target_by_tau():
    agent = make_agent(updates_per_sample=2, tau=0.05)
    agent.update()
    src, tgt = agent.loss.value_network_params, agent.loss.target_value_network_params
    target_before = tgt.clone()
    agent.update()
    tau = agent.cfg.tau
    for key, t_after in tgt.items(True, True):
        t0, online = target_before.get(key), src.get(key).detach()
        torch.testing.assert_close(t_after, t0 + tau * (online - t0))
        assert not torch.equal(t_after, t0)


def test_foreach_soft_update_equals_softupdate_step():
    agent = make_agent()
    with torch.no_grad():
        for p in agent.loss.value_network_params.values(True, True):
            p.add_(torch.randn_like(p))
    tgt = agent.loss.target_value_network_params
    start = tgt.clone()
    agent._soft_update()
    ours = tgt.clone()
    tgt.update_(start)
    agent.target_updater.step()  # TorchRL's own
    for key, value in tgt.items(True, True):
        torch.testing.assert_close(ours.get(key), value, rtol=0, atol=1e-7)


def test_fused_adam_step_matches_the_default_kernel():
    agent = make_agent()
    net = agent.net
    ref = copy.deepcopy(net)
    ref_opt = torch.optim.Adam(ref.parameters(), lr=agent.cfg.lr, foreach=False)
    for _ in range(3):
        for p, q in zip(net.parameters(), ref.parameters()):
            g = torch.randn_like(p)
            p.grad, q.grad = g.clone(), g.clone()
        agent.optimizer.step()
        ref_opt.step()
    for p, q in zip(net.parameters(), ref.parameters()):
        torch.testing.assert_close(p, q)


def test_checkpoint_round_trip_keeps_the_fast_kernel_and_the_current_sample():
    agent = make_agent(updates_per_sample=4)
    agent.update()  # one batch of a group of four used: three left, priorities not yet written
    buf = io.BytesIO()
    torch.save(agent.state_dict(), buf)  # through a file, as a checkpoint (nothing shared with agent)
    state = torch.load(io.BytesIO(buf.getvalue()), weights_only=True)
    state["optimizer"]["param_groups"][0]["fused"] = None  # as saved by the per-tensor Adam
    other = make_agent(updates_per_sample=4)
    other.update()
    other.load_state_dict(state)
    assert other.optimizer.param_groups[0]["fused"] is True
    assert other._used == 1 and len(other._batches) == 3
    rng = torch.get_rng_state(), np.random.get_state()  # the prioritized sampler draws from numpy's
    for _ in range(5):  # the rest of the saved group, then a new one
        agent.update()
    torch.set_rng_state(rng[0])
    np.random.set_state(rng[1])
    for _ in range(5):
        other.update()
    assert adam_steps(other) == 1 + 5
    for p, q in zip(agent.net.parameters(), other.net.parameters()):
        assert torch.equal(p, q)  # the loaded agent goes on exactly as the saved one did


def test_state_dict_has_no_side_effects():
    agent = make_agent(updates_per_sample=4)
    calls = Counting(agent)
    agent.update()
    agent.state_dict()
    assert calls.priority_rows == []  # the group's priorities are written when it is used up, as without it
    assert agent._group is not None and len(agent._batches) == 3


def test_updates_per_sample_must_be_positive():
    with pytest.raises(ValueError, match="updates_per_sample"):
        DDQNAgent(AgentConfig(updates_per_sample=0), OBS, move_spec())


def test_policy_average_is_the_greedy_stored_and_resumed_policy():
    agent = make_agent(policy_average=0.1)
    online = lambda: {k: v.detach().clone() for k, v in agent.net.state_dict().items()}  # noqa: E731
    expected = online()
    for _ in range(5):
        agent.update()
        expected = {k: v + 0.1 * (agent.net.state_dict()[k] - v) for k, v in expected.items()}
    got = agent.network_weights()
    assert all(torch.allclose(got[k], expected[k], atol=1e-6) for k in expected)
    assert any(not torch.equal(got[k], v) for k, v in online().items())  # it lags the online network
    obs = TensorDict({"observation": torch.randn(16, OBS)}, batch_size=[16])
    q = agent.greedy_actor(obs.clone())["action_value"]
    assert torch.allclose(q, agent.average_net(obs["observation"])) and agent.greedy_actor is not agent.actor

    state = copy.deepcopy(agent.state_dict())  # a checkpoint restores the average too
    other = make_agent(policy_average=0.1)
    other.load_state_dict(state)
    assert all(torch.equal(other.network_weights()[k], v) for k, v in got.items())

    agent.load_network(online())  # transferred weights start the online, target and average networks
    assert all(torch.equal(agent.network_weights()[k], v) for k, v in online().items())
    plain = make_agent(policy_average=0.0)
    assert plain.average_net is None and plain.greedy_actor is plain.actor
    with pytest.raises(ValueError, match=r"agent.policy_average=1.0 is outside its range \[0, 1\)"):
        make_agent(policy_average=1.0)


def test_replay_state_is_plain_tensors_and_restores_the_priorities_exactly(tmp_path):
    """The agent's state (replay buffer included) saves and loads with weights_only=True, and the
    prioritized sampler's trees come back with the same leaves and totals."""
    import numpy as np

    agent = make_agent(updates_per_sample=4)
    for _ in range(3):
        agent.update()
    path = tmp_path / "agent.pt"
    torch.save(agent.state_dict(), path)
    state = torch.load(path, weights_only=True)
    other = make_agent(updates_per_sample=4)
    other.load_state_dict(state)
    for key in ("_sum_tree", "_min_tree"):
        a, b = getattr(agent.buffer._sampler, key), getattr(other.buffer._sampler, key)
        assert a is not b and a.capacity == b.capacity
        idx = np.arange(a.capacity)
        assert np.array_equal(a.at(idx), b.at(idx))
        assert a.query(0, a.capacity) == b.query(0, b.capacity)


def test_compiled_loss_is_the_eager_update_and_survives_checkpoints():
    """agent.compile_loss: the same gradient steps, priorities and checkpoints as the eager loss
    (the "eager" backend here: one compile, no C++ toolchain; the benchmark times "inductor")."""
    eager, compiled = make_agent(updates_per_sample=4), make_agent(updates_per_sample=4, compile_loss="eager")

    def lockstep(a, b, steps):
        rng = torch.get_rng_state(), np.random.get_state()
        la = [a.update() for _ in range(steps)]
        torch.set_rng_state(rng[0])
        np.random.set_state(rng[1])
        assert [b.update() for _ in range(steps)] == la
        for p, q in zip(a.net.parameters(), b.net.parameters()):
            assert torch.equal(p, q)
        idx = np.arange(a.buffer._sampler._sum_tree.capacity)
        assert np.array_equal(a.buffer._sampler._sum_tree.at(idx), b.buffer._sampler._sum_tree.at(idx))

    lockstep(eager, compiled, 5)  # a group and one batch of the next: td_errors written back by both
    buf = io.BytesIO()
    torch.save(compiled.state_dict(), buf)
    state = lambda: torch.load(io.BytesIO(buf.getvalue()), weights_only=True)  # noqa: E731
    resumed = make_agent(updates_per_sample=4)
    resumed.load_state_dict(state())
    rng = torch.get_rng_state(), np.random.get_state()
    lockstep(resumed, compiled, 6)  # a compiled run resumes exactly, here without compiling
    torch.set_rng_state(rng[0])
    np.random.set_state(rng[1])
    compiled.load_state_dict(state())  # and an agent that has compiled loads a checkpoint
    again = make_agent(updates_per_sample=4)
    again.load_state_dict(state())
    lockstep(again, compiled, 6)
    assert compiled._compiled_loss is not None and resumed._compiled_loss is None
