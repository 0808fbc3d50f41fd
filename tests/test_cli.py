"""The command line exactly as users type it."""

import copy
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import exit_message

import uav_tl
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
        ("city.launch_area.cx=-500", "city.launch_area [-550, -450] x [10, 110] m lies outside the map [0, 480]"),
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


# Hydra's conventions: what prints instead of running needs no strategy ------------------------------
HEAVY = ("torch", "tensordict", "torchrl", "scipy", "matplotlib", "sionna", "sionna.rt", "mitsuba", "drjit")


def console_script(name: str) -> str:
    """The installed console script (``[project.scripts]``) beside this interpreter."""
    path = Path(sys.executable).parent / name
    found = str(path) if path.is_file() else shutil.which(name)
    if found is None:
        pytest.skip(f"{name} is not installed (pip install -e .)")
    return found


def test_importing_the_command_line_loads_no_heavy_package():
    """``import uav_tl.train`` (what ``--help``, ``--version`` and shell completion pay before Hydra
    starts) reads the typed configs only: no torch, TorchRL, SciPy, Matplotlib or Sionna."""
    code = f"import sys, uav_tl.train; print(' '.join(m for m in {HEAVY!r} if m in sys.modules))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.strip() == "", f"import uav_tl.train loaded {out.stdout.strip()}"


@pytest.mark.parametrize(
    "argv, is_run",
    [
        ([], True),
        (["+strategy=scratch", "city=york"], True),
        (["-m", "+strategy=scratch", "seed=0,1"], True),
        (["--help"], False),
        (["-h"], False),
        (["--hydra-help"], False),
        (["--cfg", "job"], False),
        (["--cfg=job"], False),
        (["-c", "job"], False),
        (["--info"], False),
        (["--info=defaults"], False),
        (["-i", "searchpath"], False),
        (["-sc", "install=bash"], False),
        (["--shell-completion", "query=bash"], False),
    ],
)
def test_only_a_run_needs_a_strategy(argv, is_run):
    assert uav_tl.train.runs(argv) is is_run


def test_version_is_uav_tl_s(monkeypatch, capsys):
    assert exit_message(monkeypatch, uav_tl.train.main, "--version") == "0"
    out = capsys.readouterr().out
    assert out.startswith(f"uav-tl {uav_tl.__version__} (Hydra ") and out.count("\n") == 1


def test_help_without_a_strategy_prints_the_composed_config(monkeypatch, capsys):
    assert exit_message(monkeypatch, uav_tl.train.main, "--help") == "0"
    out = capsys.readouterr().out
    assert "strategy: generalist, mg, naive, scratch, selection, transfer" in out  # the groups
    assert "  gamma: 0.995" in out and "every_episodes: 50" in out  # YAML and schema defaults alike


def test_hydra_lists_groups_without_copying_the_config_store():
    """After :func:`share_config_store`, a deep copy of the structured config source (Hydra makes
    one for every group it lists) shares the ConfigStore instead of copying it, and copies the rest."""
    from hydra.core.config_store import ConfigStore
    from hydra.core.plugins import Plugins
    from hydra.plugins.config_source import ConfigSource

    from uav_tl.cli.hydra_compat import share_config_store

    share_config_store()
    share_config_store()  # idempotent
    (structured,) = [s for s in Plugins.instance().discover(ConfigSource) if s.scheme() == "structured"]
    source = structured(provider="schema", path="structured://")
    copied = copy.deepcopy({"sources": [source]})["sources"][0]
    assert copied is not source and copied.store is ConfigStore.instance() is source.store
    assert (copied.provider, copied.path) == ("schema", "")


@pytest.mark.slow
@pytest.mark.parametrize(
    "argv, expected",
    [
        (["--version"], f"uav-tl {uav_tl.__version__} (Hydra "),
        (["--help"], "strategy: generalist, mg, naive, scratch, selection, transfer"),
        (["--hydra-help"], "Hydra (1."),
        (["--cfg", "job"], "every_episodes: 50"),
        (["--info", "defaults"], "uav_tl_schema"),
        (["-sc", "install=bash"], "complete -o nospace -o default -F hydra_bash_completion uav-tl-train"),
    ],
)
def test_the_console_script_shows_without_a_strategy(argv, expected):
    out = subprocess.run([console_script("uav-tl-train"), *argv], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr[-2000:]
    assert expected in out.stdout and "choose a strategy" not in out.stderr


@pytest.mark.slow
@pytest.mark.parametrize(
    "line, expected",
    [
        ("uav-tl-train +strategy=", ["+strategy=" + s for s in uav_tl.train.strategies()]),
        ("uav-tl-train strategy=s", ["strategy=scratch", "strategy=selection"]),
        ("uav-tl-train +strategy=scratch city=", ["city=" + c for c in ("london", "ottawa", "synthetic_a", "york")]),
        ("uav-tl-train +strategy=scratch city=o", ["city=osm", "city=ottawa"]),
        ("uav-tl-train +strategy=scratch agent.n_", ["agent.n_steps="]),
    ],
)
def test_bash_completion_through_the_console_script(line, expected):
    """What the function ``eval "$(uav-tl-train -sc install=bash)"`` installs asks the command:
    ``COMP_LINE=<the line so far> uav-tl-train -sc query=bash`` prints the candidates."""
    env = {**os.environ, "COMP_LINE": line, "COMP_POINT": str(len(line))}
    out = subprocess.run(
        [console_script("uav-tl-train"), "-sc", "query=bash"], capture_output=True, text=True, timeout=120, env=env
    )
    assert out.returncode == 0, out.stderr[-2000:]
    candidates = out.stdout.split()
    assert set(expected) <= set(candidates), candidates
    word = line.rsplit(" ", 1)[-1]
    assert all(c.startswith(word) for c in candidates), candidates


@pytest.mark.slow
@pytest.mark.parametrize("script", ["uav-tl-reproduce", "uav-tl-continual", "uav-tl-oran"])
def test_every_console_script_tells_its_version(script):
    out = subprocess.run([console_script(script), "--version"], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.startswith(f"uav-tl {uav_tl.__version__} (Hydra ")
