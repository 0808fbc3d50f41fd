import json
import os
import random
import signal
import subprocess
import sys
import time

import pytest
import torch
from conftest import small_config

from uav_tl.training import CheckpointError, Experiment


@pytest.mark.slow
def test_run_writes_results_and_checkpoint(tmp_path):
    results = Experiment(small_config(), tmp_path).run()
    saved = json.loads((tmp_path / "results.json").read_text())
    assert saved == json.loads(json.dumps(results))
    assert saved["counters"]["episodes"] >= 60 and saved["counters"]["updates"] > 0
    assert saved["curve"] and {"episodes", "success_rate", "regret_ratio", "wall_s"} <= saved["curve"][0].keys()
    assert saved["radio_map"]["channel_model"] == "procedural-log-distance"
    assert (tmp_path / "checkpoint.pt").is_file()


def _fake_evaluations(exp, episodes, passes):
    for ep, ok in zip(episodes, passes):
        exp.counters["episodes"] = ep
        exp.evaluator.evaluate = lambda actor, ok=ok: {
            "success_rate": 1.0 if ok else 0.5,
            "gain_share": 0.8,
            "regret_ratio": 1.02,
            "steps": 1.0,
            "outage_count": 0.0,
            "psi_sum": 0.0,
        }
        exp.evaluate()


def test_t_adapt_is_the_start_of_a_window_of_passes(tmp_path):
    cfg = small_config()
    cfg.eval.every_episodes, cfg.eval.window_episodes = 100, 150
    exp = Experiment(cfg, tmp_path)
    _fake_evaluations(exp, [100, 200, 300, 400, 500, 600], [True, False, True, True, True, True])
    assert exp.convergence["t_adapt_episodes"] == 300  # 300..500 spans the 150-episode window; 100 alone does not
    assert exp.convergence["confirmed_at_episodes"] == 500
    # success alone is not enough: G below the threshold fails, and so does a missing G
    assert not exp.evaluator.meets_criterion({"success_rate": 1.0, "gain_share": 0.3, "regret_ratio": 1.0})
    assert not exp.evaluator.meets_criterion({"success_rate": 1.0, "gain_share": float("nan"), "regret_ratio": 1.0})
    assert not exp.evaluator.meets_criterion({"success_rate": 0.9, "gain_share": 0.9, "regret_ratio": 1.0})


def test_t_adapt_does_not_depend_on_the_evaluation_period(tmp_path):
    """The same pass/fail history seen every 25 or every 100 episodes gives T_adapt within one period."""
    history = lambda ep: ep >= 420  # noqa: E731  (the policy is good from episode 420 on)
    found = {}
    for every in (25, 50, 100):
        cfg = small_config()
        cfg.eval.every_episodes, cfg.eval.window_episodes = every, 200
        exp = Experiment(cfg, tmp_path / str(every))
        eps = list(range(every, 1000, every))
        _fake_evaluations(exp, eps, [history(e) for e in eps])
        found[every] = exp.convergence["t_adapt_episodes"]
    assert all(420 <= t < 420 + every for every, t in found.items()), found


@pytest.mark.slow
def test_existing_checkpoint_is_never_overwritten_without_resume(tmp_path):
    Experiment(small_config(), tmp_path).run()
    before = (tmp_path / "checkpoint.pt").read_bytes()
    with pytest.raises(CheckpointError, match="already holds a checkpoint; pass resume=true"):
        Experiment(small_config(), tmp_path)
    assert (tmp_path / "checkpoint.pt").read_bytes() == before


@pytest.mark.slow
def test_corrupt_checkpoint_and_other_network(tmp_path):
    Experiment(small_config(), tmp_path).run()
    other = small_config()
    other.resume = True
    other.agent.hidden = [64]
    with pytest.raises(
        CheckpointError, match=r"holds a network mlp 33 -> \[128, 128\] -> 4, this run builds mlp 33 -> \[64\] -> 4"
    ):
        Experiment(other, tmp_path)
    ckpt = tmp_path / "checkpoint.pt"
    ckpt.write_bytes(ckpt.read_bytes()[:1000])  # truncated
    cfg = small_config()
    cfg.resume = True
    with pytest.raises(CheckpointError, match="checkpoint .*checkpoint.pt is corrupt or unreadable"):
        Experiment(cfg, tmp_path)


class _RunsCode:
    """A pickled object whose loading would run code (here: create a file)."""

    def __init__(self, marker):
        self.marker = marker

    def __reduce__(self):
        return (open, (str(self.marker), "w"))


