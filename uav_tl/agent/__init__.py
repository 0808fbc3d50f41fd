"""The learner: a dueling double DQN with multi-step returns and prioritized replay."""

from uav_tl.agent.ddqn import AgentConfig, DDQNAgent, NetworkMismatch
from uav_tl.agent.multistep import TerminalAwareMultiStep
from uav_tl.agent.network import DuelingQNetwork

__all__ = ["AgentConfig", "DDQNAgent", "NetworkMismatch", "DuelingQNetwork", "TerminalAwareMultiStep"]
