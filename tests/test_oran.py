"""The O-RAN service: Near-RT RIC decisions and dispatch, A1 policies, Non-RT RIC jobs, HTTP, security."""

import base64
import json
import logging
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from dataclasses import asdict

import numpy as np
import pytest
import safetensors.torch
import schemathesis
import torch
from fastapi.testclient import TestClient
from hypothesis import HealthCheck, settings

from uav_tl.agent import AgentConfig
from uav_tl.agent.correction import TwinCorrection
from uav_tl.agent.network import DuelingQNetwork
from uav_tl.cities import PAPER_CITIES
from uav_tl.env import WorldConfig
from uav_tl.env.dynamics import obs_dim
from uav_tl.library import HistoryRecord, ModelEntry, SQLiteLibrary
from uav_tl.oran import ORAN, ORANConfig, create_app
from uav_tl.oran.a1 import MODEL_SELECTION_TYPE_ID as SEL
from uav_tl.oran.app import BackgroundServer
from uav_tl.oran.client import RICClient
from uav_tl.oran.errors import Conflict, Invalid
from uav_tl.oran.jobs import JobStore
from uav_tl.transfer import ExperimentConfig
from uav_tl.transfer.learned import learned_weights
from uav_tl.transfer.similarity import SimilarityWeights, similarity
from uav_tl.transfer.strategies import resolve_start

OBS = obs_dim(WorldConfig().obs_mode, WorldConfig().patch_size)  # the default observation
NET = {"obs_dim": OBS, "hidden": [128, 128], "n_actions": 4}
TOKEN = "test-token-0123"
AUTH = {"Authorization": f"Bearer {TOKEN}"}
LIBRARY_CITIES = ("birmingham", "manchester", "london", "rosslyn")
# budgets for jobs that must finish in seconds (a few evaluations on a small worker)
TINY_TL = {
    "train.num_envs": 16,
    "eval.n_pairs": 8,
    "eval.every_episodes": 20,
    "agent.learning_starts": 100,
    "agent.buffer_size": 5000,
    "train.stop_on_convergence": False,
}
TINY_CL = {
    "rounds": 1,
    "local_episodes": 2,
    "eval_every": 1,
    "overrides": {"num_envs": 4, "learning_starts": 50, "frames_per_env": 8},
}


def weights(seed=0):
    torch.manual_seed(seed)
    return DuelingQNetwork(OBS, 4).state_dict()


def add(lib, city, kind="city", t_adapt=1000, seed=0, features=None):
    f = features or PAPER_CITIES.get(city, PAPER_CITIES["york"]).as_dict()
    return lib.add(
        ModelEntry(city=city, kind=kind, features=f, seed=seed, t_adapt_episodes=t_adapt, network=NET), weights(seed)
    )


@pytest.fixture
def library(tmp_path):
    lib = SQLiteLibrary(tmp_path / "lib")
    for c in LIBRARY_CITIES:
        add(lib, c)
    add(lib, "synthetic_average", kind="fallback")
    return lib


@pytest.fixture
def twin_library(tmp_path):
    """A library of the twin task's models (the mapping learner's corrections), which the default TL
    job fine-tunes: the library the O-RAN deployment of the twin task runs on."""
    lib = SQLiteLibrary(tmp_path / "twin_lib")
    for i, c in enumerate((*LIBRARY_CITIES, "synthetic_average")):
        torch.manual_seed(i)
        entry = ModelEntry(
            city=c,
            kind="fallback" if c == "synthetic_average" else "city",
            features=PAPER_CITIES.get(c, PAPER_CITIES["york"]).as_dict(),
            t_adapt_episodes=100,
            network=TwinCorrection.signature_for(),
        )
        lib.add(entry, {"weight": 0.01 * torch.randn(TwinCorrection().weight.numel())})
    return lib


def config(lib, **kw):
    return ORANConfig(library=str(lib.root), token=TOKEN, run_jobs=False, **kw)


@pytest.fixture
def ric(library):
    with ORAN(config(library)) as oran:
        yield oran


@pytest.fixture
def client(ric):
    with TestClient(create_app(ric)) as c:
        yield c


def york():
    return PAPER_CITIES["york"].as_dict()


def decide(client, city="york", features=None, **kw):
    r = client.post("/near-rt/decisions", json={"city": city, "features": features or york(), **kw})
    assert r.status_code == 200, r.text
    return r.json()


def selection_cfg(city, **strategy):
    """+strategy=selection of the double DQN on the oracle task: the network the fixture library holds."""
    cfg = ExperimentConfig(env=WorldConfig(), agent=AgentConfig())
    cfg.city.name, cfg.city.source, cfg.strategy.name = city, "builtin", "selection"
    for k, v in strategy.items():
        setattr(cfg.strategy, k, v)
    return cfg


# Near-RT RIC ---------------------------------------------------------------------------------------
@pytest.mark.parametrize("selectable", ["converged", "all"])
def test_decision_is_the_selection_strategys(library, selectable):
    add(library, "york", t_adapt=None)  # the target's own model: neither a candidate nor in the normalisers
    add(library, "beijing", t_adapt=None)  # not converged: a candidate only with selectable=all
    with ORAN(config(library)) as oran:
        oran.put_policy(SEL, "p", {"selectable": selectable})
        for city in ("york", "ottawa"):
            ours = oran.decide(city, PAPER_CITIES[city])
            theirs = resolve_start(selection_cfg(city, selectable=selectable), PAPER_CITIES[city], library)
            assert ours["model"]["id"] == theirs.entry.id
            assert {s["city"]: s["score"] for s in ours["scores"]} == pytest.approx(
                theirs.decision["scores"], abs=1e-12
            )
            assert ours["fallback"] == theirs.decision["fallback"] and city not in {s["city"] for s in ours["scores"]}
            assert ("beijing" in {s["city"] for s in ours["scores"]}) == (selectable == "all")
    assert {s["city"] for s in ours["scores"]} >= set(LIBRARY_CITIES)


def test_scores_are_sorted_and_cut_to_top_k(client):
    d = decide(client, top_k=2)
    assert d["n_candidates"] == 4 and len(d["scores"]) == 2
    full = decide(client, top_k=10)["scores"]
    assert [s["score"] for s in full] == sorted((s["score"] for s in full), reverse=True)
    assert d["scores"] == full[:2] and d["model"]["id"] == full[0]["id"] and d["best_score"] == full[0]["score"]
    assert d["latency_ms"] > 0 and d["within_budget"] and d["budget_ms"] == 10.0


