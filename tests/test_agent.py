import pytest
import torch

from uav_tl.agent import AgentConfig, DDQNAgent, DuelingQNetwork
from uav_tl.env import move_spec


def test_dueling_head_centres_the_advantage():
    torch.manual_seed(0)
    net = DuelingQNetwork(8, 4, (16,))
    obs = torch.randn(5, 8)
    q = net(obs)
    z = net.trunk(obs)
    # Q - V has zero mean over actions: V is the mean of Q
    torch.testing.assert_close(q.mean(-1, keepdim=True), net.value(z))
    assert net.signature() == {"obs_dim": 8, "hidden": [16], "n_actions": 4}


def test_epsilon_follows_the_papers_schedule():
    agent = DDQNAgent(AgentConfig(eps_init=1.0, eps_decay=0.998, eps_min=0.05), 8, move_spec())
    assert agent.set_epsilon_for(0) == 1.0
    assert agent.set_epsilon_for(100) == pytest.approx(0.998**100)
    assert agent.set_epsilon_for(10_000) == 0.05
    assert agent.set_epsilon_for(0, eps_init=0.5) == 0.5  # transfer starts at 0.5
    assert agent.epsilon == 0.5


def test_hard_target_update_every_k_episodes():
    agent = DDQNAgent(AgentConfig(target_update="hard", hard_update_episodes=5, hidden=[8]), 8, move_spec())
    online, target = agent.loss.value_network_params, agent.loss.target_value_network_params
    with torch.no_grad():
        for p in online.values(True, True):
            p.add_(1.0)
    first = lambda td: next(iter(td.values(True, True))).clone()  # noqa: E731
    before = first(target)
    agent.on_episodes(4)
    assert torch.equal(first(target), before)  # not yet
    agent.on_episodes(5)
    assert torch.equal(first(target), first(online))


def test_unknown_target_update_is_refused():
    with pytest.raises(ValueError, match="agent.target_update='polyak' is not one of soft, hard"):
        DDQNAgent(AgentConfig(target_update="polyak"), 8, move_spec())
