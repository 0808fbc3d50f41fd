"""Strategies (scratch, naive, selection, M_G), transfer mechanics and their command lines."""

import json
import subprocess
import sys

import numpy as np
import pytest
import torch
from conftest import small_config
from torchrl.data import OneHot

from uav_tl.agent import AgentConfig, DDQNAgent, NetworkMismatch
from uav_tl.cities import PAPER_CITIES
from uav_tl.env import WorldConfig
from uav_tl.env.dynamics import obs_dim
from uav_tl.library import LibraryMissing, ModelEntry, SQLiteLibrary
from uav_tl.training import Callback, Experiment
from uav_tl.transfer import ExperimentConfig, FineTune
from uav_tl.transfer.strategies import resolve_start

OBS = obs_dim(WorldConfig().obs_mode, WorldConfig().patch_size)  # the default observation


def weights(seed=0, dim=OBS):
    torch.manual_seed(seed)
    return DDQNAgent(AgentConfig(), dim, OneHot(4)).network_weights()


def add(lib, city, kind="city", seed=0, t_adapt=1000, dim=OBS):
    f = PAPER_CITIES.get(city, PAPER_CITIES["york"])
    return lib.add(
        ModelEntry(
            city=city,
            kind=kind,
            features=f.as_dict(),
            seed=seed,
            t_adapt_episodes=t_adapt,
            network={"obs_dim": dim, "hidden": [128, 128], "n_actions": 4},
        ),
        weights(seed, dim),
    )


@pytest.fixture
def library(tmp_path):
    lib = SQLiteLibrary(tmp_path / "lib")
    for c in ("birmingham", "manchester", "london", "rosslyn"):
        add(lib, c)
    return lib


def cfg_for(city, strategy, **kw):
    """The double DQN on the oracle task (the network of the tests' library entries)."""
    cfg = ExperimentConfig(env=WorldConfig(), agent=AgentConfig())
    cfg.city.name, cfg.city.source = city, "builtin"
    cfg.strategy.name = strategy
    for k, v in kw.items():
        setattr(cfg.strategy if hasattr(cfg.strategy, k) else cfg, k, v)
    return cfg


def test_selection_picks_the_most_similar_city(library):
    start = resolve_start(cfg_for("york", "selection"), PAPER_CITIES["york"], library)
    assert start.entry.city == "manchester" and not start.decision["fallback"]
    assert start.decision["scores"]["manchester"] == pytest.approx(0.716, abs=1e-3)  # docs/method.md §4.3
    assert start.weights is not None and set(start.weights) == set(weights())


def test_below_tau_falls_back_to_the_newest_mg(library):
    with pytest.raises(LibraryMissing, match="no M_G.*build_library"):
        resolve_start(cfg_for("york", "selection", tau=0.99), PAPER_CITIES["york"], library)
    add(library, "synthetic_average", kind="fallback")
    newest = add(library, "synthetic_average", kind="fallback", seed=1)
    start = resolve_start(cfg_for("york", "selection", tau=0.99), PAPER_CITIES["york"], library)
    assert start.decision["fallback"] and start.entry.id == newest.id and start.entry.version == 2
    assert resolve_start(cfg_for("york", "mg"), PAPER_CITIES["york"], library).entry.id == newest.id


def test_naive_forced_source_and_own_city_excluded(library):
    latest = add(library, "york")  # the target's own model is never a transfer source
    assert latest.city == "york"
    assert resolve_start(cfg_for("york", "naive"), PAPER_CITIES["york"], library).entry.city == "rosslyn"
    picked = {
        resolve_start(cfg_for("york", "naive", naive_pick="random", seed=s), None, library).entry.city
        for s in range(12)
    }
    assert len(picked) > 1 and "york" not in picked
    forced = resolve_start(cfg_for("york", "selection", source="london"), PAPER_CITIES["york"], library)
    assert forced.entry.city == "london" and forced.decision == {"forced_source": "london"}
    with pytest.raises(LibraryMissing, match="no library model for that city"):
        resolve_start(cfg_for("york", "naive", source="atlantis"), None, library)


