"""The cluster path, tested on this machine: Hydra's ``submitit_local`` launcher (the Slurm
launcher's local twin: the same submitit executor, jobs as local processes) runs a training
multirun and the reproduction; on a cluster ``submitit_slurm`` is the one override that changes.

The reproduction here is the protocol's smallest plan (one library city, M_G, one new city, one
seed: five runs in two stages), killed in its first stage and run again: the runs the launcher
had started stop with it, and the same command finishes the protocol. The smoke reproduction
(tests/test_reproduce.py) runs every stage through the default joblib launcher.
"""

from __future__ import annotations

import importlib.util
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

from uav_tl import CONF_DIR
from uav_tl.cli.config_errors import config_error
from uav_tl.reproduce.config import register
from uav_tl.reproduce.protocol import Protocol, ProtocolError

register()


def env() -> dict:
    """The subprocesses' environment, read at each call: the test's own model library included."""
    return {**os.environ, "WANDB_MODE": "offline", "WANDB_SILENT": "true", "PYTHONUNBUFFERED": "1"}


# two tiny runs: the smoke experiment with 40 episodes, evaluated every 20
TINY = ["+strategy=scratch", "+experiment=smoke", "train.max_episodes=40", "eval.every_episodes=20"]
# the reproduction's smallest plan: library rosslyn (the smallest twin) and M_G, then beijing
SMALL_PLAN = [
    "preset=smoke",
    "tracker=csv",
    "only=[paper]",
    "preset.experiments.paper.library=[rosslyn]",
    "preset.experiments.paper.new_cities=[beijing]",
    "preset.experiments.paper.seeds=[0]",
    "preset.experiments.paper.continual=false",
]


def train(*args: str, cwd: Path, timeout: int = 300) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "uav_tl.train", "-m", *args],
        capture_output=True,
        text=True,
        timeout=timeout,
        cwd=cwd,
        env=env(),
    )


def submitit_jobs(sweep: Path) -> list[Path]:
    """submitit's folder of each job of a sweep (``<sweep>/.submitit/<job id>/``)."""
    return sorted(p for p in (sweep / ".submitit").glob("*") if p.name.isdigit())


def job_log(job: Path) -> str:
    """A submitit job's stdout and stderr (where submitit's own lines go depends on the logging set-up)."""
    return "".join(p.read_text() for p in sorted(job.glob("*_log.*")))


def processes_under(folder: Path) -> list[str]:
    """The command lines of the live processes that name ``folder`` (the launcher's, submitit's
    controllers and their runs all do)."""
    out = []
    for cmdline in Path("/proc").glob("[0-9]*/cmdline"):
        try:
            text = cmdline.read_bytes().replace(b"\0", b" ").decode(errors="replace")
        except OSError:
            continue
        if str(folder) in text:
            out.append(text)
    return out


def reproduction_config(*overrides: str):
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        cfg = compose(config_name="reproduce", overrides=list(overrides))
    return OmegaConf.to_object(cfg)


# ------------------------------------------------------------------ training multirun
@pytest.mark.slow
def test_a_training_multirun_through_submitit_local(tmp_path):
    sweep = tmp_path / "sweep"
    t0 = time.time()
    r = train(
        *TINY,
        "seed=0,1",
        "hydra/launcher=submitit_local",
        "hydra.launcher.timeout_min=10",
        f"hydra.sweep.dir={sweep}",
        cwd=tmp_path,
    )
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-3000:]
    assert "Submitit 'local' sweep output dir" in r.stdout + r.stderr
    for seed in (0, 1):
        run = sweep / f"synthetic_small-scratch-seed{seed}"
        res = json.loads((run / "results.json").read_text())
        assert (res["seed"], res["strategy"], res["city"]) == (seed, "scratch", "synthetic_small")
        assert res["counters"]["episodes"] >= 40  # the default learner (agent=mapping) takes no gradient steps
        assert res["counters"]["evaluations"] >= 1 and res["curve"], res["counters"]
        assert (run / "checkpoint.pt").is_file() and (run / "config.resolved.yaml").is_file()
    # one submitit job per run, each with its log and its pickled result, in the sweep folder
    jobs = submitit_jobs(sweep)
    assert len(jobs) == 2, jobs
    for job in jobs:
        assert (job / f"{job.name}_0_result.pkl").is_file()
        assert "Job completed successfully" in job_log(job)
    # everything under the sweep folder (and the test's own model library), nothing elsewhere
    assert {p.name for p in tmp_path.iterdir()} <= {"sweep", "model-library"}
    print(f"training multirun through submitit_local: {time.time() - t0:.0f} s")


