"""Bad input, table by table: each case gets a clear one-line error (or exit code and one line) and
leaves what is stored unchanged.

This module holds the training side: config ranges, the run folder's lock, a full or read-only
disk, checkpoints. The model library and the O-RAN service (NaN / mis-shaped / impossible
models, damaged weight files and databases, a read-only library) are in
``test_bad_input_oran.py``; city files, the radio-map cache and the other commands' config
errors in ``test_bad_input_inputs.py``; traversal and injection strings, oversized bodies and
tokens of the service in ``test_oran.py``.
"""

from __future__ import annotations

import errno
import hashlib
import json
import os
import subprocess
import sys
from contextlib import contextmanager
from pathlib import Path

import hydra.core.utils
import numpy as np
import pytest
import torch
from conftest import exit_message, small_config
from tensordict import TensorDict

import uav_tl.train
from uav_tl import atomic
from uav_tl.atomic import StorageError
from uav_tl.lock import FolderLock, FolderLocked
from uav_tl.ranges import ConfigRangeError, range_errors
from uav_tl.training import CheckpointError, Experiment
from uav_tl.transfer import ExperimentConfig


def snapshot(folder: Path) -> dict:
    """Every file under ``folder`` with the hash of its bytes."""
    if not folder.exists():
        return {}
    return {
        str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(folder.rglob("*"))
        if p.is_file()
    }


def train_smoke(*overrides: str) -> subprocess.CompletedProcess:
    """``python -m uav_tl.train +strategy=scratch +experiment=smoke <overrides>``, as a user types it."""
    cmd = [sys.executable, "-m", "uav_tl.train", "+strategy=scratch", "+experiment=smoke", *overrides]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=120)


def single_line(message: str) -> str:
    message = message.strip()
    assert message and "\n" not in message and "Traceback" not in message, message
    return message


# --- config ranges, checked before anything is built ------------------------------------------
RANGE_CASES = [
    ("agent.gamma", 2.0, "agent.gamma=2.0 is outside its range (0, 1]"),
    ("agent.n_steps", 0, "agent.n_steps=0 is outside its range >= 1"),
    ("agent.batch_size", 0, "agent.batch_size=0 is outside its range >= 1"),
    ("agent.lr", float("nan"), "agent.lr=nan is not a finite number"),
    ("agent.lr", -1e-3, "agent.lr=-0.001 is outside its range > 0"),
    ("agent.hidden", [128, 0], "agent.hidden=[128, 0] (element 0) is outside its range >= 1"),
    # in range one by one, but the buffer (small_config: 5 000) never holds a batch: 0 updates, silently
    ("agent.batch_size", 10**9, "agent.batch_size=1000000000 is larger than the replay buffer (buffer_size=5000)"),
    ("agent.learning_starts", 6000, "agent.learning_starts=6000 is larger than the replay buffer (buffer_size=5000)"),
    ("train.max_episodes", -5, "train.max_episodes=-5 is outside its range >= 0"),
    ("train.num_envs", 0, "train.num_envs=0 is outside its range >= 1"),
    ("train.num_envs", 10**9, "train.num_envs=1000000000 x train.frames_per_env=16 frames per collection"),
    ("eval.n_pairs", 0, "eval.n_pairs=0 is outside its range >= 1"),
    # flown at once: it was OOM-killed (23 GB) with no message, the memory estimate left evaluation out
    ("eval.n_pairs", 10**8, "and eval.n_pairs=100000000 evaluation pairs need about"),
    ("env.explore_starts", 1.5, "env.explore_starts=1.5 is outside its range [0, 1]"),
    ("env.reward.edge", "wall", "env.reward.edge='wall' is not one of fence, exit"),
    ("radio.load", 2.0, "radio.load=2.0 is outside its range [0, 1]"),
    ("logger.backends", ["csv", "mlflow"], "logger.backends=['csv', 'mlflow'] (element 'mlflow') is not one of"),
    # torch.set_num_threads(100000) was a MemoryError (103 lines) once the run was built
    ("num_threads", 100000, "num_threads=100000 is outside its range [1, 4096]"),
]


