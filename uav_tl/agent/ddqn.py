"""Dueling double DQN with multi-step returns and prioritized replay, from TorchRL primitives.

Network: :class:`DuelingQNetwork` inside a ``QValueActor``; exploration: ``EGreedyModule``
on the paper's multiplicative schedule (epsilon x decay per finished episode);
loss: ``DQNLoss(double_dqn=True, delay_value=True)``; target network: ``SoftUpdate`` or a
``HardUpdate`` every few episodes; replay: ``TensorDictPrioritizedReplayBuffer`` with the
terminal-aware n-step transform.

Update path (:meth:`DDQNAgent.update`): on a small network the per-call bookkeeping of TorchRL
and tensordict, not the arithmetic, is what an update costs. Three things are done once per
group of gradient steps or per tensor list instead of per call: the prioritized buffer is
sampled for ``updates_per_sample`` batches at once (and their priorities written back in
one call), the soft target update is one ``torch._foreach_lerp_`` over the pairs
``SoftUpdate`` would update, and Adam uses its fused (or foreach) kernel.
With ``agent.compile_loss`` (off by default: compiling costs 15-60 s on 2 cores) the loss
runs as one ``torch.compile`` region fed the batch's plain tensors, which removes the rest of
that bookkeeping (the same DQNLoss inside; the CNN learner then runs at about a plain eager
PyTorch update's rate: 0.9-1.06x, docs/measurements.md).
``benchmarks/update_throughput.py`` measures the result against plain PyTorch.
"""

from __future__ import annotations

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictSequential
from torchrl.data import LazyTensorStorage, TensorDictPrioritizedReplayBuffer, TensorSpec
from torchrl.modules import QValueActor
from torchrl.objectives import DQNLoss, HardUpdate, SoftUpdate

from uav_tl.agent.config import AgentConfig
from uav_tl.agent.exploration import EpsilonSchedule, make_explorer
from uav_tl.agent.interface import Diverged
from uav_tl.agent.multistep import TerminalAwareMultiStep
from uav_tl.agent.network import build_network, describe_signature, signature_for
from uav_tl.ranges import check_ranges

# what a transition in the replay buffer keeps
TRANSITION_KEYS = (
    "observation",
    "action",
    ("next", "observation"),
    ("next", "reward"),
    ("next", "done"),
    ("next", "terminated"),
    ("next", "truncated"),
)


