"""Environment throughput: the natively batched TorchRL `UAVWorld` against a gymnasium vector env.

Both sides fly the same world (default ``procedural_radio_map()``, launch area
Area(150, 150, 200, 200), target area Area(700, 380, 400, 400), default ``WorldConfig``:
relative observations, shaped reward, 100-step episodes) with uniformly random actions, and both
include the automatic resets when episodes end. Figures are env-steps per second (one UAV moving
one step = one env-step), medians over interleaved repetitions, one torch thread.

Measured:

* ``native_steps_per_s_n{N}``: ``UAVWorld(num_envs=N)`` driven the way TorchRL's collector
  drives it, a ``step_and_maybe_reset`` loop (``EnvBase.step`` + ``step_mdp`` + partial
  ``reset`` of the finished slots via ``_reset``), N = 1, 64, 1024, 8192. The policy is a
  ``torch.randint`` draw per step (cheaper than ``env.rand_action``, so that it is the env
  that is measured).
* ``native_rollout_steps_per_s_n8192``: the same through ``env.rollout(T,
  break_when_any_done=False)``, which also stacks the trajectory into a [N, T] TensorDict.
* ``raw_step_steps_per_s_n{N}``: ``UAVWorld._step`` alone, called in a loop: the dynamics and
  the output TensorDict, without TorchRL's ``EnvBase.step`` wrapper, ``step_mdp`` or resets
  (episodes are not reset, which does not change the per-step work). ``raw_step_vs_native_n{N}``
  is how many times faster that is than the full loop, i.e. what the wrapper, ``step_mdp`` and
  the partial-reset path (TorchRL's ``where`` over every key plus our ``_reset``) cost.
* ``gym_sync_vector_steps_per_s_n{M}``: ``gymnasium.vector.SyncVectorEnv`` of M
  ``RadioMapGymEnv`` (same dynamics, numpy, one UAV per env; gymnasium's default next-step
  autoreset), M = 1, 64, 256 (``--quick``: 1, 64). A SyncVectorEnv steps its envs one after
  another, so its per-env-step cost is flat in M beyond a few envs and it is NOT run at 1024 or
  8192 (that would take minutes).
* ``speedup_vs_gym_n1`` and ``speedup_vs_gym_n64`` compare at the same N;
  ``speedup_vs_gym_n1024_gym_at_n256`` and ``speedup_vs_gym_n8192_gym_at_n256`` (``_gym_at_n64``
  with ``--quick``) compare the native env at N against the vector env measured at the largest
  M run.
* Several cities in one world: ``native_multicity_crop_steps_per_s_n8192`` is
  ``UAVWorld.from_cities(MULTICITY)`` (K = 4 cities of different sizes, each UAV's city drawn per
  episode) with the generalist's observation (``env=crop``, composed from ``conf/``: a 15 x 15
  crop 20 m apart, 456 features), N = 8192, driven as ``native_steps_per_s_n*``;
  ``gym_sync_vector_multicity_crop_steps_per_s_n{M}`` a SyncVectorEnv of M = 64 (``--quick``: 16)
  ``RadioMapGymEnv`` of the same cities (M / 4 envs each, the same observation);
  ``speedup_vs_gym_multicity_n8192`` their ratio (the target: >= 50). The same three figures with
  ``_crop31`` are for the default ``obs_mode=crop`` of ``WorldConfig`` (31 x 31 points 10 m apart,
  1928 features: 63 MB of observation per step at N = 8192). ``--no-multicity`` skips both.

The figures are printed as one JSON object on the last line of output. Timings on a shared
machine are noisy: compare ratios measured in the same run rather than absolute rates across runs;
``--cpu-time`` times with the process's CPU time (everything here runs on one thread), which other
processes on the machine disturb less than wall-clock time.

Large fresh tensors cost their page faults at every allocation: ``THP_MEM_ALLOC_ENABLE=1`` in the
environment (read by PyTorch's CPU allocator, so it has to be set before the benchmark starts;
reported as ``thp_alloc``) backs tensors of 2 MB and more with transparent huge pages, 512 times
fewer faults. ``--malloc-keep`` asks glibc (``mallopt``) to keep freed memory for reuse instead of handing
blocks over 32 MB back to the OS: the crop world's tensors at N = 8192 (8192 x 1928 float32, 63 MB)
are otherwise page-faulted in afresh at every allocation, which costs more than the step itself
(about 4x the step time on the 2-core machine the figures in docs/world.md came from).

    python benchmarks/env_throughput.py [--quick] [--cpu-time] [--no-multicity] [--malloc-keep]
"""

