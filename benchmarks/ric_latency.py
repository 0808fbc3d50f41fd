"""Near-RT RIC decision latency (docs/method.md §6: a 10 ms - 1 s control loop), in process and over HTTP.

What is compared, at libraries of 10, 1 000 and 10 000 entries:

* ``inprocess``: :meth:`uav_tl.oran.ORAN.decide` -- the method the HTTP route calls: validation of
  the request (pydantic), the library snapshot check, normalisers, the five factors of every
  candidate, selection under the A1 policy in effect, the top-k scores, the decision record and
  its timing. Wall time per call (``perf_counter_ns``); ``inprocess_cpu`` is this thread's CPU time
  (``thread_time_ns``), which other processes on a shared machine cannot inflate.
* ``http``: ``POST /near-rt/decisions`` to a real uvicorn server on 127.0.0.1 (its own process, so
  client and server do not share a GIL), over one keep-alive httpx connection: the round trip as
  the UAV sees it, JSON both ways. ``xapp`` is the server's own timing of the same decisions
  (``latency_ms`` of each answer), i.e. the HTTP time minus transport and serialisation.
* ``http_throughput_dps``: decisions per second with ``--threads`` client threads (one httpx
  client each) hammering the server for ``--seconds`` s: a bounded local load.
* ``decision_p99_ms_under_uploads``: the HTTP decision round trip while the library is written to.
  The server runs over a real SQLite library (four cities and M_G); ``--uploaders`` client threads
  (8) each upload ``--uploads`` models (20) of one city through ``POST /non-rt/library/models``
  while ``--deciders`` threads (4) keep asking for decisions in that city; the percentiles are over
  the decisions made while uploads were running. Target: <= 25 ms on 2 cores, every upload stored.
  ``decision_p99_ms_no_uploads`` is the same deciders' for ``--seconds`` s before the uploads start.

Library entries are synthetic: n random cities as an in-memory [n, 6] feature matrix
(:class:`~uav_tl.oran.near_rt.StaticCandidates`) plus M_G, with the default policy (tau 0.6,
equal weights); queries cycle through 100 random cities. Both paths are checked to choose the same
model. Targets: ``inprocess_p99_ms`` <= 1 and ``http_p99_ms`` <= 10 at every n (the synthetic
library); ``decision_p99_ms_under_uploads`` <= 25 (the real one). The last line of
output is one JSON object (``--save PATH`` also writes it to a file).

    python benchmarks/ric_latency.py --save benchmarks/results/ric_latency.json
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import threading
import time

import numpy as np

SIZES = (10, 1_000, 10_000)
LOW = [1e5, 0.1, 5.0, 20.0, 1, 30.0]  # FEATURE_NAMES order: area, coverage, mean h, max h, stations, altitude
HIGH = [2e6, 0.9, 40.0, 300.0, 12, 200.0]
FEATURES = ("area_m2", "coverage", "mean_height", "max_height", "n_stations", "uav_altitude")
TOKEN = "ric-latency-benchmark"  # the upload load's write token (a loopback server of its own)
UPLOAD_CITY = "beijing"


def random_matrix(n: int, seed: int) -> np.ndarray:
    x = np.random.default_rng(seed).uniform(LOW, HIGH, size=(n, 6))
    x[:, 3] = np.maximum(x[:, 2], x[:, 3])
    x[:, 4] = np.round(x[:, 4])
    return x


def queries(seed: int, k: int = 100) -> list[dict]:
    return [dict(zip(FEATURES, [*row[:4], int(row[4]), row[5]])) for row in random_matrix(k, seed + 1).tolist()]


def make_ric(n: int, seed: int, state: str):
    from uav_tl.oran import ORAN, ORANConfig
    from uav_tl.oran.near_rt import StaticCandidates

    mg = {
        "id": "synthetic-mg",
        "city": "synthetic_average",
        "kind": "fallback",
        "version": 1,
        "strategy": "synthetic",
        "features": dict(zip(FEATURES, map(float, random_matrix(1, seed + 2)[0]))),
        "created_at": 0.0,
        "weights_sha256": "",
    }
    cands = StaticCandidates(random_matrix(n, seed), fallback=mg)
    return ORAN(
        ORANConfig(library=os.path.join(state, "lib"), state_dir=os.path.join(state, f"state{n}"), run_jobs=False),
        candidates=cands,
    ).start()


def serve(n: int, seed: int, port: int) -> None:
    """The server side: the RICs over a synthetic library of n entries, on 127.0.0.1:port."""
    with tempfile.TemporaryDirectory() as state:
        run_server(make_ric(n, seed, state), port)


def serve_library(root: str, port: int) -> None:
    """The server side of the upload load: the RICs over the real library at ``root``."""
    from uav_tl.oran import ORAN, ORANConfig

    run_server(ORAN(ORANConfig(library=root, token=TOKEN, run_jobs=False)), port)


def run_server(ric, port: int) -> None:
    import uvicorn

    from uav_tl.oran.app import create_app

    uvicorn.run(create_app(ric), host="127.0.0.1", port=port, log_level="warning", access_log=False)


def pct(xs, q) -> float:
    return round(float(np.percentile(np.asarray(xs, dtype=np.float64), q)), 4)


def bench_inprocess(n: int, seed: int, reps: int, state: str) -> tuple[dict, list]:
    ric = make_ric(n, seed, state)
    qs = queries(seed)
    for i in range(200):
        ric.decide(f"q{i % 100}", qs[i % 100])
    wall, cpu = [], []
    for i in range(reps):
        q = qs[i % 100]
        c0, t0 = time.thread_time_ns(), time.perf_counter_ns()
        ric.decide(f"q{i % 100}", q)
        wall.append((time.perf_counter_ns() - t0) / 1e6)
        cpu.append((time.thread_time_ns() - c0) / 1e6)
    chosen = [ric.decide(f"q{i}", qs[i])["model"]["id"] for i in range(100)]
    ric.close()
    return {
        f"inprocess_p50_ms_n{n}": pct(wall, 50),
        f"inprocess_p99_ms_n{n}": pct(wall, 99),
        f"inprocess_cpu_p99_ms_n{n}": pct(cpu, 99),
    }, chosen


def free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def start_server(*args: str) -> tuple[subprocess.Popen, str]:
    """This script as the server process (``args`` say which), once it answers on its port. Its
    log goes to a file (a pipe nobody reads would block the server once full)."""
    import httpx

    port = free_port()
    log = tempfile.TemporaryFile("w+")
    server = subprocess.Popen(
        [sys.executable, __file__, *args, "--port", str(port)], stdout=subprocess.DEVNULL, stderr=log, text=True
    )
    url = f"http://127.0.0.1:{port}"
    deadline = time.monotonic() + 120
    while True:
        try:
            if httpx.get(url + "/a1-p/healthcheck", timeout=1).status_code == 200:
                return server, url
        except httpx.HTTPError:
            pass
        if server.poll() is not None or time.monotonic() > deadline:
            server.kill()
            server.wait()
            log.seek(0)
            raise RuntimeError(f"the server did not start: {log.read()[-2000:]}")
        time.sleep(0.2)


def bench_http(n: int, seed: int, reps: int, threads: int, seconds: float) -> tuple[dict, list]:
    import httpx

    server, url = start_server("--serve", str(n), "--seed", str(seed))
    try:
        qs = queries(seed)
        bodies = [json.dumps({"city": f"q{i}", "features": q, "top_k": 10}).encode() for i, q in enumerate(qs)]
        headers = {"content-type": "application/json"}
        with httpx.Client(base_url=url, timeout=10) as client:
            for i in range(200):
                client.post("/near-rt/decisions", content=bodies[i % 100], headers=headers).raise_for_status()
            wall, xapp = [], []
            for i in range(reps):
                t0 = time.perf_counter_ns()
                r = client.post("/near-rt/decisions", content=bodies[i % 100], headers=headers)
                wall.append((time.perf_counter_ns() - t0) / 1e6)
                r.raise_for_status()
                xapp.append(r.json()["latency_ms"])
            chosen = [
                client.post("/near-rt/decisions", content=bodies[i], headers=headers).json()["model"]["id"]
                for i in range(100)
            ]
            breaches = client.get("/near-rt/stats").json()["breaches"]
        counts = [0] * threads
        stop = threading.Event()

        def load(k: int) -> None:
            with httpx.Client(base_url=url, timeout=10) as c:
                i = k
                while not stop.is_set():
                    c.post("/near-rt/decisions", content=bodies[i % 100], headers=headers).raise_for_status()
                    counts[k] += 1
                    i += threads

        workers = [threading.Thread(target=load, args=(k,)) for k in range(threads)]
        t0 = time.perf_counter()
        for w in workers:
            w.start()
        time.sleep(seconds)
        stop.set()
        for w in workers:
            w.join()
        elapsed = time.perf_counter() - t0
    finally:
        server.terminate()
        server.wait(30)
    return {
        f"http_p50_ms_n{n}": pct(wall, 50),
        f"http_p99_ms_n{n}": pct(wall, 99),
        f"xapp_p50_ms_n{n}": pct(xapp, 50),
        f"xapp_p99_ms_n{n}": pct(xapp, 99),
        f"http_budget_breaches_n{n}": breaches,
        f"http_throughput_dps_n{n}": round(sum(counts) / elapsed, 1),
    }, chosen


def make_library(root: str) -> bytes:
    """A real library at ``root`` (four cities and M_G) and the JSON body of one upload to it."""
    import base64

    import safetensors.torch
    import torch

    from uav_tl.agent import AgentConfig, network_signature_for
    from uav_tl.agent.network import build_network
    from uav_tl.cities import PAPER_CITIES
    from uav_tl.env import WorldConfig
    from uav_tl.library import ModelEntry, SQLiteLibrary

    net = network_signature_for(AgentConfig(), WorldConfig())  # the default run's network
    torch.manual_seed(0)
    weights = build_network(net).state_dict()
    lib = SQLiteLibrary(root)
    for city, kind in (("birmingham", "city"), ("manchester", "city"), ("london", "city"), ("rosslyn", "city")):
        lib.add(ModelEntry(city=city, kind=kind, features=PAPER_CITIES[city].as_dict(), network=net), weights)
    york = PAPER_CITIES["york"].as_dict()
    lib.add(ModelEntry(city="synthetic_average", kind="fallback", features=york, network=net), weights)
    upload = {
        "city": UPLOAD_CITY,
        "features": PAPER_CITIES[UPLOAD_CITY].as_dict(),
        "network": net,
        "t_adapt_episodes": 500,
        "weights_safetensors_b64": base64.b64encode(safetensors.torch.save(weights)).decode(),
    }
    return json.dumps(upload).encode()


def bench_under_uploads(uploaders: int, uploads: int, deciders: int, quiet_s: float) -> dict:
    """Decision latency while ``uploaders`` threads each upload ``uploads`` models of one city and
    ``deciders`` threads ask for decisions in that city (a real library, over loopback HTTP); and,
    first, the same deciders' for ``quiet_s`` seconds without uploads."""
    import httpx

    from uav_tl.cities import PAPER_CITIES
    from uav_tl.library import SQLiteLibrary

    with tempfile.TemporaryDirectory() as state:
        root = os.path.join(state, "lib")
        upload = make_library(root)
        decision = json.dumps({"city": UPLOAD_CITY, "features": PAPER_CITIES[UPLOAD_CITY].as_dict()}).encode()
        server, url = start_server("--serve-library", root)
        headers = {"content-type": "application/json"}
        auth = {**headers, "authorization": f"Bearer {TOKEN}"}
        wall: dict[str, list[float]] = {"quiet": [], "uploads": []}
        xapp: list[float] = []
        failures: list[str] = []
        phase = ["warm-up"]
        stop = threading.Event()

        def decide() -> None:
            with httpx.Client(base_url=url, timeout=60) as c:
                while not stop.is_set():
                    t0 = time.perf_counter_ns()
                    r = c.post("/near-rt/decisions", content=decision, headers=headers)
                    ms = (time.perf_counter_ns() - t0) / 1e6
                    if r.status_code != 200:
                        failures.append(f"decision: {r.status_code} {r.text[:200]}")
                    elif phase[0] in wall:
                        wall[phase[0]].append(ms)
                        if phase[0] == "uploads":
                            xapp.append(r.json()["latency_ms"])

        def add() -> None:
            with httpx.Client(base_url=url, timeout=60) as c:
                for _ in range(uploads):
                    r = c.post("/non-rt/library/models", content=upload, headers=auth)
                    if r.status_code != 201:
                        failures.append(f"upload: {r.status_code} {r.text[:200]}")

        try:
            with httpx.Client(base_url=url, timeout=60) as c:  # warm up: the first decisions read the library
                for _ in range(50):
                    c.post("/near-rt/decisions", content=decision, headers=headers).raise_for_status()
                before = c.get("/near-rt/stats").json()["breaches"]
            readers = [threading.Thread(target=decide) for _ in range(deciders)]
            writers = [threading.Thread(target=add) for _ in range(uploaders)]
            for t in readers:
                t.start()
            time.sleep(0.5)
            phase[0] = "quiet"
            time.sleep(quiet_s)
            phase[0] = "uploads"
            t0 = time.perf_counter()
            for t in writers:
                t.start()
            for t in writers:
                t.join()
            elapsed = time.perf_counter() - t0
            phase[0] = "done"
            stop.set()
            for t in readers:
                t.join()
            with httpx.Client(base_url=url, timeout=60) as c:
                breaches = c.get("/near-rt/stats").json()["breaches"] - before
        finally:
            stop.set()
            server.terminate()
            server.wait(30)
        stored = len(SQLiteLibrary(root).list(city=UPLOAD_CITY))
    if failures or stored != uploaders * uploads:
        raise RuntimeError(
            f"{len(failures)} failed request(s), {stored} of {uploaders * uploads} uploads stored: {failures[:3]}"
        )
    return {
        "decision_p50_ms_no_uploads": pct(wall["quiet"], 50),
        "decision_p99_ms_no_uploads": pct(wall["quiet"], 99),
        "decision_p50_ms_under_uploads": pct(wall["uploads"], 50),
        "decision_p99_ms_under_uploads": pct(wall["uploads"], 99),
        "decision_max_ms_under_uploads": round(max(wall["uploads"]), 4),
        "xapp_p99_ms_under_uploads": pct(xapp, 99),
        "budget_breaches_under_uploads": breaches,
        "decisions_under_uploads": len(wall["uploads"]),
        "uploads_per_s": round(uploaders * uploads / elapsed, 1),
        "uploaders": uploaders,
        "uploads_per_uploader": uploads,
        "deciders": deciders,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--reps", type=int, default=2000, help="timed decisions per size and path")
    ap.add_argument("--threads", type=int, default=4, help="client threads of the load test")
    ap.add_argument(
        "--seconds", type=float, default=3.0, help="duration of the load test per size (and of the quiet decisions)"
    )
    ap.add_argument("--uploaders", type=int, default=8, help="uploader threads of the upload load")
    ap.add_argument("--uploads", type=int, default=20, help="uploads per uploader thread")
    ap.add_argument("--deciders", type=int, default=4, help="decision threads of the upload load")
    ap.add_argument("--only-uploads", action="store_true", help="run the upload load only")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--save", help="also write the JSON result to this file")
    ap.add_argument("--serve", type=int, help=argparse.SUPPRESS)  # internal: the server process
    ap.add_argument("--serve-library", help=argparse.SUPPRESS)
    ap.add_argument("--port", type=int, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.serve is not None:
        return serve(args.serve, args.seed, args.port)
    if args.serve_library is not None:
        return serve_library(args.serve_library, args.port)
    result: dict = {}
    sizes = () if args.only_uploads else SIZES
    with tempfile.TemporaryDirectory() as state:
        for n in sizes:
            local, chosen_local = bench_inprocess(n, args.seed, args.reps, state)
            remote, chosen_remote = bench_http(n, args.seed, args.reps, args.threads, args.seconds)
            assert chosen_local == chosen_remote, f"in-process and HTTP decisions differ at n={n}"
            result.update(local)
            result.update(remote)
            print(
                f"n={n}: in process p50 {local[f'inprocess_p50_ms_n{n}']} ms, "
                f"p99 {local[f'inprocess_p99_ms_n{n}']} ms; "
                f"HTTP p50 {remote[f'http_p50_ms_n{n}']} ms, p99 {remote[f'http_p99_ms_n{n}']} ms; "
                f"{remote[f'http_throughput_dps_n{n}']} decisions/s with {args.threads} threads",
                flush=True,
            )
    if sizes:
        result["throughput_threads"] = args.threads
        result["throughput_seconds"] = args.seconds
        result["inprocess_p99_target_met"] = all(result[f"inprocess_p99_ms_n{n}"] <= 1.0 for n in sizes)
        result["http_p99_target_met"] = all(result[f"http_p99_ms_n{n}"] <= 10.0 for n in sizes)
    loaded = bench_under_uploads(args.uploaders, args.uploads, args.deciders, args.seconds)
    print(
        f"under uploads ({args.uploaders} x {args.uploads} uploads, {args.deciders} decision threads): decision "
        f"p50 {loaded['decision_p50_ms_under_uploads']} ms, p99 {loaded['decision_p99_ms_under_uploads']} ms "
        f"(without uploads {loaded['decision_p99_ms_no_uploads']} ms), "
        f"{loaded['budget_breaches_under_uploads']} budget breaches, {loaded['uploads_per_s']} uploads/s",
        flush=True,
    )
    result.update(loaded)
    result["under_uploads_target_met"] = loaded["decision_p99_ms_under_uploads"] <= 25.0
    result["cpu_count"] = os.cpu_count()
    line = json.dumps(result)
    if args.save:
        with open(args.save, "w") as fh:
            fh.write(line + "\n")
    print(line)


if __name__ == "__main__":
    main()