def test_library_changes_are_seen_without_a_restart(ric, library):
    """Another writer's change is noticed by the next decision, which has the library re-read in the
    background and is served the snapshot in memory meanwhile; the new one replaces it whole."""
    before = ric.decide("york", PAPER_CITIES["york"])
    twin = add(SQLiteLibrary(library.root), "york_twin", features=york())  # another writer, same library
    assert before["n_candidates"] == 4 and ric.decide("york", PAPER_CITIES["york"])["n_candidates"] in (4, 5)
    _until(lambda: ric.decide("york", PAPER_CITIES["york"])["n_candidates"] == 5, timeout=10)
    after = ric.decide("york", PAPER_CITIES["york"])
    assert after["model"]["id"] == twin.id and after["best_score"] == pytest.approx(1.0)


def test_decisions_do_not_wait_for_uploads_or_re_reads(library, monkeypatch):
    """Uploads (8 threads) while 4 threads decide: every upload is stored and served once its call
    returns, and no decision waits for a write or for the library's re-read. Reading the library is
    made 50 ms slow here: a decision that waited for a re-read (as each did that found the index
    changed, when it re-read it itself) would take that long; one served from memory takes well
    under a millisecond on an idle machine."""
    slow = SQLiteLibrary.similarity_entries

    def similarity_entries(self, *args, **kw):
        time.sleep(0.05)
        return slow(self, *args, **kw)

    monkeypatch.setattr(SQLiteLibrary, "similarity_entries", similarity_entries)
    with ORAN(config(library)) as oran:
        oran.decide("beijing", PAPER_CITIES["beijing"])
        per_writer, latencies, errors = 5, [], []
        stop = threading.Event()

        def decide():
            while not stop.is_set():
                latencies.append(oran.decide("beijing", PAPER_CITIES["beijing"])["latency_ms"])
                time.sleep(0.002)

        def upload():
            try:
                for _ in range(per_writer):
                    oran.add_model(**_upload(t_adapt_episodes=500))
                    served = oran.decide("ottawa", PAPER_CITIES["ottawa"])["scores"]
                    assert "beijing" in {s["city"] for s in served}  # served once the upload returns
            except Exception as err:  # noqa: BLE001 -- reported below
                errors.append(err)

        deciders = [threading.Thread(target=decide) for _ in range(4)]
        writers = [threading.Thread(target=upload) for _ in range(8)]
        for t in deciders + writers:
            t.start()
        for t in writers:
            t.join()
        stop.set()
        for t in deciders:
            t.join()
        refreshes = oran.near_rt.candidates.refreshes
    assert not errors and len(library.list(city="beijing")) == 8 * per_writer
    assert refreshes < 8 * per_writer  # uploads that ask together share one re-read
    assert len(latencies) > 20 and float(np.median(latencies)) < 25  # half the slow re-read


def test_dispatch_serves_the_stored_weights(client, library):
    d = decide(client)
    r = client.get(f"/near-rt/decisions/{d['decision_id']}/model")
    assert r.status_code == 200 and r.headers["content-type"] == "application/octet-stream"
    entry = library.get(d["model"]["id"])
    assert r.headers["x-model-id"] == entry.id and r.headers["x-model-sha256"] == entry.weights_sha256
    assert r.content == (library.weights_dir / f"{entry.id}.safetensors").read_bytes()
    net = DuelingQNetwork(**{k: NET[k] for k in ("obs_dim", "n_actions")}, hidden=NET["hidden"])
    net.load_state_dict(safetensors.torch.load(r.content))  # the UAV can fly it
    assert torch.equal(net.value.weight, library.load_weights(entry.id)["value.weight"])
    assert client.get(f"/near-rt/models/{entry.id}/weights").content == r.content
    assert client.get(f"/near-rt/models/{entry.id}").json()["city"] == entry.city
    assert client.get("/near-rt/decisions/nope/model").status_code == 404
    assert client.get("/near-rt/models/nope/weights").status_code == 404
    assert client.get("/near-rt/stats").json()["dispatches"] == 2


def test_budget_breaches_are_logged_and_counted(library, caplog):
    with ORAN(config(library, decision_budget_ms=1e-6)) as oran:
        with caplog.at_level(logging.WARNING, logger="uav_tl.oran"):
            d = [oran.decide("york", PAPER_CITIES["york"]) for _ in range(3)]
        assert not any(x["within_budget"] for x in d)
        stats = oran.stats()
        assert stats["breaches"] == stats["decisions"] == 3 and stats["p99_ms"] >= stats["p50_ms"] > 0
    assert sum("decision budget breached" in r.getMessage() for r in caplog.records) == 3
    with ORAN(config(library)) as oran:  # the default 10 ms is met
        assert oran.decide("york", PAPER_CITIES["york"])["within_budget"] and oran.stats()["breaches"] == 0


def test_an_empty_library_is_a_clear_409(tmp_path):
    with ORAN(ORANConfig(library=str(tmp_path / "empty"), run_jobs=False)) as oran:
        with pytest.raises(Conflict, match="empty; build it with `python -m uav_tl.build_library`"):
            oran.decide("york", PAPER_CITIES["york"])
        oran.put_policy(SEL, "scratch", {"fallback": "scratch"})
        d = oran.decide("york", PAPER_CITIES["york"])
        assert d["model"] is None and d["outcome"] == "scratch" and d["n_candidates"] == 0


