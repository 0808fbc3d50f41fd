"""DDQN update throughput: the library's TorchRL update path against plain PyTorch.

One "update" is one gradient step on one batch. Figures are updates per CPU-second of this
process (``time.process_time``: one torch thread, so the work done and not time spent
descheduled on a shared machine), medians over interleaved repetitions (A, B, C, D, B, C, D,
A, ...), at batch 32 and 256.

Data: the default world (``procedural_radio_map()``, launch Area(150, 150, 200, 200), target
Area(700, 380, 400, 400), default ``WorldConfig``, 64 UAVs) is flown by the agent's own
epsilon-greedy policy through ``torchrl.collectors.Collector`` (1024 frames per batch) and each
batch goes through ``DDQNAgent.store``: the terminal-aware n-step transform (n =
``AgentConfig.n_steps``, reported as ``n_steps``) turns it into n-step transitions in the
prioritized buffer (about 20k transitions, 2k with ``--quick``).
Every contender updates from these same transitions.

MLP contenders (same network: the default ``mlp``, ``DuelingQNetwork(33, 4, hidden=[128, 128])``
on the 33 features of ``obs_mode=patch``; the default ``AgentConfig``: gamma 0.995, lr 3e-4,
L2 loss, gradient-norm clip 10, soft target update tau 0.01):

* ``torchrl``: ``DDQNAgent.update()`` as the library ships it (default ``AgentConfig`` apart
  from ``batch_size``): ``TensorDictPrioritizedReplayBuffer`` sampling (one sample per
  ``updates_per_sample`` steps), ``DQNLoss(double_dqn=True)`` with PER importance weights and
  n-step discount gamma ** steps_to_next_obs, backward, clip, Adam, priority update with the
  new td_errors, soft target update.
* ``torchrl_k1``: the same with ``updates_per_sample=1`` (sample and priority update every step).
* ``torchrl_original``: the update as it was before this benchmark's work (kept here only as a
  reference): ``buffer.sample()`` of one batch -> ``DQNLoss`` on the full sample ->
  ``zero_grad`` / ``backward`` / clip -> per-tensor ``torch.optim.Adam`` ->
  ``update_tensordict_priority`` -> ``SoftUpdate.step()``.
* ``plain`` (the baseline): the same DDQN update written directly in PyTorch, on
  preallocated tensors copied out of the agent's buffer (observation, action, n-step reward,
  next observation, terminated, gamma ** steps): uniform ``torch.randint`` indices, online
  net for the argmax and target net for its value (double DQN), ``r + gamma^k (1 - term)
  Q_target``, ``F.mse_loss``, ``clip_grad_norm_``, Adam with the SAME kernel options the agent
  uses (fused on the CPU), soft update with ``torch._foreach_lerp_``. It has no prioritized
  replay, so it does less work than the library: the ratio is what TorchRL's path costs
  against the cheapest honest way to do the same gradient step.

``torchrl_compiled``: the default agent with ``agent.compile_loss=BACKEND`` (``--compile``,
default "inductor"; "none" leaves the compiled contenders out): ``DQNLoss`` and the network
inside one ``torch.compile`` region fed the batch's plain tensors (see ``DDQNAgent.update``).

**CNN** (batch 32): the same comparison for ``agent.network=cnn`` (``PatchCnnQNetwork``,
channels [16, 32], hidden [128, 128]) on the default ``obs_mode=patch`` (5 x 5 patch), and, as
``cnn_crop``, on the generalist's observation (``env=crop`` composed from ``conf/``: the 15 x 15
two-channel crop 20 m apart, its own rollouts):
``cnn`` (the library's eager update, ``compile_loss=none``), ``cnn_plain`` (``PlainDDQN`` on a
network built from the agent's signature: the same module class and sizes) and
``cnn_compiled`` (``compile_loss=BACKEND``), interleaved in one run. The plain update is
eager PyTorch, without prioritized replay and without the agent's policy-average lerp
(``policy_average``): the library path does strictly more work per step.

Reported: ``{name}_updates_per_s_b{B}`` and ``ratio_vs_plain_b{B}`` (= torchrl / plain, the
median of the per-repetition ratios of adjacent measurements), plus
``ratio_k1_vs_plain_b{B}``, ``ratio_original_vs_plain_b{B}`` and
``ratio_compiled_vs_plain_b{B}`` (MLP); ``ratio_vs_plain_cnn_b32`` (the compiled CNN learner
against plain PyTorch, the issue's target; the eager one if ``--compile none``) and
``ratio_eager_vs_plain_cnn_b32``, the same with ``cnn_crop`` for the crop; ``compile_s_*``:
wall seconds of the first ``2 * updates_per_sample`` compiled updates (compiles and
recompiles; inductor's on-disk cache makes a second run faster).

The figures are printed as one JSON object on the last line of output. Timings on a shared
machine are noisy: compare ratios measured in the same run rather than absolute rates across
runs.

    python benchmarks/update_throughput.py [--quick] [--cnn-only] [--compile none|eager|aot_eager|inductor]
"""

