"""The reproduction and the benchmarks never read the user-global model library.

What a run picks from decides what it measures (``naive`` takes the newest model, ``selection`` the
most similar), so the protocol and the benchmarks keep their libraries under their own output
folders. These tests poison the default library (``$XDG_DATA_HOME/uav-tl/library`` and
``~/.local/share/uav-tl/library``: an index that is not a database) and check that it is never opened;
``tests/test_reproduce.py`` runs the smoke reproduction under the same poison.
"""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import default_library_trace, poison_default_library
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

from uav_tl import CONF_DIR
from uav_tl.library import LibraryError, open_library
from uav_tl.reproduce.config import register
from uav_tl.reproduce.protocol import ExperimentRun, Protocol, StagePlan

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture
def poisoned(tmp_path, monkeypatch):
    """This process and the ones it starts see the poisoned default library; yields its root."""
    root = tmp_path / "poison"
    for key, value in poison_default_library(root).items():
        monkeypatch.setenv(key, value)
    monkeypatch.delenv("UAV_TL_LIBRARY", raising=False)
    before = default_library_trace(root)
    yield root
    assert default_library_trace(root) == before, "the user-global library was opened"


def test_the_poison_is_where_the_default_library_is(poisoned, monkeypatch):
    """So that the other tests can fail: opening the default library fails under the poison, with
    XDG_DATA_HOME set and without it (then ~/.local/share)."""
    for xdg in (True, False):
        if not xdg:
            monkeypatch.delenv("XDG_DATA_HOME")
        with pytest.raises(LibraryError, match="not a database") as err:
            open_library(read_only=True)  # read-only: opening it writes nothing there
        assert str(poisoned / ("xdg" if xdg else "home")) in str(err.value)


def test_every_run_of_the_protocol_names_its_own_library(poisoned, tmp_path):
    """The run configs of every stage and the CL command carry the experiment's library, under the
    protocol's output folder: none falls back to the default."""
    register()
    out = tmp_path / "out"
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        cfg = compose(config_name="reproduce", overrides=["preset=smoke", f"out={out}", "tracker=csv"])
    protocol = Protocol(OmegaConf.to_object(cfg))
    specs = []
    for name, exp in protocol.preset.experiments.items():
        er = ExperimentRun(protocol, name, exp)
        sources = [{"city": c, "id": f"id-{c}", "converged": True} for c in exp.library]
        plan = StagePlan(
            city=exp.new_cities[0],
            sources=sources,
            mg_id="id-mg",
            decision={"chosen": exp.library[0], "chosen_id": f"id-{exp.library[0]}", "fallback": False},
            naive={str(s): exp.library[-1] for s in exp.seeds},
        )
        mine = er.lib_specs + er.generalist_specs + er.stage_specs(plan)
        assert {s.config["library"]["path"] for s in mine} == {str(er.library_path)}
        assert f"library_path={er.library_path}" in " ".join(er.cl_command(exp.new_cities[0], er.root / "cl"))
        specs += mine
    assert specs and all(Path(s.config["library"]["path"]).is_relative_to(out) for s in specs)


@pytest.mark.slow
def test_a_benchmark_run_never_opens_the_default_library(poisoned, tmp_path):
    """benchmarks/converge.py trains (one tiny run) without a library of its own: it never opens one."""
    env = {**os.environ, "WANDB_MODE": "offline"}
    args = ["--seeds=1", "--cities=york", "--max-episodes=40", "--max-wall-s=60", "--jobs=1", f"--out={tmp_path}"]
    cmd = [sys.executable, str(ROOT / "benchmarks" / "converge.py"), *args]
    out = subprocess.run(cmd, capture_output=True, text=True, timeout=600, env=env, cwd=tmp_path)
    assert out.returncode == 0, out.stderr[-3000:]
    assert json.loads(out.stdout.strip().splitlines()[-1]), out.stdout[-2000:]