# A1 ------------------------------------------------------------------------------------------------
def test_a1_policy_types_and_instances(client):
    assert client.get("/a1-p/healthcheck").status_code == 200
    assert client.get("/a1-p/policytypes").json() == [SEL]
    t = client.get(f"/a1-p/policytypes/{SEL}").json()
    assert t["policy_type_id"] == SEL and t["name"] and t["description"]
    assert {"tau", "weights", "fallback", "selectable"} <= set(t["create_schema"]["properties"])
    assert client.get("/a1-p/policytypes/7").status_code == 404
    assert client.get("/a1-p/policytypes/0").status_code == 422  # ids are 1 .. 2**31 - 1
    r = client.put(f"/a1-p/policytypes/{SEL}/policies/a", json={"tau": 0.7}, headers=AUTH)
    assert r.status_code == 202 and r.json()["enforceStatus"] == "ENFORCED"
    assert client.get(f"/a1-p/policytypes/{SEL}/policies/a").json() == {
        "tau": 0.7,
        "weights": asdict(SimilarityWeights()),
        "fallback": "mg",
        "selectable": "converged",
    }
    client.put(f"/a1-p/policytypes/{SEL}/policies/b", json={"tau": 0.5}, headers=AUTH)
    assert client.get(f"/a1-p/policytypes/{SEL}/policies").json() == ["a", "b"]
    status = client.get(f"/a1-p/policytypes/{SEL}/policies/a/status").json()
    assert status["enforceStatus"] == "NOT_ENFORCED" and "superseded" in status["detail"]
    assert client.get("/near-rt/policy").json()["policy_instance_id"] == "b"
    assert client.delete(f"/a1-p/policytypes/{SEL}/policies/b", headers=AUTH).status_code == 202
    assert client.get(f"/a1-p/policytypes/{SEL}/policies/b").status_code == 404
    assert client.get(f"/a1-p/policytypes/{SEL}/policies/a/status").json()["enforceStatus"] == "ENFORCED"
    assert client.get("/near-rt/policy").json()["tau"] == 0.7


def test_the_a1_policy_changes_the_decision(client, ric):
    default = decide(client)
    assert default["model"]["city"] == "manchester" and default["tau"] == 0.6 and not default["fallback"]
    # tau: above the best score -> the fallback rule (M_G), then best_match, then scratch
    for rule, outcome, kind in (
        ("mg", "fallback", "fallback"),
        ("best_match", "best_match", "city"),
        ("scratch", "scratch", None),
    ):
        client.put(f"/a1-p/policytypes/{SEL}/policies/strict", json={"tau": 0.9, "fallback": rule}, headers=AUTH)
        d = decide(client)
        assert d["tau"] == 0.9 and d["fallback"] and d["outcome"] == outcome
        assert (d["model"] or {}).get("kind") == kind and d["policy_instance_id"] == "strict"
    assert decide(client, top_k=0)["best_score"] == pytest.approx(default["best_score"])  # the scores did not change
    # weights: only the stations factor counts -> the city whose station count is nearest York's 8
    only = {"height": 0, "coverage": 0, "uav_altitude": 0, "map_size": 0, "stations": 1}
    client.put(f"/a1-p/policytypes/{SEL}/policies/stations", json={"weights": only}, headers=AUTH)
    d = decide(client)
    assert d["weights"] == {k: float(v) for k, v in only.items()} and d["model"]["city"] == "london"  # 10 stations
    for s in d["scores"]:
        assert s["score"] == pytest.approx(s["factors"]["stations"])
    lib_cities = [PAPER_CITIES[c] for c in LIBRARY_CITIES]
    expected = similarity(PAPER_CITIES["york"], lib_cities, SimilarityWeights(**only))
    got = {s["city"]: s["score"] for s in d["scores"]}
    assert [got[c] for c in LIBRARY_CITIES] == pytest.approx(expected)
    client.delete(f"/a1-p/policytypes/{SEL}/policies/stations", headers=AUTH)
    client.delete(f"/a1-p/policytypes/{SEL}/policies/strict", headers=AUTH)
    assert decide(client)["model"]["id"] == default["model"]["id"]


def test_learned_weights_are_enforced_once_the_history_allows(ric, library):
    status = ric.put_policy(SEL, "learned", {"weights": "learned"})
    assert status["enforceStatus"] == "NOT_ENFORCED" and status["enforceReason"] == "STATEMENT_NOT_APPLICABLE"
    assert "transfer runs" in status["detail"] and ric.policy()["policy_instance_id"] is None
    # transfer outcomes: from each library city to york, ottawa and beijing, and scratch baselines
    rng = np.random.default_rng(0)
    for target in ("york", "ottawa", "beijing"):
        library.add_history(HistoryRecord(target_city=target, strategy="scratch", t_adapt_episodes=1000))
        for source in LIBRARY_CITIES:
            library.add_history(
                HistoryRecord(
                    source_id="x",
                    source_city=source,
                    target_city=target,
                    strategy="naive",
                    t_adapt_episodes=int(rng.integers(200, 1200)),
                    extra={
                        "source_features": PAPER_CITIES[source].as_dict(),
                        "target_features": PAPER_CITIES[target].as_dict(),
                    },
                )
            )
    ric.decide("york", PAPER_CITIES["york"])  # the library changed: re-read, and the policy enforced again
    _until(lambda: ric.policy_status(SEL, "learned")["enforceStatus"] == "ENFORCED", timeout=10)
    d = ric.decide("york", PAPER_CITIES["york"])
    assert d["weights_mode"] == "learned" and d["policy_instance_id"] == "learned"
    assert d["weights"] == pytest.approx(asdict(learned_weights(library)))


def test_policies_survive_a_restart(library):
    with ORAN(config(library)) as oran:
        oran.put_policy(SEL, "kept", {"tau": 0.95, "fallback": "best_match"})
    with ORAN(config(library)) as oran:
        assert oran.policies(SEL) == ["kept"] and oran.policy_status(SEL, "kept")["enforceStatus"] == "ENFORCED"
        d = oran.decide("york", PAPER_CITIES["york"])
        assert d["tau"] == 0.95 and d["outcome"] == "best_match"


# security and validation -----------------------------------------------------------------------------
WRITES = [
    ("put", f"/a1-p/policytypes/{SEL}/policies/x", {"tau": 0.5}),
    ("delete", f"/a1-p/policytypes/{SEL}/policies/x", None),
    ("post", "/non-rt/jobs/tl", {"city": "ottawa", "episodes": 10}),
    ("post", "/non-rt/jobs/cl", {"city": "ottawa", "rounds": 1}),
    ("delete", "/non-rt/jobs/abc", None),
    ("post", "/non-rt/library/models", {"city": "x"}),
]


def _send(client, method, path, body, headers=None):
    return client.request(method.upper(), path, json=body, headers=headers or {})