from __future__ import annotations

import argparse
import ctypes
import ctypes.util
import json
import os
import statistics
import time

import gymnasium as gym
import numpy as np
import torch
from tensordict import TensorDict
from torchrl.envs.utils import step_mdp

from uav_tl.config import compose_experiment
from uav_tl.env import Area, UAVWorld, WorldConfig
from uav_tl.env.dynamics import obs_dim_of
from uav_tl.env.gym_env import RadioMapGymEnv
from uav_tl.env.world import city_world
from uav_tl.radio import procedural_radio_map

LAUNCH = Area(150.0, 150.0, 200.0, 200.0)
TARGET = Area(700.0, 380.0, 400.0, 400.0)
NATIVE_N = (1, 64, 1024, 8192)
MULTICITY = ("york", "ottawa", "munich", "synthetic_a")  # shipped maps: 197 x 128 and 192 x 126 cells
clock = time.perf_counter  # --cpu-time: time.process_time


class Bench:
    """A resumable loop: ``run(T)`` advances T steps and returns the seconds it took."""

    n: int

    def run(self, steps: int) -> float:
        raise NotImplementedError


class NativeLoop(Bench):
    def __init__(self, radio_map, cfg, n: int):
        self.n, self.env = n, UAVWorld(radio_map, cfg, LAUNCH, TARGET, num_envs=n, seed=0)
        self.gen = torch.Generator().manual_seed(0)
        self.td = self.env.reset()

    def run(self, steps: int) -> float:
        env, td, n, gen = self.env, self.td, self.n, self.gen
        t = clock()
        for _ in range(steps):
            td["action"] = torch.randint(0, 4, (n,), generator=gen)
            _, td = env.step_and_maybe_reset(td)
        dt = clock() - t
        self.td = td
        return dt

    def done_fraction(self, steps: int) -> float:
        """Share of env-steps that end an episode (so: how often partial resets happen)."""
        env, td, n, done = self.env, self.td, self.n, 0
        for _ in range(steps):
            td["action"] = torch.randint(0, 4, (n,), generator=self.gen)
            out, td = env.step_and_maybe_reset(td)
            done += int(out["next", "done"].sum())
        self.td = td
        return done / (steps * n)


class NativeRollout(NativeLoop):
    def run(self, steps: int) -> float:
        n, gen = self.n, self.gen

        def policy(td):
            return td.set("action", torch.randint(0, 4, (n,), generator=gen))

        t = clock()
        traj = self.env.rollout(steps, policy, break_when_any_done=False, auto_reset=False, tensordict=self.td)
        dt = clock() - t
        # carry on from the last state (rollout's last step does not reset), outside the timing
        self.td = self.env.maybe_reset(step_mdp(traj[..., -1]))
        return dt


class NativeMultiCity(NativeLoop):
    def __init__(self, cities, cfg, n: int):
        self.n, self.env = n, UAVWorld.from_cities(cities, cfg, num_envs=n, seed=0)
        self.gen = torch.Generator().manual_seed(0)
        self.td = self.env.reset()