def _set(cfg, key: str, value) -> None:
    *path, leaf = key.split(".")
    obj = cfg
    for part in path:
        obj = getattr(obj, part)
    setattr(obj, leaf, value)


@pytest.mark.parametrize("key, value, message", RANGE_CASES, ids=[f"{k}={v}" for k, v, _ in RANGE_CASES])
def test_a_setting_out_of_range_is_refused_before_anything_is_built(tmp_path, key, value, message):
    cfg = small_config()
    _set(cfg, key, value)
    run_dir = tmp_path / "run"
    with pytest.raises(ConfigRangeError) as err:
        Experiment(cfg, run_dir)
    assert message in single_line(str(err.value))
    assert not run_dir.exists()  # not even the folder: nothing was built


def test_the_defaults_and_every_shipped_config_are_in_range():
    assert range_errors(ExperimentConfig()) == []
    assert range_errors(small_config()) == []


def test_the_memory_estimate_includes_the_evaluation_in_every_city():
    """The evaluation flies eval.n_pairs UAVs at once in a world per city: its share of the estimate
    grows with the pairs, the cities and the observation, above what was measured (3.4 kB a pair
    for the default observation, 430 kB for a 31 x 31 crop read by vin)."""
    from uav_tl.training.config import evaluation_memory_bytes, memory_estimate_bytes, training_memory_bytes

    cfg = ExperimentConfig()
    per_pair = evaluation_memory_bytes(cfg) / cfg.eval.n_pairs
    assert 3.4e3 < per_pair < 6 * 3.4e3  # an mlp over the 5 x 5 patch: counted as if convolved
    assert memory_estimate_bytes(cfg) == training_memory_bytes(cfg) + evaluation_memory_bytes(cfg)
    cfg.eval.n_pairs *= 10
    assert evaluation_memory_bytes(cfg) == pytest.approx(10 * per_pair * cfg.eval.n_pairs / 10)
    crop = ExperimentConfig()
    crop.env.obs_mode, crop.env.crop_cells, crop.env.crop_coarse_m, crop.agent.network = "crop", 31, 0.0, "vin"
    crop_pair = evaluation_memory_bytes(crop) / crop.eval.n_pairs
    assert 430e3 < crop_pair < 4 * 430e3
    crop.cities = ["york", "ottawa", "beijing"]
    assert evaluation_memory_bytes(crop) / crop.eval.n_pairs > 1.5 * crop_pair  # a world per city


def test_a_batch_larger_than_learning_starts_waits_for_one_batch():
    """Allowed, by choice: the first update waits for max(learning_starts, batch_size) transitions
    (learning_starts=0: as soon as a batch can be drawn), as AgentConfig documents."""
    from uav_tl.agent import make_agent
    from uav_tl.env import move_spec

    cfg = small_config()
    cfg.agent.learning_starts, cfg.agent.batch_size, cfg.agent.n_steps = 0, 64, 1
    assert range_errors(cfg) == []
    agent = make_agent(cfg.agent, cfg.env, move_spec())
    dim = agent.network_signature()["obs_dim"]
    rollout = TensorDict(
        {
            "observation": torch.zeros(63, dim),
            "action": torch.zeros(63, dtype=torch.long),
            "next": {
                "observation": torch.zeros(63, dim),
                "reward": torch.zeros(63, 1),
                **{k: torch.zeros(63, 1, dtype=torch.bool) for k in ("done", "terminated", "truncated")},
            },
        },
        batch_size=[63],
    )
    assert agent.learn(rollout, frames_per_update=16) == [] and not agent.ready  # 63 < one batch
    assert len(agent.learn(rollout[:1], frames_per_update=1)) == 1  # the 64th transition: the first update