def test_writes_without_the_token_are_refused(client, library):
    for method, path, body in WRITES:
        assert _send(client, method, path, body).status_code == 401, path
        r = _send(client, method, path, body, {"Authorization": "Bearer wrong-token"})
        assert r.status_code == 403 and r.json()["detail"] == "the token is not valid", path
        assert _send(client, method, path, body, {"Authorization": f"Basic {TOKEN}"}).status_code == 401
    assert client.get(f"/a1-p/policytypes/{SEL}/policies").json() == []  # nothing was written
    assert client.get("/non-rt/jobs").json() == []
    assert _send(client, "put", WRITES[0][1], WRITES[0][2], AUTH).status_code == 202
    assert _send(client, "post", "/non-rt/jobs/tl", {"city": "ottawa", "episodes": 10}, AUTH).status_code == 202
    for path in ("/near-rt/stats", "/health", f"/a1-p/policytypes/{SEL}"):  # reads need no token
        assert client.get(path).status_code == 200
    with TestClient(create_app(ORAN(ORANConfig(library=str(library.root), run_jobs=False, token="")))) as no_token:
        r = _send(no_token, *WRITES[0], AUTH)
        assert r.status_code == 403 and "started without a token" in r.json()["detail"]


def test_bad_input_is_a_422_with_a_clear_message(client):
    bad = [
        (
            "post",
            "/near-rt/decisions",
            {"city": "york", "features": {**york(), "coverage": 1.5}},
            "body.features.coverage: Input should be less than or equal to 1",
        ),
        (
            "post",
            "/near-rt/decisions",
            {"city": "york", "features": {**york(), "n_stations": 2.5}},
            "body.features.n_stations: Input should be an integer",
        ),
        ("post", "/near-rt/decisions", {"city": "../etc", "features": york()}, "body.city: String should match"),
        ("put", f"/a1-p/policytypes/{SEL}/policies/p", {"tau": 2}, "body.tau: Input should be less than or equal to 1"),
        (
            "put",
            f"/a1-p/policytypes/{SEL}/policies/p",
            {"weights": {"height": 0, "coverage": 0, "uav_altitude": 0, "map_size": 0, "stations": 0}},
            "must not all be zero",
        ),
        ("put", f"/a1-p/policytypes/{SEL}/policies/p", {"tau": 0.5, "surprise": 1}, "body.surprise: Extra inputs"),
        ("put", f"/a1-p/policytypes/{SEL}/policies/bad%20id", {"tau": 0.5}, "path.policy_instance_id"),
        ("post", "/non-rt/jobs/tl", {"city": "atlantis"}, "body.city: Input should be 'birmingham'"),
        ("post", "/non-rt/jobs/tl", {"city": "ottawa", "overrides": {"train.nope": 1}}, "train.nope: no such setting"),
        (
            "post",
            "/non-rt/jobs/tl",
            {"city": "ottawa", "overrides": {"train.num_envs": "many"}},
            "train.num_envs='many': should be an integer",
        ),
        ("post", "/non-rt/jobs/tl", {"city": "ottawa", "overrides": {"library.path": "/"}}, "may not set library.path"),
        (
            "post",
            "/non-rt/jobs/tl",
            {"city": "ottawa", "overrides": {"train.num_envs": 0}},
            "train.num_envs=0: should be >= 1",
        ),
        (
            "post",
            "/non-rt/jobs/cl",
            {"city": "ottawa", "overrides": {"weighting": "max"}},
            "weighting='max': should be one of similarity, equal, none",
        ),
    ]
    for method, path, body, message in bad:
        r = _send(client, method, path, body, AUTH)
        assert r.status_code == 422, (path, body, r.text)
        assert message in r.json()["detail"] and "\n" not in r.json()["detail"], (message, r.json()["detail"])
    for body, message in (
        ({"city": "ottawa", "source_id": "nope"}, "no model 'nope'"),
        ({"city": "ottawa", "decision_id": "nope"}, "no decision 'nope'"),
    ):
        r = client.post("/non-rt/jobs/tl", json=body, headers=AUTH)
        assert r.status_code == 404 and message in r.json()["detail"]
    r = client.post("/near-rt/decisions", content=b"{not json", headers={"content-type": "application/json"})
    assert r.status_code == 422 and "JSON" in r.json()["detail"]


def _upload(**kw):
    body = {
        "city": "beijing",
        "features": PAPER_CITIES["beijing"].as_dict(),
        "network": NET,
        "weights_safetensors_b64": base64.b64encode(safetensors.torch.save(weights(7))).decode(),
        **kw,
    }
    return body


def test_library_uploads_are_checked_and_size_limited(library):
    with (
        ORAN(config(library, max_body_bytes=4096, max_upload_bytes=200_000)) as oran,
        TestClient(create_app(oran)) as client,
    ):
        r = client.post("/non-rt/library/models", json=_upload(t_adapt_episodes=500), headers=AUTH)
        assert r.status_code == 201, r.text
        made = r.json()
        assert made["city"] == "beijing" and made["kind"] == "city" and made["version"] == 1
        assert torch.equal(library.load_weights(made["id"])["value.weight"], weights(7)["value.weight"])
        assert decide(client, "ottawa", PAPER_CITIES["ottawa"].as_dict())["n_candidates"] == 5  # converged: selectable
        r = client.post("/non-rt/library/models", json=_upload(network={**NET, "hidden": [64]}), headers=AUTH)
        assert r.status_code == 422 and "do not fit the network" in r.json()["detail"]
        r = client.post("/non-rt/library/models", json=_upload(weights_safetensors_b64="not base64!"), headers=AUTH)
        assert r.status_code == 422 and "not valid base64" in r.json()["detail"]
        for bad in (float("nan"), float("inf")):  # neither a city model nor a fallback: never stored or served
            w = weights(7)
            w["value.weight"] = torch.full_like(w["value.weight"], bad)
            b64 = base64.b64encode(safetensors.torch.save(w)).decode()
            for kind in ("city", "fallback"):
                r = client.post(
                    "/non-rt/library/models", json=_upload(weights_safetensors_b64=b64, kind=kind), headers=AUTH
                )
                assert r.status_code == 422 and "NaN or inf values (value.weight)" in r.json()["detail"], r.text
        big = _upload(weights_safetensors_b64=base64.b64encode(b"\0" * 300_000).decode())
        r = client.post("/non-rt/library/models", json=big, headers=AUTH)
        assert r.status_code == 413 and "over the limit of 200000 bytes" in r.json()["detail"]
        r = client.post("/near-rt/decisions", json={"city": "york", "features": york(), "pad": "x" * 5000})
        assert r.status_code == 413  # other bodies: max_body_bytes
        chunks = (b"x" * 1000 for _ in range(10))  # no Content-Length: counted as it streams
        r = client.post("/near-rt/decisions", content=chunks, headers={"content-type": "application/json"})
        assert r.status_code == 413
    assert len(library) == 6