from __future__ import annotations

import argparse
import copy
import json
import statistics
import time
import warnings

import torch
import torch.nn.functional as F
from torchrl.collectors import Collector

from uav_tl.agent import AgentConfig, DDQNAgent
from uav_tl.agent.interface import observation_layout
from uav_tl.agent.network import build_network, describe_signature
from uav_tl.config import compose_experiment
from uav_tl.env import Area, UAVWorld, WorldConfig
from uav_tl.env.config import OBS_MODES
from uav_tl.radio import procedural_radio_map

LAUNCH = Area(150.0, 150.0, 200.0, 200.0)
TARGET = Area(700.0, 380.0, 400.0, 400.0)
NUM_ENVS = 64
FRAMES_PER_BATCH = 1024


# data ------------------------------------------------------------------------------------
def collect(frames: int, seed: int = 0, **world):
    """Rollouts of the agent's (initial, epsilon = 1) policy through TorchRL's collector."""
    cfg = WorldConfig(**world)
    env = UAVWorld(procedural_radio_map(), cfg, LAUNCH, TARGET, num_envs=NUM_ENVS, seed=seed)
    dim, patch = observation_layout(cfg)
    agent = DDQNAgent(AgentConfig(), dim, env.action_spec_unbatched, patch_size=patch)
    collector = Collector(
        env, agent.policy, frames_per_batch=FRAMES_PER_BATCH, total_frames=-1, auto_register_policy_transforms=False
    )
    rollouts = []
    for batch in collector:
        rollouts.append(batch.clone())
        if len(rollouts) * FRAMES_PER_BATCH >= frames:
            break
    collector.shutdown()
    return rollouts, cfg, env.action_spec_unbatched


def make_agent(rollouts, world: WorldConfig, action_spec, **overrides) -> DDQNAgent:
    dim, patch = observation_layout(world)
    agent = DDQNAgent(AgentConfig(learning_starts=0, **overrides), dim, action_spec, patch_size=patch)
    for batch in rollouts:
        agent.store(batch)  # the real path: n-step windows into the prioritized buffer
    return agent


def transitions_of(agent: DDQNAgent) -> dict:
    """The agent's stored n-step transitions as plain preallocated tensors."""
    td = agent.buffer.storage[: len(agent.buffer)]
    steps = td.get("steps_to_next_obs", None)
    if steps is None:  # n_steps = 1
        steps = torch.ones(td.shape[0])
    return {
        "obs": td["observation"].contiguous(),
        "action": td["action"].reshape(-1).contiguous(),
        "reward": td["next", "reward"].reshape(-1).contiguous(),  # n-step discounted sum
        "next_obs": td["next", "observation"].contiguous(),
        "terminated": td["next", "terminated"].reshape(-1).contiguous(),
        "discount": (agent.cfg.gamma ** steps.reshape(-1).to(torch.float32)).contiguous(),
    }