@pytest.mark.parametrize(
    "override, message",
    [
        ("agent.gamma=2", "uav-tl: agent.gamma=2.0 is outside its range (0, 1]"),
        ("train.num_envs=1000000000", "need about"),
        ("agent.lr=nan", "uav-tl: agent.lr=nan is not a finite number"),
        ("agent.batch_size=1000000000", "uav-tl: agent.batch_size=1000000000 is larger than the replay buffer"),
        ("eval.n_pairs=100000000", "eval.n_pairs=100000000 evaluation pairs need about"),
        ("num_threads=100000", "uav-tl: num_threads=100000 is outside its range [1, 4096]"),
    ],
)
def test_the_command_line_says_the_same_in_one_line(tmp_path, monkeypatch, override, message):
    argv = ["+strategy=scratch", "+experiment=smoke", override, f"hydra.run.dir={tmp_path / 'run'}"]
    assert message in single_line(exit_message(monkeypatch, uav_tl.train.main, *argv))
    assert not (tmp_path / "run" / "checkpoint.pt").exists()


def no_gpu_but(monkeypatch, n: int) -> None:
    """This machine seen as one with ``n`` CUDA GPUs (none are used: the device is refused first)."""
    monkeypatch.setattr(torch.cuda, "is_available", lambda: n > 0)
    monkeypatch.setattr(torch.cuda, "device_count", lambda: n)


DEVICE_CASES = [
    ("tpu", 0, "uav-tl: device='tpu' is not a device torch knows (available: cpu)"),
    ("cuda:7", 0, "uav-tl: device='cuda:7' is not on this machine (available: cpu)"),
    ("cuda:7", 2, "uav-tl: device='cuda:7' is not on this machine (available: cpu, cuda:0, cuda:1)"),
    ("cuda", 0, "uav-tl: device='cuda' is not on this machine (available: cpu)"),
]


@pytest.mark.parametrize("device, gpus, message", DEVICE_CASES, ids=[f"{d}, {n} GPUs" for d, n, _ in DEVICE_CASES])
def test_a_device_the_machine_does_not_have_is_refused_before_anything_is_built(
    tmp_path, monkeypatch, device, gpus, message
):
    """``device=tpu`` (a RuntimeError traceback from torch) and ``device=cuda:7`` where there is no
    such GPU (a traceback once the world was built): one line naming it and what this machine has,
    from the command line and the Python API, before the run folder is made."""
    no_gpu_but(monkeypatch, gpus)
    run_dir = tmp_path / "run"
    argv = ["+strategy=scratch", "+experiment=smoke", f"device={device}", f"hydra.run.dir={run_dir}"]
    assert single_line(exit_message(monkeypatch, uav_tl.train.main, *argv)) == message
    cfg = small_config()
    cfg.device = device
    with pytest.raises(ConfigRangeError) as err:
        Experiment(cfg, run_dir)
    assert single_line(str(err.value)) == message.removeprefix("uav-tl: ")
    assert not run_dir.exists()


@pytest.mark.parametrize(
    "overrides, message",
    [
        ({"agent.lr": float("nan")}, "agent.lr=nan: should be a finite number"),
        ({"agent.gamma": 2}, "agent.gamma=2: should be <= 1"),
        ({"agent.n_steps": 0}, "agent.n_steps=0: should be >= 1"),
        ({"train.num_envs": 10**9}, "need about"),
        ({"agent.batch_size": 10**9}, "agent.batch_size=1000000000 is larger than the replay buffer"),
        ({"eval.n_pairs": 10**8}, "eval.n_pairs=100000000 evaluation pairs need about"),
    ],
)
def test_an_oran_job_override_out_of_range_is_refused_when_submitted(overrides, message):
    from uav_tl.oran.errors import Invalid
    from uav_tl.oran.rapps import tl_config

    with pytest.raises(Invalid) as err:
        tl_config({"city": "ottawa", "overrides": overrides})
    assert message in single_line(str(err.value))


def test_the_service_publishes_the_ranges_in_its_schema():
    from uav_tl.oran.schemas import override_keys

    keys = override_keys("tl")
    assert keys["agent.gamma"] == {"type": "number", "exclusiveMinimum": 0, "maximum": 1}
    assert keys["train.num_envs"] == {"type": "integer", "minimum": 1}
    assert keys["agent.loss"]["enum"] == ["l2", "smooth_l1", "l1"]