def test_a_generalist_upload_is_filed_with_its_cities(library):
    """A crop CNN (with the coarse view) uploaded as a generalist: filed under the name "generalist"
    with its training cities, listed by kind, never a selection candidate; without its cities, or
    under a city's name, it is refused in one line and nothing is stored."""
    from uav_tl.agent import AgentConfig, make_agent
    from uav_tl.env import WorldConfig, move_spec

    crop = WorldConfig(obs_mode="crop", crop_cells=7, crop_cell_m=20.0, crop_coarse_m=60.0)
    cnn = make_agent(AgentConfig(network="cnn", channels=[4, 8], hidden=[32]), crop, move_spec())
    net = cnn.network_signature()
    b64 = base64.b64encode(safetensors.torch.save(cnn.network_weights())).decode()
    gen = dict(kind="generalist", network=net, weights_safetensors_b64=b64)
    with ORAN(config(library)) as oran, TestClient(create_app(oran)) as client:
        before = len(library)
        for body, message in (
            (_upload(**gen, city="generalist"), "train_cities is given with kind generalist"),
            (_upload(**gen, city="beijing", train_cities=["york", "ottawa"]), "filed under the name 'generalist'"),
            (_upload(**gen, city="generalist", train_cities=["york", "york"]), "names a city twice"),
            (_upload(train_cities=["york"]), "and only with it"),
        ):
            r = client.post("/non-rt/library/models", json=body, headers=AUTH)
            assert r.status_code == 422 and message in r.json()["detail"], r.text
            assert "\n" not in r.json()["detail"]
        assert len(library) == before
        r = client.post(
            "/non-rt/library/models",
            json=_upload(**gen, city="generalist", train_cities=["york", "ottawa"]),
            headers=AUTH,
        )
        assert r.status_code == 201, r.text
        (listed,) = client.get("/near-rt/models", params={"kind": "generalist"}).json()
        assert listed["id"] == r.json()["id"] and listed["city"] == "generalist"
        entry = library.get(listed["id"])
        assert entry.extra["train_cities"] == ["york", "ottawa"] and entry.network["in_channels"] == 5
        assert library.generalist(net, held_out="florence").id == entry.id and library.generalist(net, "york") is None
        assert decide(client, "ottawa", PAPER_CITIES["ottawa"].as_dict())["n_candidates"] == 4  # not a candidate


# a world each registered network reads (agent.network), small: the test is of the service, not of learning
NETWORK_WORLDS = {
    "mlp": WorldConfig(),
    "cnn": WorldConfig(obs_mode="patch", patch_size=5),
    "vin": WorldConfig(obs_mode="crop", crop_cells=7, crop_cell_m=20.0),
    "twin_correction": None,  # the mapping learner's model: no observation of its own
}


def test_every_registered_network_is_uploaded_and_dispatched(library):
    """The upload schema's network kinds are NETWORKS' (it refused vin, the generalist's network,
    with a 422): a model of each is stored, listed, and dispatched as bytes the UAV loads strictly
    into its Q-network."""
    from uav_tl.agent import AgentConfig, make_agent
    from uav_tl.agent.config import NETWORKS
    from uav_tl.agent.correction import TwinCorrection
    from uav_tl.env import move_spec
    from uav_tl.oran.deploy import verify_weights

    assert sorted(NETWORK_WORLDS) == sorted(NETWORKS.names())  # a new network gets a row here
    with ORAN(config(library)) as oran, TestClient(create_app(oran)) as client:
        for name, world in NETWORK_WORLDS.items():
            if world is None:
                model = TwinCorrection()
                model.weight.data.uniform_(-0.1, 0.1)
                net, w, loads_into = model.signature(), dict(model.state_dict()), "loads into the model"
            else:
                agent_cfg = AgentConfig(network=name, channels=[4], hidden=[16], plan_iterations=5)
                agent = make_agent(agent_cfg, world, move_spec())
                net, w, loads_into = agent.network_signature(), agent.network_weights(), "loads into the Q-network"
            b64 = base64.b64encode(safetensors.torch.save(w)).decode()
            r = client.post(
                "/non-rt/library/models", json=_upload(network=net, weights_safetensors_b64=b64), headers=AUTH
            )
            assert r.status_code == 201, (name, r.text)
            made = r.json()
            assert made["network"] == net and library.get(made["id"]).network == net
            r = client.get(f"/near-rt/models/{made['id']}/weights")
            assert r.status_code == 200 and r.headers["x-model-sha256"] == made["weights_sha256"]
            assert loads_into in verify_weights(r.content, made["weights_sha256"], net)
            assert torch.equal(safetensors.torch.load(r.content)[next(iter(w))], w[next(iter(w))])
        for bad, message in (
            (
                {**NET, "kind": "transformer"},
                "unknown network kind 'transformer' (available: mlp, cnn, vin, twin_correction)",
            ),
            ({**NET, "kind": "vin"}, "vin network"),  # a registered kind, but not a vin signature
            ({**NET, "depth": {"a": 1}}, "network signature value 'depth'"),
        ):
            r = client.post("/non-rt/library/models", json=_upload(network=bad), headers=AUTH)
            assert r.status_code == 422 and message in r.json()["detail"], r.text
    kinds = client.app.openapi()["components"]["schemas"]["NetworkSignature"]["properties"]["kind"]
    assert kinds["enum"] == ["mlp", "cnn", "vin", "twin_correction"]


