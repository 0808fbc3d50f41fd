import json
import os
import signal
import subprocess
import sys
import time

import pytest
import torch

from conftest import small_config
from uav_tl.training import CheckpointError, Experiment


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
        exp.evaluator.evaluate = lambda actor, ok=ok: {"success_rate": 1.0 if ok else 0.5, "gain_share": 0.8,
                                                      "regret_ratio": 1.02, "steps": 1.0, "outage_count": 0.0,
                                                      "psi_sum": 0.0}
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


def test_existing_checkpoint_is_never_overwritten_without_resume(tmp_path):
    Experiment(small_config(), tmp_path).run()
    before = (tmp_path / "checkpoint.pt").read_bytes()
    with pytest.raises(CheckpointError, match="already holds a checkpoint; pass resume=true"):
        Experiment(small_config(), tmp_path)
    assert (tmp_path / "checkpoint.pt").read_bytes() == before


def test_corrupt_checkpoint_and_other_network(tmp_path):
    Experiment(small_config(), tmp_path).run()
    other = small_config()
    other.resume = True
    other.agent.hidden = [64]
    with pytest.raises(CheckpointError, match=r"holds a network 33 -> \[128, 128\] -> 4, this run builds 33 -> \[64\] -> 4"):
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


def test_killed_run_resumes_with_its_counters(tmp_path):
    run_dir = tmp_path / "run"
    cmd = [sys.executable, "-m", "uav_tl.train", "+strategy=scratch", "+experiment=smoke",
           f"hydra.run.dir={run_dir}", "train.checkpoint_every_s=0.5", "train.max_episodes=100000",
           "train.stop_on_convergence=false"]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    ckpt = run_dir / "checkpoint.pt"
    deadline = time.time() + 120
    try:
        while time.time() < deadline:
            time.sleep(0.5)
            if ckpt.exists():
                state = torch.load(ckpt, weights_only=False)
                if state["counters"]["updates"] > 0 and state["curve"]:
                    break
        else:
            pytest.fail("the run never wrote a checkpoint with updates")
    finally:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
    killed = torch.load(ckpt, weights_only=False)["counters"]
    assert not (run_dir / "results.json").exists()

    more = killed["episodes"] + 100
    out = subprocess.run(cmd[:-2] + [f"train.max_episodes={more}", "resume=true"], capture_output=True, text=True,
                         timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    results = json.loads((run_dir / "results.json").read_text())
    c = results["counters"]
    assert c["episodes"] >= more > killed["episodes"]
    assert c["frames"] > killed["frames"] and c["updates"] > killed["updates"]
    assert c["wall_s"] > killed["wall_s"]
    episodes = [p["episodes"] for p in results["curve"]]
    assert episodes == sorted(episodes) and episodes[0] <= killed["episodes"]  # the curve before the kill is kept


def test_resume_refuses_another_config(tmp_path):
    Experiment(small_config(), tmp_path).run()
    cfg = small_config(max_episodes=200)  # a bigger budget is a legitimate change
    cfg.resume = True
    Experiment(cfg, tmp_path)
    cfg.agent.lr = 0.01
    with pytest.raises(CheckpointError, match=r"another config \(agent.lr: 0.0003 -> 0.01\)"):
        Experiment(cfg, tmp_path)
