"""Latency of city similarity and model selection (docs/method.md §4.3, §6: the near-RT RIC's 10 ms - 1 s loop).

Measured: wall time (``time.perf_counter_ns``) of one call that scores a new city against every
library entry (five factors, normalisers over the library plus the new city, equal weights) and
picks the model or the fallback (tau 0.6), over libraries of 10, 1 000 and 10 000 random cities:

* ``select``: :func:`uav_tl.transfer.select` on a precomputed [n, 6] feature matrix (how a
  library would keep its features);
* ``select_build``: the same, including building that matrix from a list of ``CityFeatures``
  (:func:`uav_tl.transfer.feature_matrix`);
* ``python_loop`` (the baseline): a pure-Python loop computing the same normalisers, factors,
  composite and argmax over rows held as tuples of floats; ``python_loop_objects`` does the same
  reading the ``CityFeatures`` objects directly (the baseline for ``select_build``).

Every contender's choice is checked against ``select``. Reported per size n: p50 and p99 in ms
over interleaved repetitions (2 000, fewer where a call is slow) and the speedup of the p50s
(python loop / numpy). On a shared machine the wall-clock tail mostly measures other processes
taking the CPU, so ``select_cpu_p99_ms_n{n}`` adds the p99 of this thread's CPU time
(``time.thread_time_ns``) per ``select`` call. The last line is one JSON object.
Target: ``select_p99_ms_n10000`` <= 1.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from uav_tl.cities.features import CityFeatures
from uav_tl.transfer import feature_matrix, select

TAU = 0.6
LOW = [1e5, 0.1, 5.0, 20.0, 1, 30.0]
HIGH = [2e6, 0.9, 40.0, 300.0, 12, 200.0]


def random_cities(n: int, rng: np.random.Generator) -> list[CityFeatures]:
    x = rng.uniform(LOW, HIGH, size=(n, 6))
    return [CityFeatures(a, c, mh, max(mh, xh), int(ns), alt) for a, c, mh, xh, ns, alt in x.tolist()]


def python_select(new: tuple, rows: list[tuple], tau: float = TAU) -> int | None:
    """The same selection, one entry at a time (rows in FEATURE_NAMES order)."""
    area, cov, mean_h, _, n_st, alt = new
    lo_h = hi_h = mean_h
    lo_a = hi_a = area
    lo_alt = hi_alt = alt
    n_max = n_st
    for r in rows:
        lo_a, hi_a = min(lo_a, r[0]), max(hi_a, r[0])
        lo_h, hi_h = min(lo_h, r[2]), max(hi_h, r[2])
        n_max = max(n_max, r[4])
        lo_alt, hi_alt = min(lo_alt, r[5]), max(hi_alt, r[5])
    eps = 1e-12
    dh, da, dalt, dn = max(hi_h - lo_h, eps), max(hi_a - lo_a, eps), max(hi_alt - lo_alt, eps), max(n_max, eps)
    best, best_s = None, -1.0
    for i, r in enumerate(rows):
        s = (
            min(max(1 - abs(mean_h - r[2]) / dh, 0.0), 1.0)
            + min(max(1 - abs(cov - r[1]), 0.0), 1.0)
            + min(max(1 - abs(alt - r[5]) / dalt, 0.0), 1.0)
            + min(max(1 - abs(area - r[0]) / da, 0.0), 1.0)
            + min(max(1 - abs(n_st - r[4]) / dn, 0.0), 1.0)
        ) / 5
        if s > best_s:
            best, best_s = i, s
    return best if best_s >= tau else None


def python_select_objects(new: CityFeatures, library: list[CityFeatures]) -> int | None:
    rows = [(c.area_m2, c.coverage, c.mean_height, c.max_height, c.n_stations, c.uav_altitude) for c in library]
    return python_select(tuple(new.as_vector().tolist()), rows)


def percentiles_ms(ns: list[int]) -> tuple[float, float]:
    a = np.asarray(ns, dtype=np.float64) / 1e6
    return float(np.percentile(a, 50)), float(np.percentile(a, 99))


def bench(n: int, reps: int, slow_reps: int, rng: np.random.Generator) -> dict:
    library = random_cities(n, rng)
    new = random_cities(1, rng)[0]
    matrix = feature_matrix(library)
    rows = [tuple(r) for r in matrix.tolist()]
    new_t = tuple(new.as_vector().tolist())
    expected = select(new, matrix, TAU).index
    contenders = {
        "select": (lambda: select(new, matrix, TAU).index, reps),
        "select_build": (lambda: select(new, feature_matrix(library), TAU).index, slow_reps),
        "python_loop": (lambda: python_select(new_t, rows), slow_reps),
        "python_loop_objects": (lambda: python_select_objects(new, library), slow_reps),
    }
    times: dict[str, list[int]] = {k: [] for k in contenders}
    cpu: dict[str, list[int]] = {k: [] for k in contenders}
    for name, (fn, _) in contenders.items():
        assert fn() == expected, f"{name} chose differently from select at n={n}"
    for rep in range(reps):  # interleaved, so drifts of a shared machine hit every contender
        for name, (fn, k) in contenders.items():
            if rep < k:
                c0, t0 = time.thread_time_ns(), time.perf_counter_ns()
                fn()
                times[name].append(time.perf_counter_ns() - t0)
                cpu[name].append(time.thread_time_ns() - c0)
    out = {}
    for name, ns in times.items():
        p50, p99 = percentiles_ms(ns)
        out[f"{name}_p50_ms_n{n}"], out[f"{name}_p99_ms_n{n}"] = round(p50, 4), round(p99, 4)
    out[f"select_cpu_p99_ms_n{n}"] = round(percentiles_ms(cpu["select"])[1], 4)
    out[f"speedup_vs_python_loop_n{n}"] = round(out[f"python_loop_p50_ms_n{n}"] / out[f"select_p50_ms_n{n}"], 1)
    out[f"speedup_build_vs_python_loop_objects_n{n}"] = round(
        out[f"python_loop_objects_p50_ms_n{n}"] / out[f"select_build_p50_ms_n{n}"], 1
    )
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--reps", type=int, default=2000)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    rng = np.random.default_rng(args.seed)
    result: dict = {}
    for n in (10, 1_000, 10_000):
        slow = args.reps if n < 10_000 else max(args.reps // 10, 20)
        result.update(bench(n, args.reps, slow, rng))
        print(
            f"n={n}: select p50 {result[f'select_p50_ms_n{n}']} ms, p99 {result[f'select_p99_ms_n{n}']} ms; "
            f"python loop p50 {result[f'python_loop_p50_ms_n{n}']} ms",
            flush=True,
        )
    print(json.dumps(result))


if __name__ == "__main__":
    main()