# --- one writer per run folder ---------------------------------------------------------------
def test_a_second_run_into_a_busy_folder_stops_naming_the_holder(tmp_path):
    first = Experiment(small_config(), tmp_path)
    before = snapshot(tmp_path)
    with pytest.raises(FolderLocked) as err:
        Experiment(small_config(), tmp_path)
    assert f"in use by another run (PID {os.getpid()})" in single_line(str(err.value))
    assert snapshot(tmp_path) == before
    first.close()
    Experiment(small_config(), tmp_path).close()  # free again once the first is done


HOLDER_FILES = (".hydra/config.yaml", ".hydra/hydra.yaml", ".hydra/overrides.yaml", "config.resolved.yaml", "train.log")


@contextmanager
def a_running_holder(folder: Path):
    """``folder`` as a run that is still training leaves it: its lock held (by this test process),
    and the files Hydra and the run wrote at its start."""
    (folder / ".hydra").mkdir(parents=True, exist_ok=True)
    for name in HOLDER_FILES:
        (folder / name).write_text(f"the holder's {name}: seed 0, agent.lr 0.0003\n")
    with FolderLock(folder):
        yield snapshot(folder)


def test_a_refused_second_run_leaves_the_holders_files_byte_identical(tmp_path, monkeypatch):
    """The lock is taken before Hydra writes its .hydra/*.yaml or appends to train.log: the second
    run (another seed and lr) stops in one line and the holder's folder is as it was, byte for byte."""
    with a_running_holder(tmp_path / "run") as before:
        out = exit_message(
            monkeypatch,
            uav_tl.train.main,
            "+strategy=scratch",
            "+experiment=smoke",
            f"hydra.run.dir={tmp_path / 'run'}",
            "seed=7",
            "agent.lr=0.01",
        )
        assert snapshot(tmp_path / "run") == before
    assert f"is in use by another run (PID {os.getpid()})" in single_line(out)


@pytest.mark.slow
def test_a_second_process_into_a_busy_folder_exits_with_one_line(tmp_path):
    with a_running_holder(tmp_path) as before:  # this test process holds the folder, as a running training would
        out = train_smoke(f"hydra.run.dir={tmp_path}", "seed=7")
        assert snapshot(tmp_path) == before
    assert out.returncode != 0
    assert f"is in use by another run (PID {os.getpid()})" in single_line(out.stderr.strip().splitlines()[-1])
    assert not (tmp_path / "checkpoint.pt").exists()


def test_the_lock_a_command_line_hands_over_is_adopted_once(tmp_path):
    from uav_tl.lock import drop_handed_over

    FolderLock(tmp_path).hand_over()  # as uav_tl.train.main does before Hydra
    run = FolderLock(tmp_path / "." / "").acquire()  # the run's lock of the same folder adopts it
    with pytest.raises(FolderLocked, match="in use by another run"):
        FolderLock(tmp_path).acquire()  # handed over once: a second writer is refused
    run.release()
    FolderLock(tmp_path).hand_over()
    drop_handed_over(tmp_path)  # the command stopped before its run: released
    FolderLock(tmp_path).acquire().release()