# contenders ------------------------------------------------------------------------------
class PlainDDQN:
    """The same dueling double-DQN gradient step in plain PyTorch, uniform replay, on a fresh
    network built from the agent's signature (the same module class and sizes)."""

    def __init__(self, data: dict, cfg: AgentConfig, signature: dict, adam_kwargs: dict):
        self.net = build_network(signature)
        self.target = copy.deepcopy(self.net).requires_grad_(False)
        self.params = list(self.net.parameters())
        self.target_params = list(self.target.parameters())
        self.optimizer = torch.optim.Adam(self.params, lr=cfg.lr, **adam_kwargs)
        self.data, self.n = data, data["obs"].shape[0]
        self.batch_size, self.tau, self.clip = cfg.batch_size, cfg.tau, cfg.grad_clip

    def update(self) -> float:
        d = self.data
        i = torch.randint(self.n, (self.batch_size,))
        obs, action, reward = d["obs"][i], d["action"][i], d["reward"][i]
        next_obs, terminated, discount = d["next_obs"][i], d["terminated"][i], d["discount"][i]
        q = self.net(obs).gather(-1, action.unsqueeze(-1)).squeeze(-1)
        with torch.no_grad():
            next_action = self.net(next_obs).argmax(-1, keepdim=True)
            next_q = self.target(next_obs).gather(-1, next_action).squeeze(-1)
            y = reward + discount * (~terminated).to(q.dtype) * next_q
        loss = F.mse_loss(q, y)
        self.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(self.params, self.clip, foreach=True)
        self.optimizer.step()
        with torch.no_grad():
            torch._foreach_lerp_(self.target_params, self.params, self.tau)
        return float(loss.detach())


class OriginalUpdate:
    """The library's update before the update-path work, on a given agent (reference only)."""

    def __init__(self, agent: DDQNAgent):
        self.agent = agent
        self.optimizer = torch.optim.Adam(agent.loss.parameters(), lr=agent.cfg.lr)  # per-tensor kernel
        self.batch_size = agent.cfg.batch_size

    def update(self) -> float:
        a = self.agent
        batch = a.buffer.sample(self.batch_size)
        loss = a.loss(batch)["loss"]
        self.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(a.loss.value_network_params.values(True, True), a.cfg.grad_clip)
        self.optimizer.step()
        a.buffer.update_tensordict_priority(batch)
        a.target_updater.step()
        return float(loss.detach())


# timing ----------------------------------------------------------------------------------
def rate(fn, n: int) -> float:
    """Calls per CPU-second of this process (one torch thread: the work done, not the waiting)."""
    t0 = time.process_time()
    for _ in range(n):
        fn()
    return n / (time.process_time() - t0)


def interleaved(contenders: dict, n: int, reps: int, warmup: int) -> dict:
    """updates/s per contender for each repetition; the order rotates between repetitions."""
    for fn in contenders.values():
        for _ in range(warmup):
            fn()
    names = list(contenders)
    out = {k: [] for k in names}
    for r in range(reps):
        order = names[r % len(names) :] + names[: r % len(names)]
        for k in order:
            out[k].append(rate(contenders[k], n))
    return out


def median_ratio(a: list, b: list) -> float:
    return statistics.median(x / y for x, y in zip(a, b))


def compiled_agent(rollouts, world, spec, backend: str, results: dict, tag: str, **overrides) -> DDQNAgent:
    """An agent with ``compile_loss=backend``; its compile time (first calls, recompiles included)."""
    agent = make_agent(rollouts, world, spec, compile_loss=backend, **overrides)
    t1 = time.perf_counter()
    for _ in range(2 * agent.cfg.updates_per_sample):
        agent.update()
    results[f"compile_s_{tag}"] = round(time.perf_counter() - t1, 2)
    return agent


