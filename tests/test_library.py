"""The model library: round trip, damage detection, writers killed mid-write, concurrent writers."""

import multiprocessing as mp
import os
import random
import sqlite3
import time

import pytest
import torch

from uav_tl.cities.features import CityFeatures
from uav_tl.library import HistoryRecord, LibraryError, ModelEntry, SQLiteLibrary, open_library
from uav_tl.library.store import network_shapes

FEATURES = CityFeatures(
    area_m2=1.2e6, coverage=0.31, mean_height=18.5, max_height=96.0, n_stations=6, uav_altitude=100.0
)
NETWORK = {"obs_dim": 8, "hidden": [128, 128], "n_actions": 4}


def q_network(seed: int = 0, network: dict = NETWORK) -> dict:
    """Random weights of the dueling Q-network ``network`` declares (the library checks the shapes)."""
    gen = torch.Generator().manual_seed(seed)
    return {k: torch.randn(shape, generator=gen) for k, shape in network_shapes(network).items()}


def entry(city: str, kind: str = "city", **fields) -> ModelEntry:
    return ModelEntry(city=city, kind=kind, features=FEATURES.as_dict(), **{"network": NETWORK, **fields})


def same_bits(a: torch.Tensor, b: torch.Tensor) -> bool:
    return (
        a.dtype == b.dtype
        and a.shape == b.shape
        and torch.equal(a.reshape(-1).view(torch.uint8), b.reshape(-1).view(torch.uint8))
    )


def test_round_trip(tmp_path):
    lib = SQLiteLibrary(tmp_path / "lib")
    slow = lib.add(
        entry(
            "york",
            seed=1,
            t_adapt_episodes=900,
            final_success=0.8,
            config={"lr": 1e-3},
            curve=[{"episode": 100, "success": 0.2}],
            extra={"note": "scratch"},
        ),
        q_network(1),
    )
    fast = lib.add(entry("york", seed=2, t_adapt_episodes=880, final_success=0.7), q_network(2))
    unconverged = lib.add(entry("ottawa", t_adapt_episodes=None, final_success=0.95), q_network(3))  # never converged
    tie = lib.add(entry("beijing", t_adapt_episodes=600, final_success=0.6), q_network(4))
    tie_better = lib.add(entry("beijing", t_adapt_episodes=600, final_success=0.9), q_network(5))

    assert len(lib) == 5 and len(slow.id) == 32 and slow.id != fast.id
    assert (slow.version, fast.version, tie.version) == (1, 2, 1)
    assert slow.weights_sha256 and slow.created_at <= fast.created_at
    assert lib.get(slow.id) == slow and slow.config == {"lr": 1e-3} and slow.curve[0]["success"] == 0.2
    assert [e.id for e in lib.list(city="york")] == [slow.id, fast.id]
    assert [e.city for e in lib.list(kind="city")] == ["york", "york", "ottawa", "beijing", "beijing"]
    assert lib.latest("city", "york") == fast and lib.latest("city") == tie_better
    assert lib.best_for_city("york") == fast
    assert lib.best_for_city("beijing") == tie_better
    assert lib.best_for_city("ottawa") == unconverged and lib.best_for_city("paris") is None  # best it has
    assert [e.id for e in lib.similarity_entries()] == [fast.id, unconverged.id, tie_better.id]
    assert CityFeatures.from_dict(fast.features) == FEATURES

    assert lib.fallback() is None
    m_g1 = lib.add(entry("synthetic_average", kind="fallback", strategy="scratch"), q_network(6))
    m_g2 = lib.add(entry("synthetic_average", kind="fallback", strategy="fedavg", parent_id=m_g1.id), q_network(7))
    assert (m_g1.version, m_g2.version) == (1, 2) and lib.fallback() == m_g2
    assert lib.versions("synthetic_average", "fallback") == [m_g1, m_g2]
    assert lib.get(lib.fallback().parent_id) == m_g1
    assert lib.latest("fallback", "york") is None and lib.similarity_entries()[-1].kind == "city"

    for stored, seed in ((slow, 1), (fast, 2), (m_g2, 7)):
        loaded = lib.load_weights(stored.id)
        assert loaded.keys() == q_network(seed).keys()
        assert all(same_bits(loaded[k], v) for k, v in q_network(seed).items())

    lib.add_history(
        HistoryRecord(
            source_id=fast.id,
            source_city="york",
            target_city="ottawa",
            strategy="full",
            seed=3,
            t_adapt_episodes=750,
            zero_shot_success=0.1,
            final_success=0.9,
            final_regret=0.05,
            similarity=0.81,
            run_dir="runs/a",
            extra={"tau": 0.6},
        )
    )
    lib.add_history(HistoryRecord(target_city="beijing", strategy="scratch", run_dir="runs/b"))
    (ottawa,) = lib.history("ottawa")
    assert ottawa.source_id == fast.id and ottawa.similarity == 0.81 and ottawa.extra == {"tau": 0.6}
    assert ottawa.scratch_baseline_episodes is None and ottawa.created_at > 0
    assert [r.target_city for r in lib.history()] == ["ottawa", "beijing"] and lib.history("york") == []

    reopened = SQLiteLibrary(tmp_path / "lib")
    assert reopened.list() == lib.list() and len(reopened.history()) == 2