def test_a_run_folder_that_cannot_be_written_is_one_line(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    with pytest.raises(FolderLocked) as err:
        Experiment(small_config(), blocker / "run")
    assert "cannot be written" in single_line(str(err.value))
    assert blocker.read_text() == "not a folder"


@pytest.mark.parametrize("where", ["/proc/x", "a file", "a file's folder"])
def test_an_unwritable_run_folder_on_the_command_line_is_one_line(tmp_path, monkeypatch, where):
    """``hydra.run.dir=/proc/x`` was Hydra's 15-line traceback from its mkdir; the folder is claimed
    (locked) before Hydra makes or writes it, in one line."""
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    run_dir = {"/proc/x": Path("/proc/x"), "a file": blocker, "a file's folder": blocker / "run"}[where]
    argv = ["+strategy=scratch", "+experiment=smoke", f"hydra.run.dir={run_dir}"]
    message = single_line(exit_message(monkeypatch, uav_tl.train.main, *argv))
    assert message.startswith(f"uav-tl: run folder {run_dir} cannot be written (") and "hydra.run.dir" in message
    assert blocker.read_text() == "not a folder"


def test_a_lock_file_that_cannot_be_written_is_one_line(tmp_path, monkeypatch):
    """A full disk where the folder exists: the lock file is made but its PID cannot be written."""

    def no_space(*args):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(os, "pwrite", no_space)
    with pytest.raises(FolderLocked) as err:
        FolderLock(tmp_path, hint="choose another hydra.run.dir").acquire()
    message = single_line(str(err.value))
    assert message == f"run folder {tmp_path} cannot be written (No space left on device); choose another hydra.run.dir"


def test_a_read_only_run_folder_is_one_line(tmp_path, monkeypatch):
    real_open = os.open

    def read_only(path, flags, *args):  # a read-only mount, whoever the user is (root ignores chmod)
        if str(path).startswith(str(tmp_path)) and flags & (os.O_WRONLY | os.O_RDWR | os.O_CREAT):
            raise OSError(errno.EROFS, os.strerror(errno.EROFS), str(path))
        return real_open(path, flags, *args)

    monkeypatch.setattr(os, "open", read_only)
    with pytest.raises(FolderLocked, match="cannot be written") as err:
        Experiment(small_config(), tmp_path)
    assert "Read-only file system" in single_line(str(err.value))


# --- a read-only library: refused before training, and a late failure loses nothing -----------
def read_only_library(monkeypatch, root: Path) -> None:
    """The library at ``root`` (created first) seen as on a read-only mount, whoever the user is
    (root ignores chmod): the library asks os.access, which says no for writes inside it."""
    from uav_tl.library import SQLiteLibrary

    SQLiteLibrary(root)
    real = os.access

    def access(path, mode, **kw):
        inside = isinstance(path, (str, os.PathLike)) and Path(path).is_relative_to(root)
        return False if inside and mode & os.W_OK else real(path, mode, **kw)

    monkeypatch.setattr(os, "access", access)


def test_a_read_only_library_is_refused_before_training(tmp_path, monkeypatch):
    """The default library.register=city / history=true on a read-only library: one line before
    anything is built, not an exit after the whole budget; with both off the run only reads it."""
    read_only_library(monkeypatch, tmp_path / "lib")
    run = tmp_path / "run"
    argv = ["+strategy=scratch", "+experiment=smoke", f"library.path={tmp_path / 'lib'}", f"hydra.run.dir={run}"]
    message = single_line(exit_message(monkeypatch, uav_tl.train.main, *argv))
    assert f"uav-tl: the model library at {tmp_path / 'lib'} is read-only: cannot keep what this run trains" in message
    assert "(library.register=city, library.history=true)" in message and "library.register=none" in message
    assert not (run / "checkpoint.pt").exists() and not (run / "results.json").exists()
    from uav_tl.transfer.strategies import run_experiment

    cfg = small_config(max_episodes=0)
    cfg.library.path, cfg.library.register, cfg.library.history = str(tmp_path / "lib"), "none", False
    assert run_experiment(cfg, run)["counters"]["episodes"] == 0  # nothing to write: it runs


def test_a_library_that_fails_at_the_end_loses_neither_results_nor_checkpoint(tmp_path, monkeypatch):
    """The library refuses the run's record after training (here: it became read-only meanwhile):
    one line that says where the results are, results.json and the checkpoint written, and
    resume=true records the finished run once the library can be written again."""
    from uav_tl.library import SQLiteLibrary
    from uav_tl.library.store import ReadOnlyLibrary
    from uav_tl.transfer.strategies import run_experiment

    cfg = small_config(max_episodes=20)
    cfg.library.path = str(tmp_path / "lib")
    real = SQLiteLibrary.add_history

    def refused(self, record):
        raise ReadOnlyLibrary(f"the model library at {self.root} is read-only: cannot add a history record")

    monkeypatch.setattr(SQLiteLibrary, "add_history", refused)
    with pytest.raises(ReadOnlyLibrary) as err:
        run_experiment(cfg, tmp_path / "run")
    message = single_line(str(err.value))
    assert (
        "cannot add a history record" in message and f"are in {tmp_path / 'run'}: rerun it with resume=true" in message
    )
    saved = json.loads((tmp_path / "run" / "results.json").read_text())
    assert saved["counters"]["episodes"] >= 20 and (tmp_path / "run" / "checkpoint.pt").exists()
    monkeypatch.setattr(SQLiteLibrary, "add_history", real)
    cfg.resume = True
    again = run_experiment(cfg, tmp_path / "run")  # the finished run: its results, recorded now
    history = SQLiteLibrary(tmp_path / "lib").history()
    assert again["counters"] == saved["counters"] and [h.run_dir for h in history] == [str(tmp_path / "run")]


# --- a full disk: the last good checkpoint and the results survive ----------------------------
@contextmanager
def full_disk(monkeypatch, when):
    """Writes for which ``when(path)`` is true fail with ENOSPC, as on a full disk."""
    real = atomic.atomic_write

    @contextmanager
    def failing(path):
        if not when(Path(path)):
            with real(path) as fh:
                yield fh
            return
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(path))

    monkeypatch.setattr(atomic, "atomic_write", failing)
    yield
    monkeypatch.setattr(atomic, "atomic_write", real)


