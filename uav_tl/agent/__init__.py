"""The learner: what uav-tl asks of one (:class:`Agent`), its registry and the dueling double DQN.

Registries: :data:`AGENTS` (``agent.algorithm``) and :data:`NETWORKS` (``agent.network``), with the
typed config in :mod:`uav_tl.agent.config`. Names load on first use (:mod:`uav_tl.lazy`): the
config and the registries are read without torch.
"""

from uav_tl.lazy import lazy_exports

__getattr__, __dir__, __all__ = lazy_exports(
    __name__,
    {
        "uav_tl.agent.config": ["AGENTS", "NETWORKS", "AgentConfig"],
        "uav_tl.agent.ddqn": ["DDQNAgent", "NetworkMismatch"],
        "uav_tl.agent.interface": ["Agent", "Diverged", "make_agent", "network_signature_for", "observation_layout"],
        "uav_tl.agent.multistep": ["TerminalAwareMultiStep"],
        "uav_tl.agent.network": [
            "DuelingQ",
            "DuelingQNetwork",
            "PatchCnnQNetwork",
            "SignatureError",
            "ValueIterationQNetwork",
            "build_network",
            "canonical_signature",
            "crop_planner",
            "describe_signature",
        ],
    },
)
