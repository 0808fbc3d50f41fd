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

Library entries are synthetic: n random cities as an in-memory [n, 6] feature matrix
(:class:`~uav_tl.oran.near_rt.StaticCandidates`) plus M_G, with the default policy (tau 0.6,
equal weights); queries cycle through 100 random cities. Both paths are checked to choose the same
model. Targets: ``inprocess_p99_ms`` <= 1 and ``http_p99_ms`` <= 10 at every n. The last line of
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
    import uvicorn

    from uav_tl.oran.app import create_app

    with tempfile.TemporaryDirectory() as state:
        app = create_app(make_ric(n, seed, state))
        uvicorn.run(app, host="127.0.0.1", port=port, log_level="warning", access_log=False)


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


def bench_http(n: int, seed: int, reps: int, threads: int, seconds: float) -> tuple[dict, list]:
    import httpx

    port = free_port()
    server = subprocess.Popen(
        [sys.executable, __file__, "--serve", str(n), "--seed", str(seed), "--port", str(port)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )
    url = f"http://127.0.0.1:{port}"
    try:
        deadline = time.monotonic() + 120
        while True:
            try:
                if httpx.get(url + "/a1-p/healthcheck", timeout=1).status_code == 200:
                    break
            except httpx.HTTPError:
                pass
            if server.poll() is not None or time.monotonic() > deadline:
                raise RuntimeError(f"the server did not start: {server.stderr.read()[-2000:]}")
            time.sleep(0.2)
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


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--reps", type=int, default=2000, help="timed decisions per size and path")
    ap.add_argument("--threads", type=int, default=4, help="client threads of the load test")
    ap.add_argument("--seconds", type=float, default=3.0, help="duration of the load test per size")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--save", help="also write the JSON result to this file")
    ap.add_argument("--serve", type=int, help=argparse.SUPPRESS)  # internal: the server process
    ap.add_argument("--port", type=int, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.serve is not None:
        return serve(args.serve, args.seed, args.port)
    result: dict = {}
    with tempfile.TemporaryDirectory() as state:
        for n in SIZES:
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
    result["throughput_threads"] = args.threads
    result["throughput_seconds"] = args.seconds
    result["inprocess_p99_target_met"] = all(result[f"inprocess_p99_ms_n{n}"] <= 1.0 for n in SIZES)
    result["http_p99_target_met"] = all(result[f"http_p99_ms_n{n}"] <= 10.0 for n in SIZES)
    result["cpu_count"] = os.cpu_count()
    line = json.dumps(result)
    if args.save:
        with open(args.save, "w") as fh:
            fh.write(line + "\n")
    print(line)


if __name__ == "__main__":
    main()