@pytest.mark.slow
def test_a_crafted_checkpoint_runs_no_code(tmp_path):
    """A checkpoint is read with torch.load(weights_only=True): an object that would run code on
    unpickling is refused in one line, and nothing runs."""
    import torch

    from uav_tl.training.checkpoint import CHECKPOINT_VERSION

    Experiment(small_config(), tmp_path).run()
    ckpt, marker = tmp_path / "checkpoint.pt", tmp_path / "pwned"
    state = torch.load(ckpt, weights_only=True)  # the library's own checkpoints hold no objects
    assert state["checkpoint_version"] == CHECKPOINT_VERSION
    torch.save({**state, "payload": _RunsCode(marker)}, ckpt)
    cfg = small_config()
    cfg.resume = True
    with pytest.raises(CheckpointError) as err:
        Experiment(cfg, tmp_path)
    assert not marker.exists()
    assert "which a checkpoint may not" in str(err.value) and "\n" not in str(err.value), str(err.value)


def _without_wall_clock(results: dict) -> dict:
    drop = {"wall_s", "t_adapt_wall_s"}
    return {
        "curve": [{k: v for k, v in p.items() if k not in drop} for p in results["curve"]],
        "counters": {k: v for k, v in results["counters"].items() if k not in drop},
        **{k: results[k] for k in ("t_adapt_episodes", "t_adapt_frames", "t_adapt_confirmed_episodes")},
    }


@pytest.mark.slow
def test_a_run_killed_at_a_random_moment_resumes_exactly(tmp_path):
    """kill -9 at a random moment, then resume=true: the curve, the counters and T_adapt equal those of
    the uninterrupted run with the same seed (CPU, one thread). The killed run checkpoints after every
    batch, the uninterrupted one at its default interval: saving changes nothing either."""
    moment = random.Random().uniform(0.0, 3.0)  # seconds after its first checkpoint with updates
    run = [
        sys.executable,
        "-m",
        "uav_tl.train",
        "+strategy=scratch",
        "+experiment=smoke",
        "env=oracle",
        "agent=ddqn",  # the double DQN: its replay buffer, optimiser and target network resume too
        "train.max_episodes=400",
        "eval.every_episodes=25",
        "eval.window_episodes=50",
        "eval.success_threshold=0.2",
        "eval.gain_threshold=-10",
    ]  # a criterion this budget meets, so that T_adapt is compared too
    whole = subprocess.run(run + [f"hydra.run.dir={tmp_path / 'whole'}"], capture_output=True, text=True, timeout=300)
    assert whole.returncode == 0, whole.stderr[-2000:]
    expected = json.loads((tmp_path / "whole" / "results.json").read_text())

    run_dir = tmp_path / "killed"
    cmd = run + [f"hydra.run.dir={run_dir}", "train.checkpoint_every_s=0"]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    ckpt = run_dir / "checkpoint.pt"
    deadline = time.time() + 120
    try:
        while time.time() < deadline:
            time.sleep(0.2)
            if ckpt.exists() and torch.load(ckpt, weights_only=True)["counters"]["updates"] > 0:
                time.sleep(moment)
                break
        else:
            pytest.fail("the run never wrote a checkpoint with updates")
    finally:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
    if (run_dir / "results.json").exists():
        pytest.skip(f"the run finished before the kill at {moment:.2f} s")  # a very slow kill; nothing to compare
    killed = torch.load(ckpt, weights_only=True)["counters"]

    out = subprocess.run(cmd + ["resume=true"], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    resumed = json.loads((run_dir / "results.json").read_text())
    assert 0 < killed["episodes"] < resumed["counters"]["episodes"]
    assert _without_wall_clock(resumed) == _without_wall_clock(expected), f"killed at episode {killed['episodes']}"
    assert expected["t_adapt_episodes"] is not None


@pytest.mark.slow
def test_resume_refuses_another_config(tmp_path):
    Experiment(small_config(), tmp_path).run()
    cfg = small_config(max_episodes=200)  # a bigger budget is a legitimate change
    cfg.resume = True
    Experiment(cfg, tmp_path).close()
    cfg.agent.lr = 0.01
    with pytest.raises(CheckpointError, match=r"another config \(agent.lr: 0.0003 -> 0.01\)"):
        Experiment(cfg, tmp_path)


def test_a_setting_added_since_the_checkpoint_does_not_block_resume():
    """A checkpoint from before a setting existed resumes while the run keeps that setting's default."""
    from uav_tl.training.experiment import config_changes

    old = {"train": {"max_episodes": 5}, "env": {"obs_mode": "patch"}}
    defaults = {"train": {"max_episodes": 5000}, "env": {"obs_mode": "patch", "crop_cells": 31}}
    same = {"train": {"max_episodes": 5}, "env": {"obs_mode": "patch", "crop_cells": 31}}
    assert config_changes(old, same, defaults) == []
    other = {"train": {"max_episodes": 5}, "env": {"obs_mode": "patch", "crop_cells": 21}}
    assert config_changes(old, other, defaults) == ["env.crop_cells: None -> 21"]
    assert config_changes({"env": {"obs_mode": "patch"}}, {"env": {"obs_mode": "crop"}}, defaults) == [
        "env.obs_mode: 'patch' -> 'crop'"
    ]
