"""The learner's typed config (``agent.*``): :class:`AgentConfig`, and the registries its names are
looked up in: :data:`AGENTS` (``agent.algorithm``) and :data:`NETWORKS` (``agent.network``).

The built-in entries are listed here by ``"module:attribute"``, imported when first used, so the
command line reads its schema without torch. An extension registers its own the same way, or with
the object itself (``NETWORKS.register("tiny", TinyQ)``; ``docs/extending.md``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, List

from uav_tl.ranges import bounded
from uav_tl.registry import Registry

if TYPE_CHECKING:
    from uav_tl.agent.network import DuelingQ

# agent.algorithm -> a class implementing uav_tl.agent.Agent. Trait learns="map": a learner of one
# city's map (its model is not its policy; it explores by planning on what it has not measured)
AGENTS: Registry = Registry(
    "agent algorithm",
    {"ddqn": "uav_tl.agent.ddqn:DDQNAgent", "mapping": "uav_tl.agent.mapping:MappingAgent"},
    traits={"mapping": {"learns": "map"}},
)
# agent.network -> a DuelingQ subclass (uav_tl.agent.network), or (trait q_network=False) another model a
# library entry can hold: the mapping learner's model of where the prior errs, what it stores and transfers
NETWORKS: Registry[type[DuelingQ]] = Registry(
    "network",
    {
        "mlp": "uav_tl.agent.network:DuelingQNetwork",
        "cnn": "uav_tl.agent.network:PatchCnnQNetwork",
        "vin": "uav_tl.agent.network:ValueIterationQNetwork",
        "twin_correction": "uav_tl.agent.correction:TwinCorrection",
    },
    traits={"twin_correction": {"q_network": False}},
)


def learns_maps(algorithm: str) -> bool:
    """Whether ``agent.algorithm`` learns the maps it flies from the UAV's measurements (its
    registry trait ``learns="map"``): it is built with the maps it is shown, and what it stores and
    transfers is not a Q-network."""
    return algorithm in AGENTS and AGENTS.traits(algorithm).get("learns") == "map"


@dataclass
class AgentConfig:
    algorithm: str = bounded("ddqn", choices=AGENTS)  # the learner (uav_tl.agent.AGENTS)
    network: str = bounded("mlp", choices=NETWORKS)  # its Q-network: mlp | cnn (obs_mode=patch or crop) | vin (crop)
    hidden: List[int] = bounded(factory=lambda: [128, 128], ge=1)  # fully connected layers (cnn: after the convs)
    channels: List[int] = bounded(factory=lambda: [16, 32], ge=1)  # cnn: 3 x 3 convolutions over the map patch
    # vin: Bellman updates over the crop per forward pass (a route of up to this many moves is planned
    # exactly; 2 x the crop's side covers any route inside it)
    plan_iterations: int = bounded(30, ge=1)
    lr: float = bounded(3e-4, gt=0)  # the paper: 1e-3 (docs/task.md, "The learner")
    gamma: float = bounded(
        0.995, gt=0, le=1
    )  # 0.99 makes hovering in a clear cell beat long routes through outage (docs/task.md, "The objective")
    n_steps: int = bounded(
        10, ge=1
    )  # multi-step return length (1 = one-step TD); the paper uses 30 (benchmarks/converge.py)
    buffer_size: int = bounded(100_000, ge=1)
    # transitions in the buffer before the first update; the first update also waits for one batch,
    # so learning starts at max(learning_starts, batch_size) transitions (0: as soon as a batch fits)
    learning_starts: int = bounded(5_000, ge=0)
    batch_size: int = bounded(128, ge=1)  # the paper: 32 (docs/task.md, "The learner")
    alpha: float = bounded(0.6, ge=0)  # prioritisation exponent
    beta: float = bounded(0.4, ge=0, le=1)  # importance-sampling exponent
    loss: str = bounded("l2", choices=("l2", "smooth_l1", "l1"))  # l2 | smooth_l1 | l1
    grad_clip: float = bounded(10.0, ge=0)  # 0: no clipping
    target_update: str = bounded("soft", choices=("soft", "hard"))  # soft | hard
    tau: float = bounded(0.01, gt=0, le=1)  # soft update rate per gradient step
    hard_update_episodes: int = bounded(5, ge=1)  # hard update period, in finished episodes
    eps_init: float = bounded(1.0, ge=0, le=1)
    eps_decay: float = bounded(0.998, gt=0, le=1)  # per finished episode
    eps_min: float = bounded(0.05, ge=0, le=1)
    # gradient steps per prioritized-buffer sample (K). The buffer is sampled once for
    # K * batch_size transitions, with the priorities of that moment; each of the next K
    # update() calls takes the next batch_size of them, and the new td_errors of all the
    # batches used are written back in one priority update after the K-th step (or earlier,
    # at store() / state_dict()). K = 1 is the textbook per-step sample-and-update; with
    # K > 1 a group is drawn from priorities up to K - 1 steps old. Every gradient step is
    # still one DDQN step on batch_size transitions with PER weights and a soft target update.
    updates_per_sample: int = bounded(8, ge=1)
    # The greedy policy that is evaluated, stored and served: an exponential moving average of
    # the online network's weights (rate per gradient step; 0 = the online network itself).
    # The online network still acts (with epsilon) and learns; averaging its recent iterates
    # removes the evaluation-to-evaluation flips of a greedy policy whose action values are
    # near ties (benchmarks/converge.py, variant "no_average").
    policy_average: float = bounded(0.003, ge=0, lt=1)
    # torch.compile the loss (forward and, through AOTAutograd, backward) with this backend: the
    # batch goes in as plain tensors, DQNLoss runs inside the compiled region, so the per-call
    # tensordict and TorchRL bookkeeping is traced away. "none": DQNLoss on the batch eagerly.
    # The same maths; compiled kernels may round differently from eager ones. Compiling costs
    # about 15-60 s on the first update (2 CPU cores) and again when trainable parameters change
    # (fine-tuning's trunk freeze): benchmarks/update_throughput.py measures both.
    compile_loss: str = bounded("none", choices=("none", "eager", "aot_eager", "inductor"))
    # mapping (agent.algorithm=mapping, uav_tl.agent.mapping): a cell it has not measured is priced as
    # the prior corrected by the residuals (truth - prior) of the measured cells around it, a Gaussian
    # of this length (0: no correction) ...
    map_length_m: float = bounded(50.0, ge=0)
    # ... made optimistic by this psi, which fades as measurements near the cell accumulate, so that a
    # route the prior prices too dearly still gets flown and measured (docs/twin.md, "Learners")
    map_optimism: float = bounded(0.3, ge=0, le=1)
    map_shrink: float = bounded(0.5, gt=0)  # measurements near a cell (in Gaussian weight) for half trust
    # the correction model it stores (uav_tl.agent.correction): ridge regression on the measured cells,
    # shrunk by this toward the model the run started from (a transferred one, or no correction)
    map_ridge: float = bounded(0.01, gt=0)
    # refit that model on the measured cells after every rollout and plan the unmeasured on the prior it
    # corrects (false: keep the model the run started from, none or a transferred one, and only store a fit)
    map_refit: bool = True

    def world_errors(self, measurements: int) -> list[str]:
        """What this learner cannot do in the world asked of it (checked before anything is built)."""
        if not learns_maps(self.algorithm):
            if self.network in NETWORKS and NETWORKS.traits(self.network).get("q_network") is False:
                return [
                    f"agent.network={self.network} is the mapping learner's model of where the prior errs, "
                    f"not a Q-network: use it with agent=mapping, or a Q-network with agent.algorithm={self.algorithm}"
                ]
            return []
        if measurements < 1:
            return [
                f"agent.algorithm={self.algorithm} learns the map from the UAV's measurements: "
                "set env.measurements >= 1 (env=twin measures 4)"
            ]
        return []

    def range_errors(self) -> list[str]:
        """What fits the ranges setting by setting but never lets the agent learn: a batch or a
        learning start larger than the replay buffer, which never holds that many transitions
        (the run trained with 0 updates and said nothing). ``batch_size > learning_starts`` is
        fine: the first update waits for a full batch."""
        return [
            f"{key}={getattr(self, key)} is larger than the replay buffer (buffer_size={self.buffer_size}), which "
            f"never holds that many transitions: no update would ever be taken (raise agent.buffer_size or lower "
            f"agent.{key})"
            for key in ("batch_size", "learning_starts")
            if getattr(self, key) > self.buffer_size
        ]


def mapping_agent() -> AgentConfig:
    """``agent=mapping``: the model-based per-city learner (:mod:`uav_tl.agent.mapping`), whose
    flights measure what its estimate gets wrong, with a few random moves (5 %) on top."""
    return AgentConfig(algorithm="mapping", eps_init=0.05, eps_decay=1.0, eps_min=0.05)