def test_the_start_records_the_library_state_it_picked_from(library, tmp_path):
    """The library's folder, the ids of its entries of the run's network and their digest: the same
    for the same state, another after a model is added; a model of another network is not a candidate."""
    add(library, "ottawa", dim=OBS + 1)  # another observation: another network, never a candidate
    start = resolve_start(cfg_for("york", "selection"), PAPER_CITIES["york"], library)
    state = start.library
    assert state["path"] == str((tmp_path / "lib").resolve())
    assert state["entries"] == [e.id for e in sorted(library.list(), key=lambda e: e.created_at) if e.city != "ottawa"]
    again = resolve_start(cfg_for("york", "naive"), PAPER_CITIES["york"], library).library
    assert again == state and len(state["digest"]) == 64
    add(library, "beijing")
    assert resolve_start(cfg_for("york", "naive"), None, library).library["digest"] != state["digest"]
    assert resolve_start(cfg_for("york", "scratch"), None, None).library is None


def test_naive_records_its_draw(library):
    """The pool in the library's order and, for a random pick, the seed and the index it drew: the
    draw replays from the record alone."""
    latest = resolve_start(cfg_for("york", "naive"), None, library)
    assert latest.decision["naive_pick"] == "latest" and latest.decision["drawn"] == latest.entry.id
    for seed in range(4):
        start = resolve_start(cfg_for("york", "naive", naive_pick="random", seed=seed), None, library)
        d = start.decision
        assert d["pool"] == [e.id for e in library.similarity_entries(start.entry.network)]
        assert d["rng_seed"] == seed and d["pool"][d["index"]] == d["drawn"] == start.entry.id
        assert start.source_info()["drawn"] == start.entry.id  # what results.json's "source" holds
        assert d["index"] == int(np.random.default_rng(d["rng_seed"]).integers(len(d["pool"])))


def test_empty_library_is_a_clear_message(tmp_path):
    for strategy in ("naive", "selection", "mg"):
        with pytest.raises(LibraryMissing, match="python -m uav_tl.build_library"):
            resolve_start(cfg_for("york", strategy), PAPER_CITIES["york"], SQLiteLibrary(tmp_path / "empty"))
    assert resolve_start(cfg_for("york", "scratch"), None, None).entry is None


def test_shape_mismatch_is_one_line(tmp_path):
    cfg = small_config()
    with pytest.raises(NetworkMismatch) as err:
        Experiment(
            cfg,
            tmp_path / "run",
            init_weights=weights(dim=obs_dim("relative", 5)),
            init_label="library model x v1",
        )
    msg = str(err.value)
    assert "library model x v1 does not fit" in msg and "observation mode" in msg and "\n" not in msg


def test_transfer_run_starts_from_the_source_and_measures_the_dip(tmp_path):
    cfg = small_config()
    cfg.finetune.prefill_frames = 600
    src = weights(3)
    seen = {}

    class Watch(Callback):
        def on_setup(self, exp):
            seen["online"] = {k: v.clone() for k, v in exp.agent.net.state_dict().items()}

        def on_batch(self, exp, batch):
            if exp.counters["frames"] <= 600:
                seen.setdefault("updates_in_prefill", 0)
                seen["updates_in_prefill"] += exp.counters["updates"]
                seen["eps_in_prefill"] = exp.agent.epsilon

    # the Python API's transfer run: the weights, and the fine-tuning callback that run_experiment adds
    r = Experiment(
        cfg, tmp_path / "run", callbacks=[FineTune(cfg.finetune), Watch()], init_weights=src, init_label="src"
    ).run()
    assert all(torch.equal(seen["online"][k], src[k]) for k in src)
    assert seen["updates_in_prefill"] == 0 and seen["eps_in_prefill"] == pytest.approx(0.05)
    assert r["curve"][0]["episodes"] == 0  # zero-shot evaluation before fine-tuning
    dip = r["finetune_dip"]
    assert dip["zero_shot_success"] == r["curve"][0]["success_rate"]
    assert dip["dip"] == pytest.approx(dip["zero_shot_success"] - min(p["success_rate"] for p in r["curve"][1:]))


TINY = [
    "train.max_episodes=40",
    "train.num_envs=16",
    "eval.n_pairs=8",
    "eval.every_episodes=20",
    "agent.learning_starts=100",
    "agent.buffer_size=5000",
    "train.progress=false",
]