def test_weights_keep_dtype_layout_and_bits(tmp_path):
    lib = SQLiteLibrary(tmp_path)
    base = torch.randn(5, 6)  # a transposed view, views sharing its storage, several dtypes
    state = {
        "trunk.0.weight": base.t(),
        "trunk.0.bias": base[0].half(),
        "value.weight": base[1:2],
        "value.bias": torch.tensor([3.5], dtype=torch.float64),
        "advantage.weight": base[2:4].bfloat16(),
        "advantage.bias": base[4, 1:3],  # a view at an offset (integer weights are refused: test_bad_input_oran)
    }
    loaded = lib.load_weights(lib.add(entry("york", network={"obs_dim": 5, "hidden": [6], "n_actions": 2}), state).id)
    assert all(same_bits(loaded[k], v) for k, v in state.items())
    assert loaded["trunk.0.weight"].is_contiguous()


def test_open_library_location(tmp_path, monkeypatch):
    monkeypatch.setenv("UAV_TL_LIBRARY", str(tmp_path / "from_env"))
    assert open_library().root == tmp_path / "from_env"
    monkeypatch.delenv("UAV_TL_LIBRARY")
    monkeypatch.delenv("XDG_DATA_HOME", raising=False)
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    assert open_library().root == tmp_path / "home" / ".local" / "share" / "uav-tl" / "library"
    assert open_library(tmp_path / "explicit").index_path.is_file()


def test_bad_entries_are_refused(tmp_path):
    lib = SQLiteLibrary(tmp_path)
    with pytest.raises(LibraryError, match="kind"):
        lib.add(entry("york", kind="global"), q_network())
    with pytest.raises(LibraryError, match="coverage"):
        lib.add(ModelEntry(city="york", kind="city", features={"area_m2": 1.0}), q_network())
    with pytest.raises(LibraryError, match="config"):
        lib.add(entry("york", config={"fn": print}), q_network())
    with pytest.raises(LibraryError, match="tensors"):
        lib.add(entry("york"), {"w": [1.0, 2.0]})
    with pytest.raises(LibraryError, match="no model 'nope'"):
        lib.get("nope")
    for bad in (float("nan"), float("inf"), -float("inf")):  # a diverged model is never stored
        w = q_network()
        name = next(k for k, v in w.items() if v.is_floating_point())
        w[name] = w[name].clone()
        w[name].view(-1)[0] = bad
        with pytest.raises(LibraryError, match=f"NaN or inf values \\({name}\\)"):
            lib.add(entry("york"), w)
        with pytest.raises(LibraryError, match="NaN or inf"):
            lib.add(entry("synthetic_average", kind="fallback"), w)
    assert len(lib) == 0 and list((tmp_path / "weights").iterdir()) == []


def test_damaged_or_missing_weights(tmp_path):
    lib = SQLiteLibrary(tmp_path)
    damaged, missing = lib.add(entry("york"), q_network(1)), lib.add(entry("york"), q_network(2))
    path = tmp_path / "weights" / f"{damaged.id}.safetensors"
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 0xFF
    data[-1] ^= 0x01
    path.write_bytes(bytes(data))
    with pytest.raises(LibraryError, match="damaged") as err:
        lib.load_weights(damaged.id)
    assert damaged.id in str(err.value) and str(path) in str(err.value) and "\n" not in str(err.value)
    (tmp_path / "weights" / f"{missing.id}.safetensors").unlink()
    with pytest.raises(LibraryError, match=f"{missing.id}.*cannot be read"):
        lib.load_weights(missing.id)


def test_corrupt_foreign_or_newer_index(tmp_path):
    garbage = tmp_path / "garbage"
    garbage.mkdir()
    (garbage / "index.sqlite").write_bytes(b"this is not an sqlite file " * 200)
    with pytest.raises(LibraryError, match="index.sqlite") as err:
        SQLiteLibrary(garbage)
    assert "\n" not in str(err.value)

    mangled = tmp_path / "mangled"
    SQLiteLibrary(mangled).add(entry("york"), q_network())
    index = mangled / "index.sqlite"
    data = index.read_bytes()
    index.write_bytes(data[:100] + random.Random(0).randbytes(len(data) - 100))  # header kept, pages garbage
    with pytest.raises(LibraryError):
        SQLiteLibrary(mangled).list()

    foreign = tmp_path / "foreign"
    foreign.mkdir()
    with sqlite3.connect(foreign / "index.sqlite") as conn:
        conn.execute("CREATE TABLE runs (x)")
    with pytest.raises(LibraryError, match="not a model library"):
        SQLiteLibrary(foreign)

    newer = tmp_path / "newer"
    SQLiteLibrary(newer)
    with sqlite3.connect(newer / "index.sqlite") as conn:
        conn.execute("UPDATE schema_version SET version = 99")
    with pytest.raises(LibraryError, match="schema version 99"):
        SQLiteLibrary(newer)


