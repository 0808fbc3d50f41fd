"""Nothing bad gets in, nothing is lost: the library refuses models that do not fit their declared
network or claim impossible metrics (from training and O-RAN uploads alike), the O-RAN service
answers a damaged or missing weight file with a 409 or 503, refuses to start on a damaged
database, and serves a read-only library. Every refusal is one line and changes nothing stored."""

import base64
import json
import os
import random
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
import safetensors.torch
import torch
from fastapi.testclient import TestClient

from uav_tl.cities import PAPER_CITIES
from uav_tl.library import HistoryRecord, LibraryError, ModelEntry, SQLiteLibrary
from uav_tl.library.store import ReadOnlyLibrary, network_shapes
from uav_tl.oran import ORAN, ORANConfig, create_app
from uav_tl.oran.a1 import MODEL_SELECTION, PolicyStore
from uav_tl.oran.jobs import JobStore

TOKEN = "test-token-0123"
AUTH = {"Authorization": f"Bearer {TOKEN}"}
NET = {"obs_dim": 4, "hidden": [8], "n_actions": 4}  # tiny: these tests are about checks, not learning
CITIES = ("birmingham", "manchester", "london")


def weights(network=NET, seed=0) -> dict:
    gen = torch.Generator().manual_seed(seed)
    return {k: torch.randn(shape, generator=gen) for k, shape in network_shapes(network).items()}


def entry(city="york", kind="city", **fields) -> ModelEntry:
    fields = {
        "features": PAPER_CITIES.get(city, PAPER_CITIES["york"]).as_dict(),
        "network": NET,
        "t_adapt_episodes": 500,
        **fields,
    }
    return ModelEntry(city=city, kind=kind, **fields)


def stored(lib: SQLiteLibrary) -> tuple:
    """What the library holds: its entries, its history, its files with their bytes."""
    files = {
        p.relative_to(lib.root).as_posix(): p.read_bytes()
        for p in sorted(lib.root.rglob("*"))
        if p.is_file() and "oran" not in p.parts and not p.name.endswith(("-wal", "-shm"))
    }
    return lib.list(), lib.history(), files


def one_line(message: str) -> str:
    assert message and "\n" not in message and "Traceback" not in message, message
    return message


@pytest.fixture
def library(tmp_path):
    lib = SQLiteLibrary(tmp_path / "lib")
    for i, city in enumerate(CITIES):
        lib.add(entry(city, seed=i), weights(seed=i))
    lib.add(entry("synthetic_average", kind="fallback", t_adapt_episodes=None), weights(seed=9))
    return lib


def config(lib, **kw):
    return ORANConfig(library=str(lib.root), token=TOKEN, run_jobs=False, freeze_gc=False, **kw)


@pytest.fixture
def client(library):
    with ORAN(config(library)) as oran, TestClient(create_app(oran)) as c:
        yield c


# 1. every model that enters the library is checked ----------------------------------------------
def test_network_shapes_are_the_dueling_q_networks():
    from uav_tl.agent.network import DuelingQNetwork

    for sig in (
        NET,
        {"obs_dim": 77, "hidden": [128, 128], "n_actions": 4},
        {"obs_dim": 3, "hidden": [], "n_actions": 2},
    ):
        with torch.device("meta"):
            net = DuelingQNetwork(sig["obs_dim"], sig["n_actions"], sig["hidden"])
        assert network_shapes(net.signature()) == {k: tuple(v.shape) for k, v in net.state_dict().items()}


def _without(w, key):
    return {k: v for k, v in w.items() if k != key}


def _as(dtype, big: bool = False) -> dict:
    """The weights in another dtype; ``big``: one float64 value that is inf as the network's float32."""
    w = {k: v.to(dtype) for k, v in weights(seed=7).items()}
    if big:
        w["value.weight"][0, 0] = 1e300
    return w


