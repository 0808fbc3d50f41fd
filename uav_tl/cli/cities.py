"""``python -m uav_tl.cities``: list the built-in cities with their features, render their maps,
and (re)build their radio maps.

    python -m uav_tl.cities list [--json]
    python -m uav_tl.cities maps [--json]
    python -m uav_tl.cities render york [--out figures/] [--channel analytic]
    python -m uav_tl.cities build [york munich ...] [--samples 1e7] [--ship]

``build --ship`` writes the package's own shipped files (``uav_tl/data``): the measured city
files of Sionna's scenes and the ray-traced gain maps, each with its provenance.
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np

from uav_tl.cities import City, CityError
from uav_tl.cities.catalog import SIONNA_CITIES, CityConfig, build_city, builtin_names, data_path, shipped_city_path
from uav_tl.radio import RadioConfig, RadioMapError, city_radio_map, gain_map_for
from uav_tl.radio.builder import RAYTRACE_MODEL, map_key

COLUMNS = [("city", 18), ("source", 11), ("area_m2", 10), ("coverage", 10), ("mean_height", 13),
           ("max_height", 12), ("n_stations", 12), ("uav_altitude", 14), ("shipped_map", 13)]


def _city(name: str) -> City:
    return build_city(CityConfig(name=name, source="builtin"))


def _shipped(city: City, radio: RadioConfig):
    """The shipped ray-traced gain map of ``city`` at these settings, or None."""
    from uav_tl.radio.builder import shipped_gain_map

    return shipped_gain_map(city, map_key(city, RAYTRACE_MODEL, radio, with_versions=False))


def cmd_list(args) -> None:
    radio = RadioConfig()
    rows = []
    for name in builtin_names():
        city = _city(name)
        rows.append({"city": name, "source": city.source, **city.features().as_dict(),
                     "shipped_map": _shipped(city, radio) is not None})
    if args.json:
        print(json.dumps(rows, indent=2))
        return
    print("".join(f"{c:>{w}}" if i else f"{c:<{w}}" for i, (c, w) in enumerate(COLUMNS)))
    for r in rows:
        cells = []
        for i, (c, w) in enumerate(COLUMNS):
            v = r[c]
            text = (f"{v:.0f}" if c == "area_m2" else f"{v:.3f}" if c == "coverage" else
                    f"{v:.2f}" if isinstance(v, float) else ("yes" if v is True else "no" if v is False else str(v)))
            cells.append(f"{text:>{w}}" if i else f"{text:<{w}}")
        print("".join(cells))
    print("twins (birmingham ... ottawa, synthetic_average) are statistical twins of the paper's feature "
          "table, not the real geometry")


def cmd_maps(args) -> None:
    """The shipped radio maps: how they were traced and what they hold."""
    from uav_tl.radio.builder import radio_map_from_gain

    radio = RadioConfig()
    rows = []
    for name in builtin_names():
        city = _city(name)
        gm = _shipped(city, radio)
        if gm is None:
            rows.append({"city": name, "shipped": False})
            continue
        rm = radio_map_from_gain(gm, city, radio)
        settings = gm.info.get("settings", {})
        rows.append({"city": name, "shipped": True, "stations": len(city.stations),
                     "rays_per_station": settings.get("samples_shot_per_tx", gm.samples_per_tx),
                     "no_ray_fraction": round(gm.no_ray_fraction, 4), "trace_s": round(gm.info.get("seconds", 0.0), 1),
                     "outage_cells": round(float(rm.outage().mean()), 3), "mean_psi": round(float(rm.psi.mean()), 3),
                     "median_sinr_db": round(float(np.median(rm.sinr_db)), 1),
                     "sionna_rt": gm.info.get("versions", {}).get("sionna-rt")})
    if args.json:
        print(json.dumps(rows, indent=2))
        return
    cols = ["city", "stations", "rays_per_station", "no_ray_fraction", "trace_s", "outage_cells", "mean_psi",
            "median_sinr_db"]
    print("".join(f"{c:>17}" if i else f"{c:<18}" for i, c in enumerate(cols)))
    for r in rows:
        if not r["shipped"]:
            print(f"{r['city']:<18}{'(no shipped map at the default settings)':>40}")
            continue
        print("".join(f"{r[c]:>17.2e}" if c == "rays_per_station" else f"{r[c]:>17}" if i else f"{r[c]:<18}"
                      for i, c in enumerate(cols)))


def cmd_render(args) -> None:
    from uav_tl.figures import render_city

    city = _city(args.name)
    radio = RadioConfig(channel=args.channel)
    rm = city_radio_map(city, radio)
    for p in render_city(city, rm, city.launch_area, city.target_area, args.out, args.name):
        print(p)


def cmd_build(args) -> None:
    names = args.names or builtin_names()
    radio = RadioConfig(channel="raytrace", samples_per_tx=int(args.samples))
    data = data_path()
    for i, name in enumerate(names, 1):
        start = time.perf_counter()
        if args.ship and name in SIONNA_CITIES and (args.remeasure or not shipped_city_path(name).is_file()):
            from uav_tl.cities.sionna_scenes import sionna_city

            sionna_city(name).save(data / "cities" / f"{name}.npz")
        city = _city(name)
        gm = gain_map_for(city, radio)
        if args.ship:
            gm.info["spec_key"] = map_key(city, RAYTRACE_MODEL, radio, with_versions=False)
            gm.info["command"] = "python -m uav_tl.cities build --ship " + name
            gm.save(data / "gain_maps" / f"{name}.npz")
        print(f"[{i}/{len(names)}] {name}: {len(city.stations)} stations, no-ray fraction "
              f"{gm.no_ray_fraction:.4f}, {time.perf_counter() - start:.1f} s", flush=True)


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(prog="python -m uav_tl.cities", description=__doc__.split("\n\n")[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    p = sub.add_parser("list", help="the built-in cities and their measured features")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_list)
    p = sub.add_parser("maps", help="the shipped ray-traced maps: rays, no-ray fraction, outage")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_maps)
    p = sub.add_parser("render", help="PNG figures of a city's heights, SINR and outage maps")
    p.add_argument("name")
    p.add_argument("--out", default="figures")
    p.add_argument("--channel", default="auto", choices=("auto", "raytrace", "analytic"))
    p.set_defaults(func=cmd_render)
    p = sub.add_parser("build", help="ray-trace the built-in cities' gain maps into the cache (or the package)")
    p.add_argument("names", nargs="*")
    p.add_argument("--samples", type=float, default=1e7)
    p.add_argument("--ship", action="store_true", help="write into the package's shipped data (maintainers)")
    p.add_argument("--remeasure", action="store_true", help="re-measure Sionna scenes' height maps")
    p.set_defaults(func=cmd_build)
    args = ap.parse_args(argv)
    try:
        args.func(args)
    except (CityError, RadioMapError, ValueError, RuntimeError) as err:
        sys.exit(f"error: {err}")


if __name__ == "__main__":
    main()
