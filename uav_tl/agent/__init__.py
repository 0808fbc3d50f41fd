"""The learner: what uav-tl asks of one (:class:`Agent`), its registry and the dueling double DQN.

Registries: :data:`AGENTS` (``agent.algorithm``) and :data:`NETWORKS` (``agent.network``).
"""

from uav_tl.agent.ddqn import AgentConfig, DDQNAgent, NetworkMismatch
from uav_tl.agent.interface import AGENTS, Agent, make_agent, network_signature_for, observation_layout
from uav_tl.agent.multistep import TerminalAwareMultiStep
from uav_tl.agent.network import (
    NETWORKS,
    DuelingQ,
    DuelingQNetwork,
    PatchCnnQNetwork,
    SignatureError,
    build_network,
    canonical_signature,
    describe_signature,
)

AGENTS.register("ddqn", DDQNAgent)

__all__ = [
    "AGENTS",
    "NETWORKS",
    "Agent",
    "AgentConfig",
    "DDQNAgent",
    "DuelingQ",
    "DuelingQNetwork",
    "NetworkMismatch",
    "PatchCnnQNetwork",
    "SignatureError",
    "TerminalAwareMultiStep",
    "build_network",
    "canonical_signature",
    "describe_signature",
    "make_agent",
    "network_signature_for",
    "observation_layout",
]