# weights that no network may hold: checked as its float32, whatever door they come through
BAD_VALUES = [
    (_as(torch.float64, big=True), "NaN or inf values (value.weight) as the network's float32"),
    (
        _as(torch.int32),
        "must be floating-point tensors (float16, bfloat16, float32, float64), not advantage.bias (int32)",
    ),
    (_as(torch.float8_e4m3fn), "not advantage.bias (float8_e4m3fn)"),
    (_as(torch.bool), "not advantage.bias (bool)"),
]


BAD_WEIGHTS = [
    (weights({**NET, "hidden": [16]}), r"trunk\.0\.weight has shape \(16, 4\), expected \(8, 4\)"),
    (_without(weights(), "advantage.bias"), r"advantage\.bias is missing \(expected shape \(4,\)\)"),
    ({**weights(), "extra.weight": torch.zeros(2)}, r"extra\.weight \(shape \(2,\)\) is not in the network"),
    ({"net.0.weight": torch.zeros(8, 4)}, r"trunk\.0\.weight is missing .* \(and 6 more\)"),
]
BAD_ENTRIES = [
    ({"network": {}}, "has no network signature"),
    ({"network": {"obs_dim": 0, "hidden": [8], "n_actions": 4}}, "must be positive integers"),
    ({"network": {**NET, "hidden": [8.5]}}, "must be positive integers"),
    ({"t_adapt_episodes": -1}, "t_adapt_episodes must be None or an integer >= 0"),
    ({"t_adapt_episodes": 2.5}, "t_adapt_episodes must be None or an integer >= 0"),
    ({"final_success": 1.5}, r"final_success must be None or a number in \[0, 1\]"),
    ({"final_success": float("nan")}, "final_success must be"),
    ({"final_regret": -0.1}, "final_regret must be None or a finite number >= 0"),
    ({"final_regret": float("inf")}, "final_regret must be"),
    ({"seed": "3"}, "seed must be an integer"),
    ({"seed": True}, "seed must be an integer"),
    ({"features": {**PAPER_CITIES["york"].as_dict(), "coverage": float("nan")}}, "feature coverage must be a finite"),
    ({"features": {**PAPER_CITIES["york"].as_dict(), "area_m2": "big"}}, "feature area_m2 must be a finite"),
]


@pytest.mark.parametrize("kind", ["city", "fallback"])
def test_the_library_refuses_models_that_do_not_fit_or_claim_the_impossible(library, kind):
    before = stored(library)
    for w, message in BAD_WEIGHTS:
        with pytest.raises(LibraryError, match=message) as err:
            library.add(entry("york", kind=kind), w)
        assert "do not fit the network" in one_line(str(err.value))
    for fields, message in BAD_ENTRIES:
        with pytest.raises(LibraryError, match=message) as err:
            library.add(entry("york", kind=kind, **fields), weights())
        one_line(str(err.value))
    assert stored(library) == before
    made = library.add(
        entry(
            "york",
            kind=kind,
            seed=np.int64(3),
            t_adapt_episodes=np.int32(7),
            final_success=np.float32(0.5),
            final_regret=torch.tensor(0.25),
        ),
        weights(),
    )
    again = library.get(made.id)  # numpy / torch scalars are fine, and stored as Python numbers
    assert (again.seed, again.t_adapt_episodes, again.final_success, again.final_regret) == (3, 7, 0.5, 0.25)
    assert type(again.seed) is int and type(again.final_success) is float


def test_the_library_checks_weight_values_as_the_networks_float32(library):
    """Registration refuses what an upload refuses: 1e300 in float64 (inf once cast to the network's
    float32), integer, boolean and float8 tensors; the standard float dtypes are fine."""
    before = stored(library)
    for w, message in BAD_VALUES:
        with pytest.raises(LibraryError) as err:
            library.add(entry("york"), w)
        assert message in one_line(str(err.value))
    assert stored(library) == before
    for dtype in (torch.float16, torch.bfloat16, torch.float64):
        made = library.add(entry("york"), _as(dtype))
        assert library.load_weights(made.id)["value.weight"].dtype == dtype


