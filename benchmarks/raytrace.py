"""Ray-tracing cost and sampling adequacy of `uav_tl.radio.raytrace.trace_path_gain` on the CPU.

Measures, with Sionna RT 2.2.0 on Dr.Jit's LLVM backend (all CPU threads), 450 MHz, SBR with
max_depth 3, diffraction on, refraction off, half-wave V dipoles, flat measurement plane at the
UAV altitude on the city's 5 m grid:

* ``munich_s_per_map_1e7``: wall seconds for one map (scene load + solver) of Munich
  (``sionna_city("munich")``: default 960 m x 630 m window, 192 x 126 cells, 5 stations, UAV at
  100 m) with 1e7 rays per station; ``munich_s_per_station_1e7`` is that divided by 5.
* ``twin_s_per_map_1e7``: the same for the procedural twin of Manchester
  (``twin_city("manchester")``: 5 stations, about 1.03 km2, UAV at 100 m, extruded footprints).
* ``no_ray_fraction_munich_1e6`` / ``_1e7``: share of (station, cell) pairs no ray reached.
  Every cell of Munich's window at 100 m is above the roofs, so these are sampling holes only.
* ``munich_s_per_map_1e6_first_call_incl_jit``: the first trace of the process, which also
  compiles Dr.Jit's kernels; the later figures reuse the compiled kernels.
* ``target_s_per_map``: 30 s; ``target_met_munich`` / ``target_met_twin`` compare against it.
* ``twin_topup_*``: the twin again with the library's coverage check (another 1e7 rays per
  station while more than 2 % of pairs got none, up to 4e7): seconds and the no-ray fraction left.
* Baseline, same run: ``analytic_s_per_map_*`` is the analytic 3GPP channel on the same city
  and grid; ``raytrace_vs_analytic_cost_*`` the ratio of the two (how much dearer a traced map
  is), and ``munich_median_abs_gain_diff_db`` the median |ray-traced - analytic| path gain over
  the station-cell pairs both models reach (how far the fallback is from the tracer).

The figures are printed as one JSON object on the last line of output.

    python benchmarks/raytrace.py
"""

from __future__ import annotations

import json
import resource
import sys
import time

TARGET_S = 30.0


def main() -> None:
    import numpy as np

    from uav_tl.cities.procedural import twin_city
    from uav_tl.cities.sionna_scenes import sionna_city
    from uav_tl.radio.analytic import analytic_path_gain
    from uav_tl.radio.raytrace import sionna, trace_path_gain

    _, _, dr = sionna()
    settings = dict(frequency_hz=450e6, max_depth=3, diffraction=True)
    out = {"threads": dr.thread_count()}

    t = time.perf_counter()
    munich = sionna_city("munich")
    out["munich_city_measure_s"] = round(time.perf_counter() - t, 2)
    twin = twin_city("manchester")
    out["munich_cells"] = int(munich.heights.size)
    out["twin_cells"] = int(twin.heights.size)
    out["twin_buildings"] = len(twin.buildings)

    r = trace_path_gain(munich, samples_per_tx=1_000_000, **settings)
    out["munich_s_per_map_1e6_first_call_incl_jit"] = round(r.seconds, 2)
    out["no_ray_fraction_munich_1e6"] = round(r.no_ray_fraction, 4)
    print(f"munich 1e6: {r.seconds:.1f} s, no-ray {r.no_ray_fraction:.4f}", flush=True)

    r = trace_path_gain(munich, samples_per_tx=10_000_000, **settings)
    munich_rt = r.path_gain
    out["munich_s_per_map_1e7"] = round(r.seconds, 2)
    out["munich_s_per_station_1e7"] = round(r.seconds / len(munich.stations), 2)
    out["no_ray_fraction_munich_1e7"] = round(r.no_ray_fraction, 4)
    print(f"munich 1e7: {r.seconds:.1f} s, no-ray {r.no_ray_fraction:.4f}", flush=True)

    r = trace_path_gain(twin, samples_per_tx=10_000_000, **settings)
    out["twin_s_per_map_1e7"] = round(r.seconds, 2)
    out["no_ray_fraction_twin_1e7"] = round(r.no_ray_fraction, 4)
    print(f"twin 1e7: {r.seconds:.1f} s, no-ray {r.no_ray_fraction:.4f}", flush=True)

    r = trace_path_gain(
        twin, samples_per_tx=10_000_000, max_no_ray_fraction=0.02, max_samples_per_tx=40_000_000, **settings
    )
    out["twin_topup_s_per_map"] = round(r.seconds, 2)
    out["twin_topup_rays_per_station"] = r.settings["samples_shot_per_tx"]
    out["no_ray_fraction_twin_topup"] = round(r.no_ray_fraction, 4)
    print(f"twin with top-up: {r.seconds:.1f} s, no-ray {r.no_ray_fraction:.4f}", flush=True)

    for name, city in (("munich", munich), ("twin", twin)):
        t = time.perf_counter()
        gain = analytic_path_gain(city, settings["frequency_hz"])
        out[f"analytic_s_per_map_{name}"] = round(time.perf_counter() - t, 3)
        out[f"raytrace_vs_analytic_cost_{name}"] = round(
            out[f"{name}_s_per_map_1e7"] / out[f"analytic_s_per_map_{name}"], 1
        )
        if name == "munich":
            both = (munich_rt > 0) & (gain > 0)
            diff = 10 * np.log10(munich_rt[both]) - 10 * np.log10(gain[both])
            out["munich_median_abs_gain_diff_db"] = round(float(np.median(np.abs(diff))), 2)
            out["munich_median_gain_diff_db"] = round(float(np.median(diff)), 2)

    out["target_s_per_map"] = TARGET_S
    out["target_met_munich"] = out["munich_s_per_map_1e7"] <= TARGET_S
    out["target_met_twin"] = out["twin_s_per_map_1e7"] <= TARGET_S
    out["peak_rss_mib"] = round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, 1)
    out["versions"] = r.versions
    print(json.dumps(out))


if __name__ == "__main__":
    sys.exit(main())