def train(*args, timeout=300):
    return subprocess.run(
        [sys.executable, "-m", "uav_tl.train", *args], capture_output=True, text=True, timeout=timeout
    )


@pytest.mark.slow
def test_command_lines_exactly_as_typed(tmp_path, own_library):
    out = train("+strategy=selection", "city=ottawa", *TINY, f"hydra.run.dir={tmp_path / 'a'}")
    assert out.returncode != 0 and "Traceback" not in out.stderr
    assert "model library, and it is empty" in out.stderr and "python -m uav_tl.build_library" in out.stderr
    # a library model (rosslyn) and M_G, trained from scratch on tiny budgets
    out = train("+strategy=scratch", "city=rosslyn", *TINY, f"hydra.run.dir={tmp_path / 'b'}")
    assert out.returncode == 0, out.stderr[-2000:]
    out = train(
        "+strategy=scratch",
        "city=synthetic_average",
        "library.register=fallback",
        *TINY,
        f"hydra.run.dir={tmp_path / 'c'}",
    )
    assert out.returncode == 0, out.stderr[-2000:]
    out = train("+strategy=selection", "city=ottawa", *TINY, f"hydra.run.dir={tmp_path / 'd'}")
    assert out.returncode == 0, out.stderr[-2000:]
    r = json.loads((tmp_path / "d" / "results.json").read_text())
    assert r["strategy"] == "selection" and r["source"]["city"] in ("rosslyn", "synthetic_average")
    assert r["finetune_dip"] is not None and r["library_entry"]["city"] == "ottawa"
    # what it could pick from: the two models there were before it (then it registered its own)
    assert r["library"]["path"] == str(own_library.resolve()) and len(r["library"]["entries"]) == 2
    assert r["source"]["id"] in r["library"]["entries"] and r["library_entry"]["id"] not in r["library"]["entries"]
    out = train("strategy=naive", "city=york", "source=rosslyn", *TINY, f"hydra.run.dir={tmp_path / 'e'}")
    assert out.returncode == 0, out.stderr[-2000:]
    assert json.loads((tmp_path / "e" / "results.json").read_text())["source"]["city"] == "rosslyn"
    lib = SQLiteLibrary(own_library)
    assert {e.city for e in lib.list()} == {"rosslyn", "synthetic_average", "ottawa", "york"}
    hist = lib.history()
    assert [h.strategy for h in hist] == ["scratch", "scratch", "selection", "naive"]
    assert hist[-1].source_city == "rosslyn" and hist[-1].zero_shot_success is not None


@pytest.mark.slow
def test_build_library_trains_once_and_skips_what_is_done(tmp_path):
    lib = tmp_path / "lib"
    cmd = [sys.executable, "-m", "uav_tl.build_library", "rosslyn", "--library", str(lib), "--jobs", "2", "--", *TINY]
    out = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr[-2000:]
    assert "1 city model(s) and 1 M_G run(s) to train" in out.stdout
    library = SQLiteLibrary(lib)
    assert [e.city for e in library.list(kind="city")] == ["rosslyn"]
    assert [e.city for e in library.list(kind="fallback")] == ["synthetic_average"]
    again = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    assert again.returncode == 0 and "0 city model(s) and 0 M_G run(s) to train; 1 already there" in again.stdout
    assert len(SQLiteLibrary(lib)) == 2


def test_a_diverged_run_is_not_registered(tmp_path):
    """A run whose final weights hold NaN finishes and says so, but never enters the library."""
    from uav_tl.transfer.strategies import run_experiment

    class Diverge(Callback):
        def on_end(self, exp, results):  # runs before the library recorder
            net = exp.agent.average_net if exp.agent.average_net is not None else exp.agent.net  # what is stored
            with torch.no_grad():
                next(net.parameters()).fill_(float("nan"))

    cfg = small_config(max_episodes=20)
    cfg.strategy.name = "scratch"
    cfg.library.path, cfg.library.register = str(tmp_path / "lib"), "city"
    r = run_experiment(cfg, tmp_path / "run", callbacks=[Diverge()])
    assert "NaN or inf" in r["library_entry"]["refused"]
    assert len(SQLiteLibrary(tmp_path / "lib")) == 0
    assert (tmp_path / "run" / "results.json").exists()