def _replace_weight_file(library, model_id: str, data: bytes) -> None:
    """The weight file swapped for ``data``, and its sha256 in the index fixed up to match."""
    import hashlib
    import sqlite3

    (library.weights_dir / f"{model_id}.safetensors").write_bytes(data)
    with sqlite3.connect(library.index_path) as conn:
        conn.execute("UPDATE models SET weights_sha256 = ? WHERE id = ?", (hashlib.sha256(data).hexdigest(), model_id))


@pytest.mark.parametrize("which", range(len(BAD_VALUES)), ids=["1e300 float64", "int32", "float8", "bool"])
def test_a_weight_file_that_fails_the_check_at_load_is_refused_whatever_its_sha256(library, client, which):
    """A library file whose weights no network may hold, with a sha256 that matches: loading it (the
    naive strategy's start, a TL job's source), serving it (a dispatch) and reading its bytes are
    refused in one line; the file is left for inspection. Before, naive trained on it and crashed."""
    from uav_tl.library.store import DamagedWeights
    from uav_tl.transfer import ExperimentConfig
    from uav_tl.transfer.strategies import resolve_start

    bad, message = BAD_VALUES[which]
    victim = library.list(kind="city")[-1]  # the newest: naive's pick
    _replace_weight_file(library, victim.id, safetensors.torch.save(bad))
    files = lambda: {p.name: p.read_bytes() for p in library.weights_dir.iterdir()}  # noqa: E731
    before = library.list(), files()
    for load in (library.load_weights, library.weights_bytes):
        with pytest.raises(DamagedWeights) as err:
            load(victim.id)
        assert f"weights of model {victim.id}" in one_line(str(err.value)) and message in str(err.value)
    cfg = ExperimentConfig()
    cfg.city.name, cfg.city.source, cfg.strategy.name = "ottawa", "builtin", "naive"
    with pytest.raises(DamagedWeights, match="are refused"):
        resolve_start(cfg, PAPER_CITIES["ottawa"], library, network=NET)
    r = client.get(f"/near-rt/models/{victim.id}/weights")
    assert r.status_code == 409 and message in one_line(r.json()["detail"])
    assert (library.list(), files()) == before  # the file is left as it is, for inspection


@pytest.mark.parametrize("what", ["/dev/zero", "a FIFO", "a folder", "a huge file"])
def test_a_weight_file_that_is_not_a_bounded_regular_file_is_refused_before_it_is_read(library, tmp_path, what):
    """A weight file replaced by a symlink to /dev/zero was read until MemoryError: only a regular
    file no larger than its network's parameters in float64 (plus a header) is read and hashed."""
    from uav_tl.library.sqlite import max_weights_bytes
    from uav_tl.library.store import DamagedWeights

    victim = library.list(kind="city")[0]
    path = library.weights_dir / f"{victim.id}.safetensors"
    path.unlink()
    if what == "/dev/zero":
        path.symlink_to("/dev/zero")
    elif what == "a FIFO":
        os.mkfifo(path)  # opened without blocking: no writer needed
    elif what == "a folder":
        path.mkdir()
    else:
        with open(path, "wb") as fh:
            fh.truncate(max_weights_bytes(victim.network) + 1)  # sparse: no disk used
    for load in (library.load_weights, library.weights_bytes):
        with pytest.raises(DamagedWeights) as err:
            load(victim.id)
        detail = one_line(str(err.value))
        assert "cannot be read" in detail and ("not a regular file" in detail or "more than the" in detail), detail
    assert max_weights_bytes(victim.network) < 64 * 1024 + 8 * 200 + 10 * 1024  # NET: 76 parameters


def test_a_training_run_whose_model_does_not_fit_is_recorded_as_refused(library, capsys):
    from uav_tl.transfer import ExperimentConfig
    from uav_tl.transfer.strategies import LibraryRecorder, StartingPoint

    before = stored(library)[0]
    for signature, final, message in (
        ({**NET, "hidden": [16]}, {"success_rate": 0.5}, "do not fit the network"),
        (NET, {"success_rate": 1.5}, "final_success must be"),
    ):
        cfg = ExperimentConfig()
        cfg.city.name = "york"
        agent = SimpleNamespace(network_weights=weights, network_signature=lambda s=signature: s)
        exp = SimpleNamespace(cfg=cfg, agent=agent, run_dir=Path("runs/x"))
        results = {"final": final, "t_adapt_episodes": 300, "curve": [], "finetune_dip": None}
        LibraryRecorder(library, StartingPoint("scratch"), PAPER_CITIES["york"]).on_saved(exp, results)
        assert message in one_line(results["library_entry"]["refused"])
        assert "NOT registered" in capsys.readouterr().out
    assert library.list() == before and len(library.history("york")) == 2  # the runs are in the history