def test_gc_removes_only_old_orphans(tmp_path):
    lib = SQLiteLibrary(tmp_path)
    kept = lib.add(entry("york"), q_network())
    weights = tmp_path / "weights"
    old_orphan, young_orphan = weights / ("a" * 32 + ".safetensors"), weights / ("b" * 32 + ".safetensors")
    old_tmp = weights / f".{'c' * 32}.safetensors.x1y2.tmp"
    for path in (old_orphan, young_orphan, old_tmp):
        path.write_bytes(b"partial")
    an_hour_ago = time.time() - 3600
    for path in (old_orphan, old_tmp, weights / f"{kept.id}.safetensors"):
        os.utime(path, (an_hour_ago, an_hour_ago))
    assert sorted(lib.gc()) == sorted([old_orphan, old_tmp])
    assert young_orphan.exists() and same_bits(lib.load_weights(kept.id)["trunk.0.bias"], q_network()["trunk.0.bias"])


# ---- processes ------------------------------------------------------------------------------


def _context():
    """Forkserver with torch preloaded: each child starts in milliseconds, not seconds."""
    ctx = mp.get_context("forkserver")
    ctx.set_forkserver_preload(["torch", "uav_tl.library", "uav_tl.agent.network"])  # what add() imports
    return ctx


def _add_forever(root, seed, ready):
    """Add models (two cities) and history records until killed: mostly 1-4 MB, some of a few kB so
    that kills also land inside the index transaction rather than in the weight file."""
    lib, rng = SQLiteLibrary(root), random.Random(seed)
    network_shapes(NETWORK)  # the first add's one-off imports happen before the clock starts
    ready.set()
    while True:
        city = rng.choice(["york", "ottawa"])
        width = rng.randint(512, 1024) if rng.random() < 0.7 else rng.randint(1, 64)  # width**2 floats dominate
        network = {**NETWORK, "hidden": [width, width]}
        stored = lib.add(entry(city, seed=seed, network=network), q_network(rng.randrange(1 << 16), network))
        lib.add_history(HistoryRecord(source_id=stored.id, target_city=city, strategy="scratch", seed=seed))


def _add_n(root, worker, n, start):
    """Wait for the others, then add ``n`` models of one city, each with a history record."""
    start.wait()
    lib = SQLiteLibrary(root)  # the library does not exist yet: all four create it at once
    for i in range(n):
        stored = lib.add(entry("york", seed=worker, extra={"worker": worker, "i": i}), q_network(100 * worker + i))
        lib.add_history(HistoryRecord(source_id=stored.id, target_city="york", strategy="scratch", seed=worker))


def _check_consistent(lib: SQLiteLibrary) -> list[ModelEntry]:
    entries = lib.list()
    for e in entries:
        assert lib.load_weights(e.id)  # verifies the sha256
    for city in {e.city for e in entries}:
        assert [e.version for e in lib.versions(city, "city")] == list(range(1, len(lib.list(city=city)) + 1))
    return entries


@pytest.mark.slow
def test_writer_killed_mid_write_leaves_a_consistent_library(tmp_path):
    ctx, rng, root = _context(), random.Random(1234), tmp_path / "lib"
    SQLiteLibrary(root)
    counts = []
    for round_ in range(12):
        ready = ctx.Event()
        writer = ctx.Process(target=_add_forever, args=(str(root), round_, ready), daemon=True)
        writer.start()
        assert ready.wait(60), "writer did not start"
        time.sleep(rng.uniform(0.0, 0.3))
        writer.kill()  # SIGKILL
        writer.join(10)
        assert writer.exitcode == -9
        lib = SQLiteLibrary(root)
        counts.append(len(_check_consistent(lib)))
        assert counts[-1] - (round_ + 1) <= len(lib.history()) <= counts[-1]  # a kill between model and record
    assert counts[-1] > 5 and counts == sorted(counts)
    lib.gc(min_age_s=0)  # no writer is alive now: every file without a row is an orphan
    assert sorted(p.stem for p in (root / "weights").iterdir()) == sorted(e.id for e in lib.list())


def test_concurrent_writers_get_unique_versions(tmp_path):
    ctx, root, n = _context(), tmp_path / "lib", 10
    start = ctx.Event()
    writers = [ctx.Process(target=_add_n, args=(str(root), w, n, start)) for w in range(4)]
    for w in writers:
        w.start()
    time.sleep(0.2)
    start.set()
    for w in writers:
        w.join(120)
    assert [w.exitcode for w in writers] == [0, 0, 0, 0]
    lib = SQLiteLibrary(root)
    entries = _check_consistent(lib)
    assert len(lib) == 40 and sorted(e.version for e in entries) == list(range(1, 41))
    assert len(lib.history("york")) == 40
    assert sorted((e.extra["worker"], e.extra["i"]) for e in entries) == [(w, i) for w in range(4) for i in range(n)]
    for e in entries:
        expected = q_network(100 * e.extra["worker"] + e.extra["i"])
        assert all(same_bits(lib.load_weights(e.id)[k], v) for k, v in expected.items())