@pytest.mark.slow
def test_a_failed_submitit_job_fails_the_multirun_and_says_why(tmp_path):
    sweep = tmp_path / "sweep"
    r = train(
        *TINY, "seed=0", "agent.gamma=2", "hydra/launcher=submitit_local", f"hydra.sweep.dir={sweep}", cwd=tmp_path
    )
    assert r.returncode != 0
    assert "agent.gamma=2.0 is outside its range (0, 1]" in r.stderr, r.stderr[-3000:]
    assert not list(sweep.glob("*/results.json"))
    (job,) = submitit_jobs(sweep)
    assert "agent.gamma=2.0 is outside its range" in job_log(job)


# ------------------------------------------------------------------ the reproduction
@pytest.mark.slow
def test_the_reproduction_through_submitit_local_stops_when_killed_and_resumes(tmp_path):
    out = tmp_path / "repro"
    smoke = OmegaConf.to_container(OmegaConf.load(CONF_DIR / "preset" / "smoke.yaml").run_overrides)
    run_overrides = ",".join(f"'{o}'" for o in [*smoke, "train.checkpoint_every_s=1"])  # a checkpoint to resume from
    cmd = [
        sys.executable,
        "-m",
        "uav_tl.reproduce",
        *SMALL_PLAN,
        f"preset.run_overrides=[{run_overrides}]",
        f"out={out}",
        "launcher=submitit_local",
        "launcher.timeout_min=20",
        "jobs=3",
    ]
    runs = out / "paper" / "runs"
    t0 = time.time()

    # 1. killed while the library stage's runs train
    log = tmp_path / "killed.log"
    with open(log, "w") as fh:
        proc = subprocess.Popen(cmd, stdout=fh, stderr=subprocess.STDOUT, env=env())
        try:
            deadline = time.time() + 240
            while time.time() < deadline and proc.poll() is None and not list(runs.glob("library-*/checkpoint.pt")):
                time.sleep(0.5)
            assert proc.poll() is None, log.read_text()[-3000:]
            assert list(runs.glob("library-*/checkpoint.pt")), "no library run checkpointed in time"
            proc.send_signal(signal.SIGTERM)
            proc.wait(timeout=120)
            left = processes_under(out)  # at once: nothing of it may outlive it
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
    err = log.read_text()
    assert proc.returncode != 0 and "run the same command again to resume" in err, err[-3000:]
    assert left == [], f"runs outlived the killed reproduction: {left}"
    assert len(submitit_jobs(runs)) >= 1  # the stage went through submitit
    assert not list(runs.glob("beijing-*"))  # the second stage never started
    # the library runs the kill stopped (a loaded machine may let a short one finish in the grace period)
    stopped = 2 - len(list(runs.glob("library-*/results.json")))
    t_kill = time.time() - t0

    # 2. the same command again: the library stage resumes, the protocol finishes
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=600, env=env())
    assert r.returncode == 0, r.stderr[-3000:]
    # the library runs the kill stopped run again (from their checkpoints), then the second stage
    if stopped:
        assert f"paper/library: {stopped} run(s) in" in r.stderr, r.stderr[-2000:]
    assert "paper/beijing: 3 run(s) in" in r.stderr, r.stderr[-2000:]
    results = sorted(runs.glob("*/results.json"))
    assert len(results) == 5, results  # rosslyn, M_G; beijing: scratch, from rosslyn, from M_G
    for path in results:
        res = json.loads(path.read_text())
        assert res["counters"]["episodes"] >= 60 and res["counters"]["evaluations"] >= 2, path
    assert len(submitit_jobs(runs)) >= 5  # every run of the second try was a submitit job
    assert (out / "report.md").is_file() and "## Experiment `paper`" in (out / "report.md").read_text()
    progress = json.loads((out / "progress.json").read_text())
    assert progress["done"] == progress["total"] == 5
    assert processes_under(out) == []
    print(f"reproduction through submitit_local: killed after {t_kill:.0f} s, then {time.time() - t0 - t_kill:.0f} s")