def _upload(**kw) -> dict:
    w = kw.pop("weights", None) or weights(seed=7)
    return {
        "city": "beijing",
        "features": PAPER_CITIES["beijing"].as_dict(),
        "network": NET,
        "weights_safetensors_b64": base64.b64encode(safetensors.torch.save(w)).decode(),
        **kw,
    }


def _nan_weights():
    w = weights(seed=7)
    w["value.weight"] = torch.full_like(w["value.weight"], float("nan"))
    return w


def _inf_weights():
    w = weights(seed=7)
    w["trunk.0.bias"][3] = -float("inf")
    return w


BAD_UPLOADS = [
    ({"weights": _nan_weights()}, "NaN or inf values (value.weight)"),
    ({"weights": _inf_weights()}, "NaN or inf values (trunk.0.bias)"),
    ({"weights": weights({**NET, "hidden": [16]})}, "trunk.0.weight has shape (16, 4), expected (8, 4)"),
    ({"network": {**NET, "n_actions": 5}}, "advantage.weight has shape (4, 8), expected (5, 8)"),
    ({"weights": _without(weights(), "value.bias")}, "value.bias is missing"),
    ({"weights": {**weights(), "extra": torch.zeros(3)}}, "extra (shape (3,)) is not in the network"),
    ({"t_adapt_episodes": -1}, "body.t_adapt_episodes: Input should be greater than or equal to 0"),
    ({"t_adapt_episodes": 1.5}, "body.t_adapt_episodes: Input should be an integer"),
    ({"final_success": 1.01}, "body.final_success: Input should be less than or equal to 1"),
    ({"final_success": float("nan")}, "body.final_success: Input should be a finite number"),
    ({"final_regret": -0.5}, "body.final_regret: Input should be greater than or equal to 0"),
    ({"final_regret": float("inf")}, "body.final_regret: Input should be a finite number"),
    ({"seed": -1}, "body.seed: Input should be greater than or equal to 0"),
    *(({"weights": w}, message) for w, message in BAD_VALUES),  # a float8 upload was a 500, 1e300 stored
]


@pytest.mark.parametrize("kind", ["city", "fallback"])
def test_oran_uploads_that_do_not_fit_or_claim_the_impossible_are_422(client, library, kind):
    before = stored(library)
    for fields, message in BAD_UPLOADS:
        body = json.dumps(_upload(kind=kind, **fields))  # json.dumps writes NaN and Infinity, as some clients do
        r = client.post("/non-rt/library/models", content=body, headers={**AUTH, "content-type": "application/json"})
        assert r.status_code == 422, (fields.keys(), r.text)
        assert message in one_line(r.json()["detail"]), (message, r.json()["detail"])
    assert stored(library) == before
    r = client.post("/non-rt/library/models", json=_upload(kind=kind, final_success=1.0), headers=AUTH)
    assert r.status_code == 201, r.text


@pytest.mark.parametrize("network", [{**NET, "hidden": [16]}, {**NET, "obs_dim": 5}])
def test_dispatched_weights_of_another_shape_are_one_line_when_verified(network):
    """``deploy`` loads the dispatched weights into the UAV's Q-network: weights of another shape
    were torch's multi-line "Error(s) in loading state_dict"."""
    import hashlib

    from uav_tl.oran.deploy import verify_weights
    from uav_tl.oran.errors import ORANError

    data = safetensors.torch.save(weights(network))
    with pytest.raises(ORANError) as err:
        verify_weights(data, hashlib.sha256(data).hexdigest(), NET)
    assert "the dispatched weights do not fit the network" in one_line(str(err.value))
    assert verify_weights(data, hashlib.sha256(data).hexdigest(), network).startswith("verified")