# Non-RT RIC jobs ----------------------------------------------------------------------------------
def test_job_store_recovery_after_a_restart(tmp_path):
    store = JobStore(tmp_path / "jobs.sqlite")
    first, second, third = (store.submit("tl", {"n": i}, max_attempts=2) for i in range(3))
    assert store.claim().id == first.id and store.claim().id == second.id  # oldest first; third stays queued
    assert store.finish(second.id, attempt=1, result={"ok": 1})
    assert store.claim().id == third.id
    store.finish(third.id, 1, {})
    store.submit("cl", {}, max_attempts=1)
    lone = store.claim()  # one attempt allowed
    # the service dies here: first and lone are 'running'
    recovered = {j.id: j for j in JobStore(tmp_path / "jobs.sqlite").recover()}
    assert set(recovered) == {first.id, lone.id}
    assert recovered[first.id].state == "queued" and "interrupted by a restart" in recovered[first.id].log
    assert recovered[lone.id].state == "failed"
    assert recovered[lone.id].error == "interrupted by a restart during attempt 1 of 1"
    again = store.claim()
    assert again.id == first.id and again.attempts == 2
    assert not store.finish(first.id, attempt=1, result={})  # a stale worker of attempt 1 cannot finish it
    assert store.finish(first.id, attempt=2, result={"t": 3}) and store.get(first.id).result == {"t": 3}
    assert store.counts() == {"queued": 0, "running": 0, "done": 3, "failed": 1}
    store.append_log(first.id, "x" * 300_000)
    assert len(store.get(first.id).log) == 256 * 1024


@pytest.mark.slow
def test_deploy_over_http(twin_library, capsys):
    """The whole scenario against a uvicorn thread with job worker processes: decision, TL job,
    dispatch, CL job (tiny budgets). ``python -m uav_tl.oran deploy`` runs the same against ORAN."""
    from uav_tl.oran.deploy import deploy

    library = twin_library
    with (
        ORAN(ORANConfig(library=str(library.root), token=TOKEN, run_jobs=True)) as oran,
        BackgroundServer(create_app(oran)) as url,
        RICClient(url, token=TOKEN) as http,
    ):
        timeline = deploy(http, "ottawa", tl={"episodes": 40, "overrides": TINY_TL}, cl=TINY_CL)
    out = capsys.readouterr().out
    assert [s["step"].split()[0] for s in timeline["steps"]] == ["1", "2", "3", "4", "5"]
    for text in (
        "1 features reported",
        "2 selection decision",
        "3 TL job",
        "4 model dispatched",
        "5 CL job",
        "loads into the model",
        "M_G v1 -> v2",
        "total",
    ):
        assert text in out, text
    made = library.latest("city", "ottawa")
    decision = timeline["steps"][1]["decision"]
    assert made is not None and made.parent_id == decision["model"]["id"]  # fine-tuned from the decided model
    assert timeline["steps"][3]["sha256"] == made.weights_sha256
    assert library.fallback().version == 2 and library.fallback().extra["folded"] == ["ottawa"]
    h = library.history("ottawa")[-1]
    assert h.source_id == decision["model"]["id"] and h.strategy == "selection"
    assert h.similarity == pytest.approx(decision["best_score"]) if decision["outcome"] == "selected" else True


# a real server ------------------------------------------------------------------------------------
def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _serve(lib_root, state_dir, port, log):
    env = {**os.environ, "UAV_TL_ORAN_TOKEN": TOKEN}
    cmd = [
        sys.executable,
        "-m",
        "uav_tl.oran",
        "serve",
        "--port",
        str(port),
        "--library",
        str(lib_root),
        "--state-dir",
        str(state_dir),
        "--log-level",
        "warning",
    ]
    proc = subprocess.Popen(cmd, env=env, stdout=log, stderr=subprocess.STDOUT)
    ric = RICClient(f"http://127.0.0.1:{port}", token=TOKEN, timeout=10)
    deadline = time.monotonic() + 60
    while True:
        try:
            ric.health()
            return proc, ric
        except Exception:
            if proc.poll() is not None or time.monotonic() > deadline:
                raise RuntimeError(f"the server did not start: {open(log.name).read()[-2000:]}") from None
            time.sleep(0.2)


def _until(what, timeout=60.0):
    deadline = time.monotonic() + timeout
    while not what():
        assert time.monotonic() < deadline, "timed out"
        time.sleep(0.2)


@pytest.mark.slow
def test_restart_of_a_real_server_while_jobs_run_and_wait(twin_library, tmp_path):
    """uvicorn in a subprocess on a free loopback port: kill -9 it while a TL job runs and a CL job
    waits; the next server retries the TL job and runs the CL job; then it stops cleanly."""
    library = twin_library
    state, port = tmp_path / "state", _free_port()
    with open(tmp_path / "server1.log", "w") as log1:
        server, ric = _serve(library.root, state, port, log1)
        try:
            tl = ric.submit_tl(city="ottawa", episodes=10**6, max_wall_s=2.0, overrides=TINY_TL)
            cl = ric.submit_cl(city="ottawa", **TINY_CL)
            _until(lambda: "TL rApp: ottawa" in ric.job(tl["id"])["log"])  # training has started
            assert ric.job(cl["id"])["state"] == "queued"
            worker = int(ric.job(tl["id"])["log"].split("worker process ")[1].split()[0])
        finally:
            server.kill()
            server.wait(10)
            ric.close()
    _until(lambda: not _alive(worker), timeout=10)  # the worker noticed its parent died
    assert JobStore(state / "jobs.sqlite").get(tl["id"]).state == "running"  # as the dead server left it
    with open(tmp_path / "server2.log", "w") as log2:
        server, ric = _serve(library.root, state, port, log2)
        try:
            done_tl, done_cl = ric.wait_job(tl["id"], timeout=120), ric.wait_job(cl["id"], timeout=120)
            assert done_tl["state"] == "done" and done_tl["attempts"] == 2, done_tl["log"][-3000:]
            assert "interrupted by a restart during attempt 1" in done_tl["log"]
            assert done_cl["state"] == "done" and done_cl["attempts"] == 1, done_cl["log"][-3000:]
            assert "round 1/1: M_G success" in done_cl["log"]
            assert done_cl["result"]["model"]["version"] == 2 and done_cl["result"]["previous"]["version"] == 1
            made = done_tl["result"]["model"]
            assert ric.put_policy(SEL, "all", {"selectable": "all"})["enforceStatus"] == "ENFORCED"
            d = ric.decide("york", PAPER_CITIES["york"])  # the new (unconverged) ottawa model is a candidate now
            assert made["id"] in {s["id"] for s in d["scores"]} and d["selectable"] == "all"
            sent = ric.model_weights(made["id"])
            assert sent.sha256 == library.get(made["id"]).weights_sha256
            TwinCorrection().load_state_dict(safetensors.torch.load(sent.data))  # the UAV can load it
            with pytest.raises(Exception, match="HTTP 401"):
                RICClient(ric.url).put_policy(SEL, "p", {"tau": 0.5})
        finally:
            server.send_signal(signal.SIGINT)  # uvicorn's graceful shutdown
            rc = server.wait(30)
            ric.close()
    assert rc == 0, open(tmp_path / "server2.log").read()[-2000:]


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    try:  # a zombie is dead too
        with open(f"/proc/{pid}/stat") as fh:
            return fh.read().split(")")[-1].split()[0] != "Z"
    except FileNotFoundError:
        return False