def cnn_section(results: dict, rollouts, world, spec, tag: str, backend: str | None, n: int, reps: int, warmup: int):
    """The ``cnn`` network at batch 32: the library's update (eager and compiled) against plain PyTorch."""
    b = 32
    agent = make_agent(rollouts, world, spec, batch_size=b, network="cnn")
    same_kernel = {k: agent.optimizer.defaults[k] for k in ("fused", "foreach")}
    plain = PlainDDQN(transitions_of(agent), agent.cfg, agent.signature, same_kernel)
    contenders = {f"{tag}": agent.update, f"{tag}_plain": plain.update}
    if backend:
        agent_c = compiled_agent(rollouts, world, spec, backend, results, f"{tag}_b{b}", batch_size=b, network="cnn")
        contenders[f"{tag}_compiled"] = agent_c.update
    r = interleaved(contenders, n, reps, warmup)
    for k, v in r.items():
        results[f"{k}_updates_per_s_b{b}"] = round(statistics.median(v), 1)
    results[f"{tag}_network_b{b}"] = describe_signature(agent.signature)
    results[f"ratio_eager_vs_plain_{tag}_b{b}"] = round(median_ratio(r[tag], r[f"{tag}_plain"]), 3)
    best = f"{tag}_compiled" if backend else tag
    results[f"ratio_vs_plain_{tag}_b{b}"] = round(median_ratio(r[best], r[f"{tag}_plain"]), 3)
    print(f"{tag} batch {b}: " + ", ".join(f"{k} {statistics.median(v):.0f}/s" for k, v in r.items()))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="a few-second run (smaller buffer, fewer updates)")
    ap.add_argument(
        "--compile",
        choices=("none", "eager", "aot_eager", "inductor"),
        default="inductor",
        help="agent.compile_loss of the compiled contenders (none: leave them out)",
    )
    ap.add_argument("--cnn-only", action="store_true", help="only the cnn section")
    args = ap.parse_args()
    backend = None if args.compile == "none" else args.compile
    torch.set_num_threads(1)
    torch.manual_seed(0)
    warnings.filterwarnings("ignore", message=".*batch_size.*")  # the original path samples a smaller batch

    frames = 4096 if args.quick else 22528  # n-step windows hold back n x 64 frames: ~20k transitions
    n, reps, warmup = (30, 3, 5) if args.quick else (150, 7, 20)

    t0 = time.perf_counter()
    rollouts, world, spec = collect(frames)
    print(f"collected {len(rollouts) * FRAMES_PER_BATCH} frames in {time.perf_counter() - t0:.1f} s")

    results: dict = {"obs_mode": world.obs_mode}
    for b in () if args.cnn_only else (32, 256):
        agent = make_agent(rollouts, world, spec, batch_size=b)
        agent_k1 = make_agent(rollouts, world, spec, batch_size=b, updates_per_sample=1)
        agent_orig = make_agent(rollouts, world, spec, batch_size=b, updates_per_sample=1)
        same_kernel = {k: agent.optimizer.defaults[k] for k in ("fused", "foreach")}
        plain = PlainDDQN(transitions_of(agent), agent.cfg, agent.signature, same_kernel)
        contenders = {
            "torchrl": agent.update,
            "plain": plain.update,
            "torchrl_k1": agent_k1.update,
            "torchrl_original": OriginalUpdate(agent_orig).update,
        }
        if backend:
            contenders["torchrl_compiled"] = compiled_agent(
                rollouts, world, spec, backend, results, f"b{b}", batch_size=b
            ).update
        if b == 32:
            results["buffer_transitions"] = len(agent.buffer)
            results["updates_per_sample"] = agent.cfg.updates_per_sample
            results["n_steps"] = agent.cfg.n_steps
            results["adam_kernel"] = "fused" if agent.optimizer.defaults.get("fused") else "foreach"
        r = interleaved(contenders, n, reps, warmup)
        for k, v in r.items():
            results[f"{k}_updates_per_s_b{b}"] = round(statistics.median(v), 1)
        results[f"ratio_vs_plain_b{b}"] = round(median_ratio(r["torchrl"], r["plain"]), 3)
        results[f"ratio_k1_vs_plain_b{b}"] = round(median_ratio(r["torchrl_k1"], r["plain"]), 3)
        results[f"ratio_original_vs_plain_b{b}"] = round(median_ratio(r["torchrl_original"], r["plain"]), 3)
        results[f"speedup_vs_original_b{b}"] = round(median_ratio(r["torchrl"], r["torchrl_original"]), 3)
        if backend:
            results[f"ratio_compiled_vs_plain_b{b}"] = round(median_ratio(r["torchrl_compiled"], r["plain"]), 3)
        print(f"batch {b}: " + ", ".join(f"{k} {statistics.median(v):.0f}/s" for k, v in r.items()))

    cnn_section(results, rollouts, world, spec, "cnn", backend, n, reps, warmup)
    if "crop" in OBS_MODES:  # the generalist's observation (conf/env/crop.yaml), where the environment has it
        try:
            world = compose_experiment(["env=crop"]).env
            crop = collect(frames, **{k: getattr(world, k) for k in ("obs_mode", "crop_cells", "crop_cell_m")})
            cnn_section(results, *crop, "cnn_crop", backend, n, reps, warmup)
        except Exception as e:  # noqa: BLE001 - reported, the other figures stand
            results["cnn_crop_error"] = f"{type(e).__name__}: {e}"[:300]
    results["compile_backend"] = backend
    results["reps"], results["updates_per_rep"] = reps, n
    results["wall_s"] = round(time.perf_counter() - t0, 1)
    print(json.dumps(results))


if __name__ == "__main__":
    main()