def hydra_on_a_full_disk(monkeypatch) -> None:
    """Hydra's own writes (its .hydra/*.yaml, hydra.core.utils._save_config) fail with ENOSPC."""

    def no_space(path, mode="r", *args, **kwargs):
        if any(m in mode for m in "wax+"):
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(path))
        return open(path, mode, *args, **kwargs)

    monkeypatch.setattr(hydra.core.utils, "open", no_space, raising=False)


@pytest.mark.parametrize("exists", [True, False], ids=["folder exists", "new folder"])
def test_a_disk_full_from_the_start_is_one_line_before_hydra_writes(tmp_path, monkeypatch, exists):
    """A disk 100 % full when the command starts was a 10-line traceback from Hydra's _save_config:
    the command line writes (and removes) a file of the size of Hydra's first files once it holds
    the folder's lock, and stops in one line; the folder holds what it held (and the lock file)."""
    run_dir = tmp_path / "run"
    if exists:
        run_dir.mkdir()
        (run_dir / "notes.txt").write_text("the user's notes\n")
    before = snapshot(run_dir)
    hydra_on_a_full_disk(monkeypatch)
    argv = ["+strategy=scratch", "+experiment=smoke", f"hydra.run.dir={run_dir}"]
    with full_disk(monkeypatch, lambda p: True):
        message = single_line(exit_message(monkeypatch, uav_tl.train.main, *argv))
    assert message.startswith("uav-tl: no space left to write ") and f"run folder {run_dir}" in message, message
    assert "free some space or choose another hydra.run.dir" in message
    assert {k: v for k, v in snapshot(run_dir).items() if k != ".lock"} == before
    FolderLock(run_dir).acquire().release()  # the lock was let go


@pytest.mark.slow
def test_a_full_disk_mid_run_keeps_the_last_good_checkpoint_and_resumes(tmp_path, monkeypatch):
    cfg = small_config(max_episodes=120, checkpoint_every_s=0.0)
    saves = []

    def second_checkpoint_on(path):
        saves.append(path.name)
        return path.name == "checkpoint.pt" and saves.count("checkpoint.pt") >= 2

    exp = Experiment(cfg, tmp_path)
    with full_disk(monkeypatch, second_checkpoint_on):
        with pytest.raises(StorageError) as err:
            exp.run()
    message = single_line(str(err.value))
    good = torch.load(tmp_path / "checkpoint.pt", weights_only=True)["counters"]["episodes"]
    assert f"no space left to write {tmp_path / 'checkpoint.pt'} (needs " in message
    assert f"The last good checkpoint {tmp_path / 'checkpoint.pt'} (episode {good}) is intact" in message
    assert not list(tmp_path.glob(".*.tmp"))  # no half-written file left behind

    cfg.resume = True
    results = Experiment(cfg, tmp_path).run()  # space again: the run goes on from that checkpoint
    assert results["counters"]["episodes"] >= 120 > good
    assert json.loads((tmp_path / "results.json").read_text())["counters"] == results["counters"]