def test_a_real_uvicorn_thread_and_the_http_client(ric):
    with BackgroundServer(create_app(ric)) as url, RICClient(url, token=TOKEN) as http:
        assert url.startswith("http://127.0.0.1:")
        local = ric.decide("york", PAPER_CITIES["york"])
        remote = http.decide("york", PAPER_CITIES["york"])
        assert remote["model"] == local["model"] and remote["scores"] == local["scores"]
        assert http.put_policy(SEL, "p", {"tau": 0.99})["enforceStatus"] == "ENFORCED"
        assert http.decide("york", york())["outcome"] == "fallback"
        assert http.dispatch(remote["decision_id"]).sha256 == local["model"]["weights_sha256"]
        with pytest.raises(Invalid, match="tau"):
            http.put_policy(SEL, "p", {"tau": -1})


# schemathesis ----------------------------------------------------------------------------------
LOOSE_SCHEMAS = ("/non-rt/library/models", "/non-rt/jobs/tl", "/non-rt/jobs/cl")
FUZZ_EXAMPLES = int(os.environ.get("ORAN_FUZZ_EXAMPLES", 5))  # per operation and mode: bounded, a few seconds in all


def test_openapi_fuzzing_finds_no_server_error(library):
    """Every operation of the OpenAPI document, with schema-conforming and non-conforming input,
    with the token: no 5xx, and every response as documented. (Called through ``as_strategy``:
    the fixture-based ``from_fixture`` loader of schemathesis 4.32 does not run on pytest 9.)"""
    from hypothesis import Phase, given
    from hypothesis.errors import Unsatisfiable
    from schemathesis import GenerationMode
    from schemathesis.specs.openapi.checks import positive_data_acceptance

    oran = ORAN(config(library)).start()
    try:
        schema = schemathesis.openapi.from_asgi("/openapi.json", create_app(oran))
        operations = [r.ok() for r in schema.get_all_operations()]
        assert len(operations) >= 20
        failures, calls = [], []
        for op in operations:
            for mode in (GenerationMode.POSITIVE, GenerationMode.NEGATIVE):

                @given(case=op.as_strategy(generation_mode=mode))
                @settings(
                    max_examples=FUZZ_EXAMPLES,
                    deadline=None,
                    database=None,
                    derandomize=True,
                    phases=[Phase.explicit, Phase.generate],
                    suppress_health_check=list(HealthCheck),
                )
                def run(case):  # called at once below, so `op` is this iteration's
                    # a library upload's weights must be base64 safetensors that fit the network, and a
                    # job's overrides are checked together (the memory they take, a batch within the
                    # buffer): more than a JSON schema can say, so schema-valid ones may get a 422
                    excluded = [positive_data_acceptance] if op.path in LOOSE_SCHEMAS else []  # noqa: B023
                    response = case.call_and_validate(headers=AUTH, excluded_checks=excluded)
                    calls.append(response.status_code)

                try:
                    run()
                except Unsatisfiable:  # no parameters and no body: nothing negative to send
                    assert mode == GenerationMode.NEGATIVE and op.method == "get", op.label
                except (
                    Exception,
                    BaseExceptionGroup,
                ) as err:  # collect every operation's failure, then report them together
                    failures.append(f"{op.label} ({mode}): {str(err)[:1500]}")
        assert not failures, "\n\n".join(failures)
        assert calls and max(calls) < 500 and len(calls) >= 2 * len(operations)
    finally:
        oran.close()