# 2. O-RAN robustness --------------------------------------------------------------------------
def _damage(path: Path, how: str) -> None:
    if how == "flipped byte":
        data = bytearray(path.read_bytes())
        data[len(data) // 2] ^= 0xFF
        path.write_bytes(bytes(data))
    elif how == "unreadable":  # a folder where the file was: read() fails
        path.unlink()
        path.mkdir()
    else:
        path.unlink()


@pytest.mark.parametrize("how, status", [("flipped byte", 409), ("unreadable", 409), ("missing", 503)])
def test_damaged_or_missing_weight_files_are_a_409_or_503(client, library, how, status):
    r = client.post("/near-rt/decisions", json={"city": "york", "features": PAPER_CITIES["york"].as_dict()})
    assert r.status_code == 200, r.text
    decision = r.json()
    model_id = decision["model"]["id"]
    _damage(library.weights_dir / f"{model_id}.safetensors", how)
    before = stored(library)
    for path in (f"/near-rt/models/{model_id}/weights", f"/near-rt/decisions/{decision['decision_id']}/model"):
        r = client.get(path)
        assert r.status_code == status, (path, r.status_code, r.text)
        detail = one_line(r.json()["detail"])
        assert model_id in detail and ("cannot be read" if how != "flipped byte" else "damaged") in detail
    assert stored(library) == before  # the damaged file is left as it is, for inspection
    other = next(e for e in library.list() if e.id != model_id)
    assert client.get(f"/near-rt/models/{other.id}/weights").status_code == 200


def _state(tmp_path, library) -> Path:
    """A state folder whose job and policy databases span many pages."""
    state = tmp_path / "state"
    jobs, policies = JobStore(state / "jobs.sqlite"), PolicyStore(state / "a1.sqlite")
    body = MODEL_SELECTION.validate({"tau": 0.5})
    for i in range(60):
        jobs.submit("tl", {"city": "ottawa", "note": "x" * 400, "i": i})
        policies.put(30001, f"p{i}-{'y' * 100}", body)
    for i in range(60):
        library.add_history(HistoryRecord(target_city="york", strategy="scratch", run_dir="r" * 400, seed=i))
    return state


def _corrupt(path: Path, how: str) -> None:
    data = path.read_bytes()
    rng = random.Random(0)
    if how == "random bytes":
        path.write_bytes(rng.randbytes(len(data)))
    else:  # one page in the middle garbage: the schema still reads, the data does not
        page = 4096
        assert len(data) > 4 * page
        at = (len(data) // page // 2) * page
        path.write_bytes(data[:at] + rng.randbytes(page) + data[at + page :])


@pytest.mark.parametrize("how", ["random bytes", "page-corrupted"])
@pytest.mark.parametrize("name", ["jobs.sqlite", "a1.sqlite", "index.sqlite"])
def test_the_service_refuses_to_start_on_a_damaged_database(tmp_path, library, monkeypatch, name, how):
    import uvicorn

    from uav_tl.oran.__main__ import main

    state = _state(tmp_path, library)
    path = library.index_path if name == "index.sqlite" else state / name
    _corrupt(path, how)
    damaged = path.read_bytes()
    monkeypatch.setattr(uvicorn, "run", lambda *a, **kw: pytest.fail("the service started"))
    with pytest.raises(SystemExit) as err:
        main(["serve", "--library", str(library.root), "--state-dir", str(state), "--token", TOKEN, "--no-jobs"])
    message = one_line(str(err.value.code))
    assert message.startswith("uav-tl: ") and str(path) in message, message
    assert path.read_bytes() == damaged  # nothing was written to it


def _set_column(index: Path, table: str, column: str, text: str, model_id: str | None = None) -> int:
    """The row of ``model_id`` (None: the last row of ``table``) with ``text`` in ``column``, as a
    damaged or hand-edited index holds it; its seq."""
    import sqlite3

    with sqlite3.connect(index) as conn:
        if model_id is None:
            seq = conn.execute(f"SELECT MAX(seq) FROM {table}").fetchone()[0]
        else:
            seq = conn.execute(f"SELECT seq FROM {table} WHERE id = ?", (model_id,)).fetchone()[0]
        conn.execute(f"UPDATE {table} SET {column} = ? WHERE seq = ?", (text, seq))
    return seq


@pytest.mark.parametrize("column", ["features", "network", "extra"])
def test_an_index_row_whose_json_is_broken_is_one_line_naming_the_row(tmp_path, library, monkeypatch, column):
    """SQLite's quick_check passes, but a row's JSON column does not parse: listing the library and
    starting the service were a 55-line JSONDecodeError traceback. One line naming the index, the
    row and the column; the index is left as it is (for inspection and repair)."""
    import uvicorn

    from uav_tl.oran.__main__ import main

    victim = library.list(kind="city")[-1]
    _set_column(library.index_path, "models", column, '{"coverage": 0.3', victim.id)
    import sqlite3

    with sqlite3.connect(library.index_path) as conn:  # SQLite finds nothing wrong
        assert conn.execute("PRAGMA quick_check").fetchall() == [("ok",)]
    damaged = library.index_path.read_bytes()
    reads = (library.list, lambda: library.get(victim.id), library.similarity_entries, library.check)
    for read in reads:
        with pytest.raises(LibraryError) as err:
            read()
        message = one_line(str(err.value))
        assert message.startswith(f"model library index {library.index_path}: model {victim.id} ") and (
            f"its {column} column is not valid JSON" in message
        ), message
    monkeypatch.setattr(uvicorn, "run", lambda *a, **kw: pytest.fail("the service started"))
    with pytest.raises(SystemExit) as err:
        main(
            ["serve", "--library", str(library.root), "--state-dir", str(tmp_path / "s"), "--token", TOKEN, "--no-jobs"]
        )
    message = one_line(str(err.value.code))
    assert message.startswith("uav-tl: model library index ") and victim.id in message and column in message
    assert library.index_path.read_bytes() == damaged


def test_a_history_row_whose_json_is_broken_is_one_line_naming_the_row(library):
    library.add_history(HistoryRecord(target_city="york", strategy="scratch", run_dir="runs/x"))
    seq = _set_column(library.index_path, "history", "extra", "not json")
    with pytest.raises(LibraryError) as err:
        library.history()
    message = one_line(str(err.value))
    assert message.startswith(f"model library index {library.index_path}: history row {seq} ") and (
        "its extra column is not valid JSON" in message
    ), message


def _set_job_params(path: Path, job_id: str, text: str) -> None:
    import sqlite3

    with sqlite3.connect(path) as conn:
        conn.execute("UPDATE jobs SET params = ? WHERE id = ?", (text, job_id))


def _raw_jobs(path: Path) -> list:
    import sqlite3

    with sqlite3.connect(path) as conn:
        return conn.execute("SELECT * FROM jobs ORDER BY seq").fetchall()


def test_a_job_row_whose_params_are_broken_is_listed_as_failed_not_a_500(tmp_path, library):
    """A jobs row whose params column is not valid JSON made ``GET /non-rt/jobs`` a 500 (and every
    listing with it). An operator wants the other jobs listed and the broken one shown: it is
    listed as failed, with no params and an error naming the job store, the job and the column;
    the row itself is not rewritten by a read."""
    state = tmp_path / "state"
    store = JobStore(state / "jobs.sqlite")
    bad, good = store.submit("tl", {"city": "ottawa"}), store.submit("tl", {"city": "york"})
    _set_job_params(store.path, bad.id, '{"city": "ottawa"')
    before = _raw_jobs(store.path)
    cfg = ORANConfig(library=str(library.root), state_dir=str(state), token=TOKEN, run_jobs=False, freeze_gc=False)
    with ORAN(cfg) as oran, TestClient(create_app(oran)) as client:
        r = client.get("/non-rt/jobs")
        assert r.status_code == 200, r.text
        listed = {j["id"]: j for j in r.json()}
        assert listed[good.id]["params"] == {"city": "york"} and listed[good.id]["state"] == "queued"
        for shown in (listed[bad.id], client.get(f"/non-rt/jobs/{bad.id}").json()):
            assert shown["state"] == "failed" and shown["params"] == {}
            error = one_line(shown["error"])
            assert f"job store {store.path}: job {bad.id} is damaged: its params column is not valid JSON" in error
        assert client.get("/non-rt/jobs", params={"state": "queued"}).status_code == 200
    assert _raw_jobs(store.path) == before


def test_a_queued_job_whose_params_are_broken_fails_without_running(tmp_path, library):
    """The job worker claims it and fails it with the same reason, never starting a worker process;
    its params are left as they were, for inspection."""
    state = tmp_path / "state"
    store = JobStore(state / "jobs.sqlite")
    bad = store.submit("tl", {"city": "ottawa"})
    _set_job_params(store.path, bad.id, "not json")
    cfg = ORANConfig(library=str(library.root), state_dir=str(state), token=TOKEN, run_jobs=True, freeze_gc=False)
    with ORAN(cfg) as oran:
        job = oran.non_rt.wait(bad.id, timeout=30)
    assert job.state == "failed" and "its params column is not valid JSON" in one_line(job.error)
    (row,) = _raw_jobs(store.path)
    assert row[1:5] == (bad.id, "tl", "failed", "not json")
    assert not (state / "runs" / bad.id).exists()  # no worker ran


def test_the_entry_point_exits_with_one_line_on_a_damaged_database(tmp_path, library):
    state = _state(tmp_path, library)
    _corrupt(state / "jobs.sqlite", "page-corrupted")
    out = subprocess.run(
        [
            sys.executable,
            "-m",
            "uav_tl.oran",
            "serve",
            "--library",
            str(library.root),
            "--state-dir",
            str(state),
            "--token",
            TOKEN,
            "--no-jobs",
            "--port",
            "1",
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert out.returncode != 0 and "Traceback" not in out.stderr
    last = out.stderr.strip().splitlines()[-1]
    assert last.startswith("uav-tl: ") and str(state / "jobs.sqlite") in last and "damaged" in last, out.stderr


PORT_RANGE = "is not a port number (0 to 65535; 0: any free port)"


@pytest.mark.parametrize(
    "args, message",
    [
        (["serve", "--port", "99999"], f"uav-tl: python -m uav_tl.oran serve: argument --port: 99999 {PORT_RANGE}"),
        (["serve", "--port", "-1"], f"uav-tl: python -m uav_tl.oran serve: argument --port: -1 {PORT_RANGE}"),
        (["serve", "--port", "http"], f"uav-tl: python -m uav_tl.oran serve: argument --port: 'http' {PORT_RANGE}"),
        (
            ["deploy", "--city", "atlantis"],
            "uav-tl: python -m uav_tl.oran deploy: argument --city: unknown city 'atlantis' (built-in cities: ",
        ),
    ],
    ids=["port 99999", "port -1", "port http", "city atlantis"],
)
def test_the_oran_command_line_refuses_a_bad_port_or_city_in_one_line(capsys, monkeypatch, args, message):
    """``serve --port 99999`` (or -1) was uvicorn's 73-line OverflowError once the service had started,
    ``deploy --city atlantis`` a 24-line CityError once the RICs were up: argparse refuses them, in
    one line (no usage block), with its exit status 2, before anything starts."""
    import uvicorn

    from uav_tl.oran.__main__ import main

    monkeypatch.setattr(uvicorn, "run", lambda *a, **kw: pytest.fail("the service started"))
    with pytest.raises(SystemExit) as err:
        main(args)
    out = capsys.readouterr()
    assert err.value.code == 2 and out.out == ""
    assert one_line(out.err.strip()).startswith(message), out.err
    if "atlantis" in args:
        assert "york" in out.err and "ottawa" in out.err


def test_the_deploy_scenario_names_an_unknown_city_in_one_line(library):
    """The scenario's own check, for a caller of uav_tl.oran.deploy (not the command line)."""
    from uav_tl.oran.deploy import deploy
    from uav_tl.oran.errors import ORANError

    with ORAN(config(library)) as oran, pytest.raises(ORANError) as err:
        deploy(oran, "atlantis", {}, None, out=lambda line: None)
    assert "unknown city 'atlantis'; built-in cities: " in one_line(str(err.value))


@pytest.fixture
def read_only(library, monkeypatch):
    """The library's folder made read-only, and what it held before; where this process may write
    anyway (root), the library is told so through os.access, as a read-only mount would."""
    before = stored(library)
    paths = (library.root, library.weights_dir, library.index_path)
    modes = {p: p.stat().st_mode for p in paths}
    for p in paths:
        p.chmod(0o444 if p.is_file() else 0o555)
    probe = library.root / ".probe"
    try:
        probe.touch()
    except PermissionError:
        pass  # really read-only
    else:
        probe.unlink()
        real = os.access

        def access(path, mode, **kw):
            inside = isinstance(path, (str, os.PathLike)) and Path(path).is_relative_to(library.root)
            return False if inside and mode & os.W_OK else real(path, mode, **kw)

        monkeypatch.setattr(os, "access", access)
    yield library.root, before
    for p, mode in modes.items():
        p.chmod(mode)


def test_a_read_only_library_reads_and_refuses_writes(read_only, tmp_path):
    root, before = read_only
    lib = SQLiteLibrary(root)
    assert lib.read_only and "read_only=True" in repr(lib)
    assert [e.id for e in lib.list()] == [e.id for e in before[0]] and len(lib) == 4
    assert lib.load_weights(lib.list()[0].id).keys() == weights().keys()
    assert [e.city for e in lib.similarity_entries()] == list(CITIES) and lib.fallback().kind == "fallback"
    lib.check()
    for write in (
        lambda: lib.add(entry(), weights()),
        lambda: lib.add_history(HistoryRecord(target_city="york", strategy="scratch")),
        lambda: lib.gc(min_age_s=0),
    ):
        with pytest.raises(ReadOnlyLibrary, match="is read-only") as err:
            write()
        assert str(root) in one_line(str(err.value))
    assert stored(lib) == before
    with pytest.raises(LibraryError, match="no model library") as err:
        SQLiteLibrary(tmp_path / "nothing", read_only=True)
    one_line(str(err.value))


def test_the_service_serves_a_read_only_library(read_only, tmp_path):
    root, before = read_only
    cfg = ORANConfig(library=str(root), state_dir=str(tmp_path / "state"), token=TOKEN, run_jobs=False, freeze_gc=False)
    with ORAN(cfg) as oran, TestClient(create_app(oran)) as client:
        assert oran.library.read_only
        models = client.get("/near-rt/models").json()
        assert len(models) == 4 and client.get("/health").json()["models"] == 4
        r = client.get(f"/near-rt/models/{models[0]['id']}/weights")
        assert r.status_code == 200 and safetensors.torch.load(r.content).keys() == weights().keys()
        r = client.post("/near-rt/decisions", json={"city": "york", "features": PAPER_CITIES["york"].as_dict()})
        assert r.status_code == 200 and r.json()["outcome"] in ("selected", "fallback")
        assert client.get(f"/near-rt/decisions/{r.json()['decision_id']}/model").status_code == 200
        r = client.post("/non-rt/library/models", json=_upload(), headers=AUTH)
        assert r.status_code == 409 and "is read-only" in one_line(r.json()["detail"])
        for kind, body, what in (  # refused when submitted, not failed after the training
            ("tl", {"city": "ottawa", "episodes": 10}, "store the model a TL job trains"),
            ("cl", {"city": "ottawa", "rounds": 1}, "store the M_G version a CL job makes"),
        ):
            r = client.post(f"/non-rt/jobs/{kind}", json=body, headers=AUTH)
            assert r.status_code == 409 and f"is read-only: cannot {what}" in one_line(r.json()["detail"]), r.text
        assert client.get("/non-rt/jobs").json() == []
    assert stored(SQLiteLibrary(root)) == before