class DDQNAgent(EpsilonSchedule):
    """Owns the networks, the exploration module, the loss, the target updater and the buffer."""

    def __init__(
        self,
        cfg: AgentConfig,
        obs_dim: int,
        action_spec: TensorSpec,
        device: str | torch.device = "cpu",
        patch_size: int = 0,
        env_cfg=None,
    ):
        """``obs_dim``: features per observation; ``patch_size``: side of the map patch at its end
        (``obs_mode=patch``; 0: none), read by networks that see the patch as an image; ``env_cfg``:
        the world's config, for networks that need more of it (``vin``: the crop's spacing)."""
        check_ranges(cfg, "agent.")
        errors = cfg.world_errors(env_cfg.measurements if env_cfg is not None else 0)
        if errors:
            raise ValueError(errors[0])
        self.cfg, self.device = cfg, torch.device(device)
        self.signature = signature_for(cfg.network, cfg, obs_dim, patch_size, action_spec.space.n, env=env_cfg)
        self.net = build_network(self.signature).to(self.device)
        self.actor = QValueActor(self.net, in_keys=["observation"], spec=action_spec)
        # the greedy policy (evaluated, stored, served): the online network or its running average
        self.average_net = None
        self.greedy_actor = self.actor
        if cfg.policy_average > 0:
            self.average_net = build_network(self.signature).to(self.device)
            self.average_net.load_state_dict(self.net.state_dict())
            self.average_net.requires_grad_(False)
            self.greedy_actor = QValueActor(self.average_net, in_keys=["observation"], spec=action_spec)
            # (average, online) tensors for one foreach lerp per step; load_state_dict copies in place
            self._average_pairs = (
                [p.data for p in self.average_net.parameters()],
                [p.data for p in self.net.parameters()],
            )
        self.explorer = make_explorer(cfg, action_spec)
        self.policy = TensorDictSequential(self.actor, self.explorer)
        self.loss = DQNLoss(
            self.actor, loss_function=cfg.loss, delay_value=True, double_dqn=True, action_space=action_spec
        )
        self.loss.make_value_estimator(gamma=cfg.gamma)
        if cfg.target_update == "soft":
            self.target_updater = SoftUpdate(self.loss, tau=cfg.tau)
        else:
            # HardUpdate copies when its call counter (from 0) equals the interval: interval 1 would
            # copy on every other step(); 0 copies on each, and on_episodes() decides when to call it
            self.target_updater = HardUpdate(self.loss, value_network_update_interval=0)
        self.optimizer = torch.optim.Adam(self.loss.parameters(), lr=cfg.lr, **adam_kernel_kwargs(self.device))
        self.buffer = self.make_buffer()
        self._last_hard_update_episode = 0
        self._grad_params = list(self.loss.value_network_params.values(True, True))
        # what the loss reads from a sampled batch (it writes "td_error" back)
        self._loss_keys = (
            *self.loss.in_keys,
            self.loss.value_estimator.tensor_keys.steps_to_next_obs,  # n-step discount gamma ** k
            self.loss.tensor_keys.priority_weight,  # PER importance weights
        )
        self._soft_pairs = None  # (targets, sources, weight), built on first use
        self._compiled_loss = None  # agent.compile_loss: (batch keys, compiled function), built on first use
        self._group = None  # the current sample of K batches (holds "index" and "td_error")
        self._batches: list = []  # its batches not used yet, next one last
        self._used = 0  # batches of the group used so far

    def make_buffer(self) -> TensorDictPrioritizedReplayBuffer:
        c = self.cfg
        transform = TerminalAwareMultiStep(c.n_steps, c.gamma, flatten=True) if c.n_steps > 1 else None
        self._n_step = transform  # holds the last n steps of each UAV until their windows are complete
        return TensorDictPrioritizedReplayBuffer(
            alpha=c.alpha,
            beta=c.beta,
            storage=LazyTensorStorage(c.buffer_size, device=self.device),
            batch_size=c.batch_size * c.updates_per_sample,  # one sample() = one group of batches
            priority_key="td_error",
            transform=transform,
        )

    # learning ---------------------------------------------------------------------------
    def store(self, rollout: TensorDictBase) -> None:
        """Add a collected ``[N, T]`` rollout to the replay buffer (n-step windows if n > 1)."""
        self.flush_priorities()  # before new data can overwrite sampled slots
        data = rollout.select(*TRANSITION_KEYS)
        self.buffer.extend(data if self.cfg.n_steps > 1 else data.reshape(-1))

    def learn(self, rollout: TensorDictBase, frames_per_update: int, updates: bool = True) -> list[float]:
        """Store a rollout, then (once the buffer is ready, and unless ``updates`` is False) take
        one gradient step per ``frames_per_update`` collected frames; returns the losses."""
        self.store(rollout)
        if not (updates and self.ready):
            return []
        losses: list[float] = []
        try:
            for _ in range(max(1, rollout.numel() // frames_per_update)):
                losses.append(self.update())
        except Diverged as err:
            err.losses = losses  # the steps taken before it
            raise
        return losses

    @property
    def ready(self) -> bool:
        return len(self.buffer) >= max(self.cfg.learning_starts, self.cfg.batch_size)

    def update(self) -> float:
        """One gradient step on a prioritized batch; returns the loss.

        Double-DQN target from the target network, PER importance weights, L2 (or the
        configured) loss, gradient clipping, Adam, then the soft target update. The batch
        comes from a group of ``updates_per_sample`` batches sampled at once; the new
        td_errors of the group go back to the buffer after its last step.
        """
        batch = self._next_batch()
        if self.cfg.compile_loss == "none":
            loss = self.loss(batch)["loss"]  # writes td_error into the group (see _next_batch)
        else:
            loss = self._loss_compiled(batch)
        if not bool(torch.isfinite(loss.detach()) & torch.isfinite(batch.get("td_error")).all()):
            self._drop_sample()  # its td_errors are never priorities: the sampler's sums would overflow
            raise Diverged(
                f"the loss is {float(loss.detach())} (td-errors not finite) with agent.lr={self.cfg.lr:g}: the "
                "Q-network diverged, so learning stopped before the step"
            )
        self.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        if self.cfg.grad_clip > 0:
            torch.nn.utils.clip_grad_norm_(self._grad_params, self.cfg.grad_clip, foreach=True)
        self.optimizer.step()
        if not self._batches:
            self.flush_priorities()
        if self.cfg.target_update == "soft":
            self._soft_update()
        if self.average_net is not None:
            avg, online = self._average_pairs
            torch._foreach_lerp_(avg, online, self.cfg.policy_average)
        return float(loss.detach())

    def _loss_compiled(self, batch: TensorDictBase) -> torch.Tensor:
        """``self.loss(batch)["loss"]`` through ``torch.compile`` (``agent.compile_loss``).

        The compiled function takes the batch's tensors, not the tensordict: dynamo's guards on
        a tensordict argument cost about a millisecond a call, on plain tensors microseconds. It
        builds the tensordict and runs ``DQNLoss`` inside the compiled region and returns the
        loss and the td_error, which is written into the group's rows as the eager loss does.

        Its guards are those of the tensors (the batch's and the parameters': shapes, dtypes,
        strides) and the global state (grad mode and the like) only, not the Python attributes of
        the loss module it closes over (``keep_portable_guards_unsafe``): the module is fixed once
        the agent is built, and checking its attributes cost 0.5-0.7 ms a call against 0.2 ms for
        what is kept, on a 5 ms CNN update (``benchmarks/update_throughput.py``).
        """
        if self._compiled_loss is None:
            keys = tuple(k for k in batch.keys(True, True) if k != "td_error")
            loss_module = self.loss

            def loss_of(*tensors):
                td = TensorDict({}, batch_size=tensors[0].shape[:1], device=tensors[0].device)
                for key, value in zip(keys, tensors):
                    td.set(key, value)
                return loss_module(td)["loss"], td.get("td_error")

            guards = {"guard_filter_fn": torch.compiler.keep_portable_guards_unsafe}
            compiled = torch.compile(loss_of, backend=self.cfg.compile_loss, dynamic=False, options=guards)
            self._compiled_loss = (keys, compiled)
        keys, fn = self._compiled_loss
        loss, td_error = fn(*(batch.get(k) for k in keys))
        batch.get("td_error").copy_(td_error)
        return loss

    def _next_batch(self) -> TensorDictBase:
        if not self._batches:
            k, b = self.cfg.updates_per_sample, self.cfg.batch_size
            group = self.buffer.sample()  # k * b transitions, with "index" and "priority_weight"
            # The loss sets td_error in place: pre-allocated here, every batch writes its rows
            # of the group's tensor, so one priority update covers the group. The batches hold
            # only what the loss reads (fewer keys: cheaper clone / step_mdp inside the loss).
            group.set("td_error", torch.zeros(k * b, 1, device=group.device))
            view = group.select(*self._loss_keys, "td_error", strict=False)
            self._batches = [view] if k == 1 else list(reversed(view.split(b)))
            self._group, self._used = group, 0
        self._used += 1
        return self._batches.pop()

    def flush_priorities(self) -> None:
        """Write the td_errors of the batches used so far back to the buffer; drop the rest. Only
        finite ones reach the sampler (:meth:`update` stops at the first that is not)."""
        group, used = self._group, self._used
        self._drop_sample()
        if group is None or used == 0:
            return
        rows = used * self.cfg.batch_size
        used_rows = group if rows == group.shape[0] else group[:rows]
        if not bool(torch.isfinite(used_rows.get("td_error")).all()):
            return  # a diverged step's (never the case after update(), which raises first)
        self.buffer.update_tensordict_priority(used_rows)

    def _drop_sample(self) -> None:
        self._group, self._batches, self._used = None, [], 0

    def _soft_update(self) -> None:
        """``SoftUpdate.step()`` as one foreach lerp: target <- target + tau (source - target)."""
        if self._soft_pairs is None:
            src = self.loss.value_network_params
            tgt = self.loss.target_value_network_params
            targets, sources = [], []
            for key, s in src.items(True, True):
                t = tgt.get(key)
                if s.requires_grad and t.data_ptr() != s.data_ptr():  # as SoftUpdate.init_ filters
                    targets.append(t.data)
                    sources.append(s.data)
            self._soft_pairs = (targets, sources, 1 - self.target_updater.eps)
        targets, sources, weight = self._soft_pairs
        torch._foreach_lerp_(targets, sources, weight)

    def on_episodes(self, episodes: int) -> None:
        """Hard target updates every ``hard_update_episodes`` finished episodes."""
        if (
            self.cfg.target_update == "hard"
            and episodes - self._last_hard_update_episode >= self.cfg.hard_update_episodes
        ):
            self.target_updater.step()
            self._last_hard_update_episode = episodes

    # transfer ---------------------------------------------------------------------------
    def load_network(self, weights: dict[str, torch.Tensor], source: str = "source model") -> None:
        """Start from another model's Q-network weights (shapes checked) and reset the target
        network to them: the double-DQN targets then start from the transferred values."""
        detail = misfit(self.net.state_dict(), weights)
        if detail:
            raise NetworkMismatch(
                f"{source} does not fit this run's network {describe_signature(self.signature)} ({detail}); "
                "was it trained with another observation mode or hidden sizes?"
            )
        self.net.load_state_dict(weights)
        if self.average_net is not None:
            self.average_net.load_state_dict(weights)
        self.reset_target()

    def reset_target(self) -> None:
        """Target network := online network."""
        src, tgt = self.loss.value_network_params, self.loss.target_value_network_params
        for key, s in src.items(True, True):
            t = tgt.get(key)
            if t.data_ptr() != s.data_ptr():
                t.data.copy_(s.data)

    def network_signature(self) -> dict:
        """What the Q-network is (kind and sizes): checkpoints, library entries and dispatches carry it."""
        return dict(self.signature)

    def network_weights(self) -> dict[str, torch.Tensor]:
        """The greedy policy's Q-network weights (the running average where there is one)."""
        net = self.net if self.average_net is None else self.average_net
        return {k: v.detach().clone() for k, v in net.state_dict().items()}

    def set_trunk_frozen(self, frozen: bool) -> None:
        """Freeze the shared layers (only the value and advantage heads learn) or unfreeze them."""
        if next(self.net.trunk.parameters()).requires_grad == (not frozen):
            return
        self.net.trunk.requires_grad_(not frozen)
        self._soft_pairs = None  # rebuilt with the trainable set

    def set_lr_scale(self, scale: float) -> None:
        for group in self.optimizer.param_groups:
            group["lr"] = self.cfg.lr * scale

    # persistence ------------------------------------------------------------------------
    def state_dict(self) -> dict:
        """Everything learning depends on, as tensors, numbers and strings, and without side
        effects: saving a checkpoint does not change the run (the batches of the current sample
        not used yet and the n-step transform's open windows are saved, not dropped)."""
        return {
            "network": self.network_signature(),
            "loss": self.loss.state_dict(),
            "optimizer": self.optimizer.state_dict(),
            "epsilon": self.epsilon,
            "last_hard_update_episode": self._last_hard_update_episode,
            "buffer": self._buffer_state(),
            "average": None if self.average_net is None else self.average_net.state_dict(),
            "sample": None if self._group is None else {"group": _plain(self._group), "used": self._used},
            "n_step_window": None
            if self._n_step is None or self._n_step._buffer is None
            else _plain(self._n_step._buffer),
        }

    def _check_saved_networks(self, state: dict) -> None:
        saved = [(self.loss.state_dict(), state["loss"])]
        if self.average_net is not None and state.get("average") is not None:
            saved.append((self.average_net.state_dict(), state["average"]))
        detail = "; ".join(d for own, given in saved if (d := misfit(own, given)))
        if detail:
            raise NetworkMismatch(
                f"the saved Q-networks do not fit this run's network {describe_signature(self.signature)} ({detail})"
            )

    _TREES = ("_sum_tree", "_min_tree")  # the prioritized sampler's segment trees (compiled objects)

    def _buffer_state(self) -> dict:
        """The replay buffer's state as plain tensors and numbers, so that a checkpoint loads with
        ``torch.load(weights_only=True)``: each segment tree is kept as its leaf values (its inner
        nodes follow from them exactly)."""
        state = self.buffer.state_dict()
        sampler = state.get("_sampler")
        if isinstance(sampler, dict):
            for key in self._TREES:
                tree = sampler.get(key)
                if tree is not None and not isinstance(tree, dict):
                    leaves = np.asarray(tree.at(np.arange(tree.capacity)), dtype=np.float32)
                    sampler[key] = {"size": int(tree.size), "leaves": torch.from_numpy(leaves.copy())}
        return state

    def _load_buffer_state(self, state: dict) -> None:
        sampler = state.get("_sampler")
        if isinstance(sampler, dict):
            sampler = dict(sampler)
            for key in self._TREES:
                saved = sampler.get(key)
                if isinstance(saved, dict):
                    tree = type(getattr(self.buffer._sampler, key))(int(saved["size"]))
                    leaves = saved["leaves"].numpy()
                    if tree.capacity != len(leaves):
                        raise ValueError(
                            f"replay buffer state: {key} has {len(leaves)} leaves, this buffer {tree.capacity}"
                        )
                    tree.update(np.arange(tree.capacity), leaves)
                    sampler[key] = tree
            state = {**state, "_sampler": sampler}
        self.buffer.load_state_dict(state)

    def load_state_dict(self, state: dict) -> None:
        """A :meth:`state_dict` back; :class:`NetworkMismatch` (one line, nothing loaded) if its
        Q-networks (online, target, running average) are not this agent's, shape for shape."""
        self._check_saved_networks(state)
        self._group, self._batches, self._used = None, [], 0  # a sample of the old buffer
        self._soft_pairs = None
        self.loss.load_state_dict(state["loss"])
        self.optimizer.load_state_dict(state["optimizer"])
        for group in self.optimizer.param_groups:  # a checkpoint's kernel flags would win otherwise
            group.update(adam_kernel_kwargs(self.device))
        self.explorer.eps.fill_(state["epsilon"])
        self._last_hard_update_episode = state["last_hard_update_episode"]
        if state.get("buffer") is not None:
            self._load_buffer_state(state["buffer"])
        if self.average_net is not None:
            avg = state.get("average")
            self.average_net.load_state_dict(avg if avg is not None else self.net.state_dict())
        if state.get("sample") is not None:
            self._restore_sample(_tensordict(state["sample"]["group"]), int(state["sample"]["used"]))
        if self._n_step is not None:
            window = state.get("n_step_window")
            self._n_step._buffer = None if window is None else _tensordict(window)

    def _restore_sample(self, group: TensorDictBase, used: int) -> None:
        k, b = self.cfg.updates_per_sample, self.cfg.batch_size
        view = group.select(*self._loss_keys, "td_error", strict=False)
        batches = [view] if k == 1 else list(reversed(view.split(b)))
        self._group, self._used, self._batches = group, used, batches[: len(batches) - used]


def _plain(td: TensorDictBase) -> dict:
    """A tensordict as nested dicts of tensors with its batch size (what a checkpoint may hold)."""
    return {"batch_size": list(td.batch_size), "data": td.to_dict()}


def _tensordict(saved: dict) -> TensorDictBase:
    return TensorDict(saved["data"], batch_size=saved["batch_size"])


class NetworkMismatch(ValueError):
    """Transferred weights do not fit this agent's network."""


def misfit(own: dict, given: dict) -> str:
    """What of the state dict ``given`` does not fit ``own`` (shapes, missing and unexpected names),
    in a few words; '' if it fits."""
    wrong = [
        f"{k} {tuple(getattr(given[k], 'shape', ()))} != {tuple(v.shape)}"
        for k, v in own.items()
        if k in given and tuple(getattr(given[k], "shape", ())) != tuple(v.shape)
    ]
    missing, extra = sorted(set(own) - set(given)), sorted(set(given) - set(own))
    return "; ".join(wrong[:2] + [f"missing {missing[:3]}"] * bool(missing) + [f"unexpected {extra[:3]}"] * bool(extra))


def adam_kernel_kwargs(device: torch.device) -> dict:
    """The fastest Adam kernel for the device: fused where torch has one, else foreach.

    Same update as the default per-tensor loop, fewer kernel launches (CPU, 2 cores,
    hidden [128, 128]: about 0.14 ms a step fused, 0.19 foreach, 0.34 per tensor).
    """
    if device.type in ("cpu", "cuda", "mps", "xpu"):
        return {"fused": True, "foreach": None}
    return {"fused": None, "foreach": True}
