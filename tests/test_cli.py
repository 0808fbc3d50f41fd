"""The command line exactly as users type it."""

import json
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import exit_message

import uav_tl.train

SMOKE = [
    "+experiment=smoke",
    "train.max_episodes=40",
    "eval.n_pairs=8",
    "eval.every_episodes=20",
    "agent.learning_starts=100",
]


def train(*args, cwd=None, timeout=300):
    return subprocess.run(
        [sys.executable, "-m", "uav_tl.train", *args], capture_output=True, text=True, timeout=timeout, cwd=cwd
    )


@pytest.mark.slow
@pytest.mark.parametrize("strategy_arg", ["+strategy=scratch", "strategy=scratch"])
def test_strategy_forms(tmp_path, strategy_arg):
    out = train(strategy_arg, *SMOKE, f"hydra.run.dir={tmp_path}")
    assert out.returncode == 0, out.stderr[-3000:]
    results = json.loads((tmp_path / "results.json").read_text())
    assert results["strategy"] == "scratch" and results["city"] == "synthetic_small"
    assert (tmp_path / "config.resolved.yaml").is_file() and (tmp_path / ".hydra" / "config.yaml").is_file()
    assert "seed: 0" in (tmp_path / "config.resolved.yaml").read_text()


@pytest.mark.slow
def test_no_strategy_lists_the_choices():
    out = train("city=synthetic_a")
    assert out.returncode != 0
    assert "choose a strategy" in out.stderr and "scratch" in out.stderr


@pytest.mark.parametrize(
    "override, message",
    [
        ("agent.lrr=0.1", "Key 'lrr' not in 'AgentConfig'"),
        ("agent.lr=fast", "could not be converted to Float"),
        ("city=atlantis", "unknown city 'atlantis' (available: "),
        ("+agent.lrr=0.1", "unknown config key(s): agent.lrr"),
        ("env.obs_mode=pixels", "env.obs_mode='pixels' is not one of"),
        ("city.launch_area.cx=-500", "launch area"),
        ("city=york city.altitude=20", "UAV altitude 20 m is outside [40, 200] m"),
        ("city=york radio.channel=magic", "radio.channel='magic' is not one of"),
        ("city=york city.name=atlantis", "unknown city 'atlantis'"),
    ],
)
def test_config_errors_are_clear(tmp_path, monkeypatch, override, message):
    said = exit_message(
        monkeypatch, uav_tl.train.main, "+strategy=scratch", *SMOKE, *override.split(), f"hydra.run.dir={tmp_path}"
    )
    assert message in said and said.startswith("uav-tl: ") and "\n" not in said
    assert not (tmp_path / "checkpoint.pt").exists()


@pytest.mark.slow
def test_a_config_error_is_one_line_on_the_terminal(tmp_path):
    """The same errors as printed by the real process: one line on stderr, no traceback, exit status 1."""
    for override, message in [("agent.lr=fast", "could not be converted to Float"), ("city=atlantis", "unknown city")]:
        out = train("+strategy=scratch", *SMOKE, override, f"hydra.run.dir={tmp_path}")
        assert out.returncode == 1 and message in out.stderr, out.stderr[-2000:]
        assert len(out.stderr.strip().splitlines()) == 1 and "Traceback" not in out.stderr


@pytest.mark.slow
@pytest.mark.parametrize("launcher", [[], ["hydra/launcher=joblib", "hydra.launcher.n_jobs=2"]])
def test_multirun(tmp_path, launcher):
    out = train("-m", "+strategy=scratch", *SMOKE, "seed=0,1", f"hydra.sweep.dir={tmp_path}", *launcher, timeout=600)
    assert out.returncode == 0, out.stderr[-3000:]
    runs = sorted(p.parent.name for p in Path(tmp_path).glob("*/results.json"))
    assert runs == ["synthetic_small-scratch-seed0", "synthetic_small-scratch-seed1"]
    seeds = {json.loads((tmp_path / r / "results.json").read_text())["seed"] for r in runs}
    assert seeds == {0, 1}