class RawStep(Bench):
    def __init__(self, radio_map, cfg, n: int):
        self.n, self.env = n, UAVWorld(radio_map, cfg, LAUNCH, TARGET, num_envs=n, seed=0)
        self.env.reset()
        self.gen = torch.Generator().manual_seed(0)

    def run(self, steps: int) -> float:
        env, n, gen = self.env, self.n, self.gen
        t = clock()
        for _ in range(steps):
            env._step(TensorDict(action=torch.randint(0, 4, (n,), generator=gen), batch_size=[n]))
        return clock() - t


class GymSyncVector(Bench):
    def __init__(self, radio_map, cfg, n: int):
        self.n = n
        self.env = gym.vector.SyncVectorEnv([lambda: RadioMapGymEnv(radio_map, cfg, LAUNCH, TARGET) for _ in range(n)])
        self.env.reset(seed=0)
        self.rng = np.random.default_rng(0)

    def run(self, steps: int) -> float:
        env, n, rng = self.env, self.n, self.rng
        t = clock()
        for _ in range(steps):
            env.step(rng.integers(0, 4, size=n))
        return clock() - t


def _gym_maker(cm, cfg):
    return lambda: RadioMapGymEnv(cm.radio_map, cfg, cm.launch_area, cm.target_area)


class GymMultiCity(GymSyncVector):
    """M envs, the cities in turn (M / K each): one env flies one city, as gymnasium envs do."""

    def __init__(self, cities, cfg, n: int):
        maps = [city_world(c) for c in cities]
        self.n = n
        self.env = gym.vector.SyncVectorEnv([_gym_maker(maps[i % len(maps)], cfg) for i in range(n)])
        self.env.reset(seed=0)
        self.rng = np.random.default_rng(0)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="fewer repetitions and shorter runs (~10 s)")
    parser.add_argument(
        "--cpu-time",
        action="store_true",
        help="time with this process's CPU time instead of wall-clock time (steadier on a busy machine)",
    )
    parser.add_argument("--no-multicity", action="store_true", help="skip the world of several cities (obs_mode=crop)")
    parser.add_argument(
        "--malloc-keep",
        action="store_true",
        help="glibc: keep freed memory for reuse (no page faults on every large tensor; both sides alike)",
    )
    args = parser.parse_args()
    if args.malloc_keep:  # M_MMAP_THRESHOLD = -3, M_TRIM_THRESHOLD = -1 (malloc.h)
        libc = ctypes.CDLL(ctypes.util.find_library("c"))
        libc.mallopt(-3, 1 << 30)
        libc.mallopt(-1, (1 << 31) - 1)
    global clock
    clock = time.process_time if args.cpu_time else time.perf_counter
    torch.set_num_threads(1)
    reps, target_s = (3, 0.06) if args.quick else (7, 0.25)
    gym_n = (1, 64) if args.quick else (1, 64, 256)

    t_start = time.perf_counter()
    radio_map, cfg = procedural_radio_map(), WorldConfig()
    benches: dict[str, Bench] = {}
    for n in NATIVE_N:
        benches[f"native_steps_per_s_n{n}"] = NativeLoop(radio_map, cfg, n)
    benches["native_rollout_steps_per_s_n8192"] = NativeRollout(radio_map, cfg, 8192)
    for n in NATIVE_N:
        benches[f"raw_step_steps_per_s_n{n}"] = RawStep(radio_map, cfg, n)
    for n in gym_n:
        benches[f"gym_sync_vector_steps_per_s_n{n}"] = GymSyncVector(radio_map, cfg, n)
    multi_m = 16 if args.quick else 64
    crops = {}
    if not args.no_multicity:
        # the generalist's observation (conf/env/crop.yaml), and WorldConfig's default crop
        crops = {"crop": compose_experiment(["env=crop"]).env, "crop31": WorldConfig(obs_mode="crop")}
    for tag, crop in crops.items():
        benches[f"native_multicity_{tag}_steps_per_s_n8192"] = NativeMultiCity(MULTICITY, crop, 8192)
        benches[f"gym_sync_vector_multicity_{tag}_steps_per_s_n{multi_m}"] = GymMultiCity(MULTICITY, crop, multi_m)

    # warm up past the first, synchronised episodes (max_steps = 100) so that resets are spread
    # out as in a long collection, then size each measurement to about target_s seconds
    steps = {}
    for name, b in benches.items():
        if isinstance(b, NativeLoop):
            warm = 150
        elif isinstance(b, GymSyncVector):
            warm = max(10, 2000 // b.n)
        else:
            warm = 10
        b.run(warm)
        probe = max(5, warm // 5)
        per_step = b.run(probe) / probe
        steps[name] = int(min(2000, max(10, target_s / per_step)))
    done_frac = benches["native_steps_per_s_n8192"].done_fraction(50)

    rates: dict[str, list[float]] = {name: [] for name in benches}
    for _ in range(reps):  # interleaved, so that load from other processes hits every bench alike
        for name, b in benches.items():
            rates[name].append(b.n * steps[name] / b.run(steps[name]))
    res = {name: statistics.median(v) for name, v in rates.items()}

    out: dict[str, float | int | bool] = {}
    for n in NATIVE_N:
        out[f"native_steps_per_s_n{n}"] = res[f"native_steps_per_s_n{n}"]
    out["native_rollout_steps_per_s_n8192"] = res["native_rollout_steps_per_s_n8192"]
    for n in NATIVE_N:
        out[f"raw_step_steps_per_s_n{n}"] = res[f"raw_step_steps_per_s_n{n}"]
        out[f"raw_step_vs_native_n{n}"] = res[f"raw_step_steps_per_s_n{n}"] / res[f"native_steps_per_s_n{n}"]
    for n in gym_n:
        out[f"gym_sync_vector_steps_per_s_n{n}"] = res[f"gym_sync_vector_steps_per_s_n{n}"]
    for n in (1, 64):
        out[f"speedup_vs_gym_n{n}"] = res[f"native_steps_per_s_n{n}"] / res[f"gym_sync_vector_steps_per_s_n{n}"]
    m = gym_n[-1]
    gym_m = res[f"gym_sync_vector_steps_per_s_n{m}"]
    for n in (1024, 8192):
        out[f"speedup_vs_gym_n{n}_gym_at_n{m}"] = res[f"native_steps_per_s_n{n}"] / gym_m
    for tag, crop in crops.items():
        native_multi = res[f"native_multicity_{tag}_steps_per_s_n8192"]
        gym_multi = res[f"gym_sync_vector_multicity_{tag}_steps_per_s_n{multi_m}"]
        out[f"native_multicity_{tag}_steps_per_s_n8192"] = native_multi
        out[f"gym_sync_vector_multicity_{tag}_steps_per_s_n{multi_m}"] = gym_multi
        suffix = "" if tag == "crop" else f"_{tag}"
        out[f"speedup_vs_gym_multicity{suffix}_n8192"] = native_multi / gym_multi
        out[f"multicity_{tag}_obs_features"] = obs_dim_of(crop)
    if crops:
        out["multicity_cities"] = len(MULTICITY)
    out["native_done_fraction_per_step_n8192"] = done_frac
    out["repetitions"] = reps
    out["torch_threads"] = torch.get_num_threads()
    out["quick"] = bool(args.quick)
    out["clock"] = "cpu" if args.cpu_time else "wall"
    out["malloc_keep"] = bool(args.malloc_keep)
    out["thp_alloc"] = os.environ.get("THP_MEM_ALLOC_ENABLE", "0") not in ("", "0")
    out["wall_s"] = time.perf_counter() - t_start

    width = max(map(len, out))
    for k, v in out.items():
        print(f"{k:<{width}}  {v:,.3f}" if isinstance(v, float) else f"{k:<{width}}  {v}")
    print(json.dumps({k: (round(v, 4) if isinstance(v, float) else v) for k, v in out.items()}))


if __name__ == "__main__":
    main()
