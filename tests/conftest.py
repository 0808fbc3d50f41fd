import os
from pathlib import Path

import numpy as np
import pytest
import torch

os.environ.setdefault("WANDB_MODE", "offline")
os.environ.setdefault("WANDB_SILENT", "true")
torch.set_num_threads(1)

from uav_tl.radio import Provenance, RadioMap  # noqa: E402


@pytest.fixture(autouse=True)
def own_library(tmp_path, monkeypatch):
    """Every test (and the processes it starts) gets an empty model library of its own."""
    path = tmp_path / "model-library"
    monkeypatch.setenv("UAV_TL_LIBRARY", str(path))
    return path


def make_map(psi: np.ndarray, sinr_db: np.ndarray | None = None, cell: float = 5.0) -> RadioMap:
    psi = np.asarray(psi, dtype=np.float32)
    if sinr_db is None:
        sinr_db = np.where(psi > 0.5, -3.0, 10.0)
    return RadioMap(
        sinr_db=sinr_db,
        psi=psi,
        origin=(0.0, 0.0),
        cell_size=cell,
        altitude=100.0,
        stations=np.array([[0.0, 0.0, 25.0]]),
        provenance=Provenance("hand-made", 450e6),
    )


@pytest.fixture
def flat_map():
    """A 40 x 40 cell (200 m) map with psi = 0 everywhere."""
    return make_map(np.zeros((40, 40)))


def small_config(**train):
    """An ExperimentConfig for a quick run of the double DQN on the oracle task (``env=task
    agent=ddqn``: the world and the learner most tests exercise; the twin task's own tests set
    ``twin_world()`` and ``mapping_agent()``) on a 480 m x 320 m procedural map."""
    from uav_tl.agent import AgentConfig
    from uav_tl.cities import Area
    from uav_tl.cities.catalog import CityConfig
    from uav_tl.env import WorldConfig
    from uav_tl.transfer import ExperimentConfig

    cfg = ExperimentConfig(env=WorldConfig(), agent=AgentConfig())
    cfg.city = CityConfig(
        name="synthetic_small",
        width_m=480,
        height_m=320,
        n_stations=3,
        map_seed=2,
        launch_area=Area(60, 60, 100, 100),
        target_area=Area(360, 200, 200, 200),
    )
    cfg.train.num_envs = 16
    cfg.train.max_episodes = 60
    cfg.train.progress = False
    cfg.agent.learning_starts = 200
    cfg.agent.buffer_size = 5000
    cfg.agent.n_steps = 5
    cfg.eval.every_episodes = 20
    cfg.eval.n_pairs = 16
    for key, value in train.items():
        setattr(cfg.train, key, value)
    return cfg


def library_entry(city: str, network: dict, converged: bool = True):
    """A library entry for a paper city's twin, declaring ``network`` (its weights are added with it)."""
    from uav_tl.cities import PAPER_CITIES
    from uav_tl.library import ModelEntry

    return ModelEntry(
        id="",
        city=city,
        kind="city",
        version=0,
        features=PAPER_CITIES[city].as_dict(),
        config={},
        seed=0,
        strategy="scratch",
        t_adapt_episodes=100 if converged else None,
        final_success=1.0,
        final_regret=1.0,
        curve=[],
        network=network,
        created_at=0.0,
        weights_sha256="",
    )


def poison_default_library(root) -> dict[str, str]:
    """Environment variables under which the user-global model library (the default of
    ``open_library()``, ``$XDG_DATA_HOME`` or ``~/.local/share``) is poisoned: HOME and XDG_DATA_HOME
    point into ``root``, where each default library's index is garbage, so a run that opens it fails
    and one that writes there leaves a trace (:func:`default_library_trace`). The radio-map cache
    stays where it was (it is not the library). Drop ``UAV_TL_LIBRARY`` as well, or it wins."""
    from uav_tl.radio.builder import default_cache_dir

    cache = str(default_cache_dir())
    home, xdg = Path(root) / "home", Path(root) / "xdg"
    for lib in (home / ".local" / "share" / "uav-tl" / "library", xdg / "uav-tl" / "library"):
        lib.mkdir(parents=True)
        (lib / "index.sqlite").write_bytes(b"poison: not a model library; whoever opens it fails\n" * 8)
    return {"HOME": str(home), "XDG_DATA_HOME": str(xdg), "UAV_TL_CACHE": cache}


def default_library_trace(root) -> dict[str, bytes]:
    """Every file and folder under the poisoned default libraries of :func:`poison_default_library`."""
    libs = [Path(root) / "home" / ".local" / "share" / "uav-tl", Path(root) / "xdg" / "uav-tl"]
    return {str(p): (p.read_bytes() if p.is_file() else b"") for lib in libs for p in sorted(lib.rglob("*"))}


def exit_message(monkeypatch, main, *argv: str) -> str:
    """Run a command-line ``main`` in this process (imports done once for many cases) with
    ``argv``; the message it exits with (the tests of the real terminal output run a process)."""
    import sys

    monkeypatch.setattr(sys, "argv", ["uav-tl", *argv])
    with pytest.raises(SystemExit) as err:
        main()
    return str(err.value.code)


# The longest files first: with `-n 2 --dist loadfile` (the README's command) each file runs on one
# worker, in this order, so the two workers finish together instead of one waiting for the
# reproduction at the end. The order within a file is kept.
LONGEST_FIRST = (
    "test_reproduce.py",
    "test_experiment.py",
    "test_transfer.py",
    "test_cluster.py",
    "test_gym.py",
    "test_oran.py",
    "test_learning.py",
    "test_task.py",
    "test_cities_cli.py",
    "test_cli.py",
    "test_own_city.py",
    "test_continual.py",
)


def pytest_collection_modifyitems(config, items):
    rank = {name: i for i, name in enumerate(LONGEST_FIRST)}
    items.sort(key=lambda item: rank.get(item.path.name, len(LONGEST_FIRST)))