@pytest.mark.slow
def test_a_full_disk_at_the_end_names_the_result_and_resume_writes_it(tmp_path, monkeypatch):
    cfg = small_config(max_episodes=60, checkpoint_every_s=0.0)
    exp = Experiment(cfg, tmp_path)
    with full_disk(monkeypatch, lambda p: p.name == "results.json"):
        with pytest.raises(StorageError) as err:
            exp.run()
    message = single_line(str(err.value))
    assert f"no space left to write {tmp_path / 'results.json'}" in message and "T_adapt = " in message
    assert "rerun with resume=true" in message and not (tmp_path / "results.json").exists()
    cfg.resume = True
    results = Experiment(cfg, tmp_path).run()  # the last checkpoint is of the finished run: its results only
    assert (tmp_path / "results.json").exists() and results["counters"]["episodes"] >= 60


# --- checkpoints -----------------------------------------------------------------------------
def test_resuming_with_another_config_is_refused_and_the_checkpoint_kept(tmp_path):
    exp = Experiment(small_config(), tmp_path)
    exp.save()
    exp.close()
    before = snapshot(tmp_path)
    cfg = small_config()
    cfg.resume, cfg.agent.gamma = True, 0.9
    with pytest.raises(CheckpointError, match=r"another config \(agent.gamma: 0.995 -> 0.9\)") as err:
        Experiment(cfg, tmp_path)
    single_line(str(err.value))
    assert snapshot(tmp_path) == before


@pytest.mark.parametrize("damage", ["truncated", "garbage", "empty"])
def test_a_corrupt_checkpoint_is_one_line_and_left_alone(tmp_path, damage):
    ckpt = tmp_path / "checkpoint.pt"
    tmp_path.mkdir(exist_ok=True)
    data = {"truncated": b"PK\x03\x04" + b"\x00" * 40, "garbage": os.urandom(256), "empty": b""}[damage]
    ckpt.write_bytes(data)
    cfg = small_config()
    cfg.resume = True
    with pytest.raises(CheckpointError, match="is corrupt or unreadable") as err:
        Experiment(cfg, tmp_path)
    single_line(str(err.value))
    assert ckpt.read_bytes() == data


def _without_key(state: dict, path: str) -> None:
    *parents, leaf = path.split(".")
    for key in parents:
        state = state[key]
    del state[leaf]


CHECKPOINT_DAMAGE = [  # a KeyError or TypeError traceback on resume, some once the world was built
    ("rng", lambda s: _without_key(s, "rng"), "rng is missing"),
    ("world", lambda s: _without_key(s, "world"), "world is missing"),
    ("rng.torch", lambda s: _without_key(s, "rng.torch"), "rng.torch is missing"),
    ("episodes as a string", lambda s: s["counters"].update(episodes="12"), "counters.episodes is a str ('12')"),
    ("updates as a bool", lambda s: s["counters"].update(updates=True), "counters.updates is a bool (True)"),
    ("counters as a list", lambda s: s.update(counters=[1, 2]), "counters is a list ([1, 2]), expected dict"),
    ("agent without its loss", lambda s: _without_key(s, "agent.loss"), "cannot be restored: 'loss' is missing"),
    # was one line followed by a 55-line dump of the loss module's tensordict
    (
        "a Q-network weight of the wrong shape",
        lambda s: s["agent"]["loss"].update({"value_network_params.module.0.module.trunk.0.weight": torch.zeros(3, 3)}),
        "cannot be restored: the saved Q-networks do not fit this run's network mlp 33 -> [128, 128] -> 4 "
        "(value_network_params.module.0.module.trunk.0.weight (3, 3) != (128, 33))",
    ),
]