# the command line ---------------------------------------------------------------------------------
def test_cli_messages(tmp_path):
    out = subprocess.run(
        [sys.executable, "-m", "uav_tl.oran", "deploy", "--city", "ottawa", "--library", str(tmp_path / "empty")],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert out.returncode != 0 and "Traceback" not in out.stderr
    assert "is empty; build it with `python -m uav_tl.build_library`" in out.stderr
    cheap = subprocess.run(
        [sys.executable, "-c", "import sys, uav_tl.oran; print('torch' in sys.modules)"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert cheap.stdout.strip() == "False"


def test_serve_stays_on_loopback_unless_told(library, monkeypatch, capsys):
    import uvicorn

    from uav_tl.oran.__main__ import _is_loopback, main

    assert _is_loopback("127.0.0.1") and _is_loopback("::1") and _is_loopback("localhost")
    assert not _is_loopback("0.0.0.0") and not _is_loopback("192.168.1.4")
    served = []
    monkeypatch.setattr(uvicorn, "run", lambda app, **kw: served.append((app, kw)))
    monkeypatch.delenv("UAV_TL_ORAN_TOKEN", raising=False)
    main(["serve", "--library", str(library.root), "--no-jobs"])
    err = capsys.readouterr().err
    assert served[-1][1]["host"] == "127.0.0.1" and "BEYOND LOOPBACK" not in err
    token = err.split("write token is:")[1].split()[0]  # none given: one is made up and shown
    with TestClient(served[-1][0]) as client:
        assert _send(client, *WRITES[0], {"Authorization": f"Bearer {token}"}).status_code == 202
    main(["serve", "--library", str(library.root), "--no-jobs", "--host", "0.0.0.0", "--token", TOKEN])
    err = capsys.readouterr().err
    assert served[-1][1]["host"] == "0.0.0.0" and "WARNING: listening on 0.0.0.0:8710, BEYOND LOOPBACK" in err


def test_a_tl_job_from_a_given_model_takes_the_recipe_of_its_kind(ric, library):
    """A job naming its source model fine-tunes it as one transfer; a generalist with the recipe of
    +strategy=generalist (on the twin task, the default: the mapping learner, whose model it is)."""
    from uav_tl.oran.rapps import tl_config

    city_model = library.list(kind="city")[0]
    p = ric.submit_tl(city="ottawa", source_id=city_model.id, episodes=10)["params"]
    assert p["strategy"] == "transfer" and p["decision"] == {"forced_source_id": city_model.id}
    assert tl_config(p).strategy.name == "transfer"

    gen = library.add(
        ModelEntry(
            city="generalist",
            kind="generalist",
            features=PAPER_CITIES["york"].as_dict(),
            network=TwinCorrection.signature_for(),
            extra={"train_cities": ["york", "london"]},
        ),
        TwinCorrection().state_dict(),
    )
    p = ric.submit_tl(city="ottawa", source_id=gen.id, episodes=10)["params"]
    assert p["strategy"] == "generalist" and p["source_id"] == gen.id
    cfg = tl_config(p)
    assert cfg.strategy.name == "generalist" and cfg.agent.algorithm == "mapping" and cfg.env.prior == "analytic"


def test_job_params_are_stored_resolved(ric):
    from uav_tl.cities.catalog import CityConfig, build_city

    job = ric.submit_tl(city="ottawa", episodes=10)
    p = job["params"]
    d = ric.decide("ottawa", build_city(CityConfig(name="ottawa", source="builtin")).features())
    assert p["source_id"] == d["model"]["id"] and p["strategy"] == "selection"
    assert p["decision"]["scores"] == {s["city"]: s["score"] for s in d["scores"]}
    assert json.loads(json.dumps(p)) == p
    from uav_tl.oran.rapps import tl_config

    ric.put_policy(
        SEL,
        "x",
        {
            "tau": 0.3,
            "weights": {"height": 1, "coverage": 0, "uav_altitude": 0, "map_size": 0, "stations": 0},
            "selectable": "all",
        },
    )
    cfg = tl_config(ric.submit_tl(city="ottawa", episodes=10)["params"])
    assert (cfg.strategy.tau, cfg.strategy.w_height, cfg.strategy.w_coverage, cfg.strategy.selectable) == (
        0.3,
        1,
        0,
        "all",
    )
    assert cfg.train.max_episodes == 10 and cfg.city.name == "ottawa" and cfg.resume


def test_a_tl_job_override_takes_json_integers_written_as_floats():
    """JSON's 16.0 is an integer, alone and in a list (the schema says integer; the fuzzer sent a
    list of them and got a 422); 16.5 is not."""
    from uav_tl.oran.errors import Invalid
    from uav_tl.oran.rapps import tl_config

    cfg = tl_config({"city": "ottawa", "overrides": {"agent.channels": [8, 16.0], "agent.batch_size": 64.0}})
    assert cfg.agent.channels == [8, 16] and cfg.agent.batch_size == 64
    with pytest.raises(Invalid, match="agent.channels"):
        tl_config({"city": "ottawa", "overrides": {"agent.channels": [8, 16.5]}})


@pytest.mark.parametrize("strategy", ["selection", "scratch"])
def test_a_tl_job_trains_what_the_command_line_trains(strategy):
    """A TL job's config is the command line's (the same YAML groups), apart from what the rApp sets."""
    from dataclasses import asdict

    from uav_tl.config import compose_experiment
    from uav_tl.oran.rapps import tl_config

    job = asdict(tl_config({"city": "ottawa", "strategy": strategy}))
    cli = asdict(compose_experiment([f"+strategy={strategy}", "city=ottawa"]))
    for group in ("city", "radio", "env", "agent", "finetune", "eval", "strategy"):
        assert job[group] == cli[group], group
    assert job["train"] == {**cli["train"], "progress": False}  # the job logs its own progress
    assert job["train"]["max_episodes"] == {"selection": 6000, "scratch": 20000}[strategy]


def test_the_generalist_fallback_rule_serves_a_generalist_that_never_saw_the_city(library):
    """Below tau, ``fallback: generalist`` serves the newest generalist (of the network a TL job
    from it builds) whose training cities leave the new city out, and its TL job fine-tunes it with
    the generalist's recipe; where every generalist trained in the city, M_G as under ``mg``."""
    from uav_tl.agent import AgentConfig, make_agent
    from uav_tl.config import compose_experiment
    from uav_tl.env import move_spec
    from uav_tl.oran.rapps import tl_config

    crop = compose_experiment(["+strategy=generalist", "env=crop", "agent=vin"]).env
    twin = (TwinCorrection.signature_for(), TwinCorrection().state_dict())  # what +strategy=generalist builds
    cnn = make_agent(AgentConfig(network="cnn", channels=[4], hidden=[8]), crop, move_spec())
    f = PAPER_CITIES["york"].as_dict()

    def generalist(model, cities):
        network, weights = model
        entry = ModelEntry(
            city="generalist", kind="generalist", features=f, network=network, extra={"train_cities": cities}
        )
        return library.add(entry, weights)

    held_out = generalist(twin, ["london", "beijing"])
    newer = generalist(twin, ["york", "london"])  # newer, but it trained in york
    generalist((cnn.network_signature(), cnn.network_weights()), ["london"])  # newest, not the network a TL job builds
    body = {"tau": 1.0, "weights": {"height": 1, "coverage": 1, "uav_altitude": 1, "map_size": 1, "stations": 1}}
    with ORAN(config(library)) as ric:
        ric.put_policy(SEL, "gen", {**body, "fallback": "generalist"})
        d = ric.decide("york", PAPER_CITIES["york"])
        assert d["outcome"] == "generalist" and d["fallback"] and d["model"]["id"] == held_out.id
        p = ric.submit_tl(city="york", decision_id=d["decision_id"], episodes=10)["params"]
        assert p["strategy"] == "generalist" and p["source_id"] == held_out.id
        assert tl_config(p).agent.algorithm == "mapping"
        assert ric.decide("ottawa", PAPER_CITIES["ottawa"])["model"]["id"] == newer.id  # the newest held out
        assert ric.decide("london", PAPER_CITIES["london"])["outcome"] == "fallback"  # both trained there: M_G
        ric.put_policy(SEL, "gen", {**body, "fallback": "mg"})
        assert ric.decide("york", PAPER_CITIES["york"])["model"]["kind"] == "fallback"