# ------------------------------------------------------------------ the launcher setting
def test_jobs_and_launcher_settings_become_each_launchers_overrides(tmp_path):
    """``jobs`` is joblib's n_jobs, Slurm's array_parallelism and submitit_local's batch; the
    launcher.* settings that are set go to hydra.launcher.*; launcher.overrides win key by key."""
    base = ["preset=smoke", f"out={tmp_path}", "jobs=4"]
    joblib = Protocol(reproduction_config(*base)).launcher_args("paper", "york", 10, 1)
    assert joblib == ["hydra/launcher=joblib", "hydra.launcher.n_jobs=4"]
    local = Protocol(reproduction_config(*base, "launcher=submitit_local", "launcher.timeout_min=30"))
    assert local.launcher_args("paper", "york", 3, 1) == [
        "hydra/launcher=submitit_local",
        "hydra.sweeper.max_batch_size=3",
        "hydra.launcher.name=uav-tl-paper-york",
        "hydra.launcher.timeout_min=30",
    ]
    slurm = Protocol(
        reproduction_config(
            *base,
            "launcher=submitit_slurm",
            "launcher.partition='gpu,cpu'",
            "launcher.mem_gb=8",
            "launcher.overrides=['hydra.launcher.array_parallelism=64','hydra.launcher.constraint=skylake']",
        )
    )
    args = slurm.launcher_args("paper", "york", 10, 2)
    assert args == [
        "hydra/launcher=submitit_slurm",
        "hydra.launcher.cpus_per_task=2",
        "hydra.launcher.name=uav-tl-paper-york",
        "hydra.launcher.mem_gb=8",
        "hydra.launcher.partition='gpu,cpu'",
        "hydra.launcher.array_parallelism=64",
        "hydra.launcher.constraint=skylake",
    ]
    # what the worker's multirun would hand submitit's Slurm executor
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        worker = compose(
            "reproduce_worker", overrides=["run=x", f"runs_dir={tmp_path}", *args], return_hydra_config=True
        )
    launcher = worker.hydra.launcher
    assert (launcher.partition, launcher.array_parallelism, launcher.mem_gb) == ("gpu,cpu", 64, 8)
    assert launcher.submitit_folder == f"{tmp_path}/.submitit/%j"  # submitit's logs beside the runs


@pytest.mark.parametrize(
    "overrides, message",
    [
        (["launcher.partition=gpu"], "launcher.partition is a setting of the submitit launchers; add launcher="),
        (["launcher=submitit_slurm", "launcher.overrides=[partition]"], "'partition' is not an override of hydra.*"),
        (
            ["launcher=submitit_slurm", "launcher.overrides=['hydra.launcher.partiton=gpu']"],
            "Key 'partiton' not in 'SlurmQueueConf'",
        ),
        (["launcher=submitit_slurm", "launcher.timeout_min=0"], "launcher.timeout_min=0 is outside its range >= 1"),
        (
            ["launcher=submitit_slurm", "launcher.overrides=['hydra.launcher.exclude=n1,n2']"],
            "would be a sweep; quote the value: hydra.launcher.exclude='n1,n2'",
        ),
    ],
)
def test_launcher_mistakes_stop_in_one_line(tmp_path, overrides, message):
    with pytest.raises(ProtocolError) as err:
        Protocol(reproduction_config("preset=smoke", f"out={tmp_path}", *overrides))
    assert message in str(err.value) and "\n" not in str(err.value), err.value
    assert not list(tmp_path.iterdir())


def test_an_unknown_launcher_or_a_missing_plugin_is_one_line(tmp_path, monkeypatch):
    error = config_error("reproduce", ["launcher=pbs"])
    assert error == "unknown launcher 'pbs' (available: joblib, submitit_local, submitit_slurm)", error
    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec", lambda name, *a: None if "submitit" in name else real(name, *a))
    with pytest.raises(ProtocolError, match=r"launcher=submitit_slurm needs Hydra's submitit launcher: pip install"):
        Protocol(reproduction_config("preset=smoke", f"out={tmp_path}", "launcher=submitit_slurm"))