@pytest.mark.parametrize("damage, message", [c[1:] for c in CHECKPOINT_DAMAGE], ids=[c[0] for c in CHECKPOINT_DAMAGE])
def test_a_checkpoint_with_a_part_missing_or_of_the_wrong_type_is_one_line_and_left_alone(tmp_path, damage, message):
    exp = Experiment(small_config(), tmp_path)
    exp.save()
    exp.close()
    ckpt = tmp_path / "checkpoint.pt"
    state = torch.load(ckpt, weights_only=True)
    damage(state)
    torch.save(state, ckpt)
    before = snapshot(tmp_path)
    cfg = small_config()
    cfg.resume = True
    with pytest.raises(CheckpointError) as err:
        Experiment(cfg, tmp_path)
    assert str(ckpt) in single_line(str(err.value)) and message in str(err.value), str(err.value)
    assert snapshot(tmp_path) == before


# --- a diverging run: it finishes and says so --------------------------------------------------
@pytest.mark.parametrize("lr", [1e6, 1e30])
def test_a_diverging_run_stops_learning_finishes_and_says_so(tmp_path, capsys, lr):
    """``agent.lr=1e6`` (or 1e30, both in range) made the td-errors inf and NaN; as priorities they
    overflowed TorchRL's prioritized sampler (a 56-line OverflowError, no results.json). The step
    that meets a loss or td-error that is not finite stops learning before it reaches the optimiser
    or the sampler: the run evaluates, writes results.json with ``diverged`` and its checkpoint,
    and a resumed run gives the same results."""
    cfg = small_config(max_episodes=200)
    cfg.agent.lr = lr
    exp = Experiment(cfg, tmp_path / "run")
    results = exp.run()
    diverged = results["diverged"]
    assert diverged is not None and "not finite" in diverged["reason"] and f"agent.lr={lr:g}" in diverged["reason"]
    assert results["counters"]["episodes"] < 200 and results["counters"]["updates"] == diverged["updates"]
    assert results["final"]["episodes"] == results["counters"]["episodes"]  # evaluated where it stopped
    saved = json.loads((tmp_path / "run" / "results.json").read_text())
    assert saved["diverged"] == diverged and saved["counters"] == results["counters"]
    out = capsys.readouterr().out
    assert f"training diverged at episode {diverged['episodes']}" in single_line(
        next(line for line in out.splitlines() if "diverged" in line)
    )
    priorities = exp.agent.buffer._sampler._sum_tree  # nothing non-finite reached the sampler
    assert np.isfinite(priorities.query(0, len(exp.agent.buffer)))
    exp.agent.buffer.sample()  # and it still samples
    cfg.resume = True
    again = Experiment(cfg, tmp_path / "run").run()  # a diverged run resumed: its results only
    assert again["counters"] == results["counters"] and again["diverged"] == diverged


@pytest.mark.slow
def test_a_diverging_command_line_run_exits_0_and_is_not_registered(tmp_path, monkeypatch, own_library, capsys):
    from uav_tl.library import open_library

    run_dir = tmp_path / "run"
    monkeypatch.setattr(
        sys,
        "argv",
        ["uav-tl", "+strategy=scratch", "+experiment=smoke", "env=oracle", "agent=ddqn", "agent.lr=1e6"]
        + [f"hydra.run.dir={run_dir}"],
    )
    uav_tl.train.main()  # returns: exit status 0
    out = capsys.readouterr().out
    assert "(training DIVERGED at episode" in out and "was NOT registered in the library: training diverged" in out
    results = json.loads((run_dir / "results.json").read_text())
    assert results["diverged"] and "refused" in results["library_entry"]
    library = open_library(own_library)
    assert len(library) == 0 and len(library.history("synthetic_small")) == 1  # the run is in the history
