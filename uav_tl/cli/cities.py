"""``python -m uav_tl.cities``: list the built-in cities with their features, show what a city
(or your own OpenStreetMap file) holds, render its maps, and (re)build its radio maps.

    python -m uav_tl.cities list [--json]
    python -m uav_tl.cities maps [--json]
    python -m uav_tl.cities show district.osm [--json]       # or a built-in name, or a city YAML
    python -m uav_tl.cities render york [--out figures/] [--channel analytic]
    python -m uav_tl.cities build [york district.osm ...] [--samples 1e7] [--ship]

A city argument is a built-in name (``york``), an OpenStreetMap file (``.osm``/``.osm.bz2``:
named after the file, its altitude and stations derived from the map unless ``--altitude`` /
``--stations`` are given), or a city config (``.yaml``, the fields of ``conf/city/*.yaml``).

``build --ship`` writes the package's own shipped files (``uav_tl/data``): the measured city
files of Sionna's scenes and the ray-traced gain maps, each with its provenance.
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
import time

import numpy as np

from uav_tl.cities import City, CityError
from uav_tl.cities.catalog import (
    SIONNA_CITIES,
    CityConfig,
    build_city,
    builtin_names,
    city_arg_config,
    data_path,
    shipped_city_path,
)
from uav_tl.cities.osm import import_warnings
from uav_tl.cli.config_errors import load_plugins_or_exit
from uav_tl.cli.version import version_line
from uav_tl.radio import RadioConfig, RadioMapError, city_radio_map, gain_map_for
from uav_tl.radio.builder import RAYTRACE_MODEL, map_key

COLUMNS = [
    ("city", 18),
    ("source", 11),
    ("area_m2", 10),
    ("coverage", 10),
    ("mean_height", 13),
    ("max_height", 12),
    ("n_stations", 12),
    ("uav_altitude", 14),
    ("shipped_map", 13),
]
TASK_COLUMNS = [
    ("outage_share", 14),
    ("map_gap", 9),
    ("best_blind_policy", 18),
    ("best_blind_G", 14),
    ("blind_passing", 15),
    ("optimum_passes", 16),
]
PRIOR_COLUMNS = [  # the twin task's: the prior the policy is shown (--prior), and planning on it
    ("corr_prior", 12),
    ("outage_prior", 14),
    ("prior_gap", 11),
    ("best_prior_planner_G", 22),
    ("prior_passing", 15),
    # "always the same model": the prior corrected by one model fitted on every task city's whole map
    ("same_model_G", 14),
    ("same_model_passing", 20),
]


def _city(name: str) -> City:
    return build_city(CityConfig(name=name, source="builtin"))


def city_of(arg: str, args=None) -> City:
    return build_city(city_arg_config(arg, getattr(args, "altitude", None), getattr(args, "stations", None)))


def import_summary(city: City) -> dict:
    """What a city holds and, for an imported one, what the import did (from ``city.meta``)."""
    w = city.window
    meta = dict(city.meta)
    out = {
        "city": city.name,
        "source": city.source,
        "map_m": [w.width, w.height],
        "cells": list(w.shape[::-1]),
        "cell_size_m": w.cell_size,
        "features": city.features().as_dict(),
        "uav_altitude_m": city.altitude,
        "stations": city.stations[:, :2].round(1).tolist(),
        "launch_area": vars(city.launch_area),
        "target_area": vars(city.target_area),
        "meta": meta,
        "warnings": import_warnings(meta) if city.source == "osm" else [],
    }
    return out


def format_summary(s: dict) -> list[str]:
    f, meta = s["features"], s["meta"]
    derived = set(meta.get("derived", []))
    tag = lambda key: " (derived from the map)" if key in derived else ""  # noqa: E731
    lines = [
        f"{s['city']} ({s['source']}{', ' + meta['file'] if 'file' in meta else ''})",
        f"  map: {s['map_m'][0]:g} m x {s['map_m'][1]:g} m ({s['cells'][0]} x {s['cells'][1]} cells of "
        f"{s['cell_size_m']:g} m)",
    ]
    if s["source"] == "osm":
        lat, lon = meta["origin_latlon"]
        skipped = meta.get("skipped", {})
        why = ", ".join(f"{n} {reason}" for reason, n in sorted(skipped.items()))
        lines += [
            f"  centred on {lat:.5f}, {lon:.5f} (bounds from the file's {meta['bounds_from']})",
            f"  buildings: {meta['n_buildings']} used, {sum(skipped.values())} skipped" + (f" ({why})" if why else ""),
            f"  heights: {meta['n_from_height_tag']} from height, {meta['n_from_levels']} from building:levels, "
            f"{meta['n_default_height']} default ({meta['default_height_m']:g} m)"
            + (f"; {meta['n_bad_height_tag']} unreadable height tags" if meta.get("n_bad_height_tag") else "")
            + (f"; {meta['n_bad_levels_tag']} unreadable building:levels tags" if meta.get("n_bad_levels_tag") else ""),
            f"  footprints: {meta['footprint_area_m2']:,.0f} m2, {meta['clipped_share']:.0%} cut off at the bounds "
            f"({meta['n_cut_at_bounds']} buildings cut, {meta['n_outside_bounds']} wholly outside)",
        ]
    la, ta = s["launch_area"], s["target_area"]
    lines += [
        f"  features: area {f['area_m2']:,.0f} m2, coverage {f['coverage']:.3f}, mean height {f['mean_height']:.1f} m, "
        f"max height {f['max_height']:.1f} m",
        f"  UAV altitude {s['uav_altitude_m']:g} m{tag('altitude')}; {len(s['stations'])} stations{tag('n_stations')}",
        f"  launch area centre ({la['cx']:.0f}, {la['cy']:.0f}) m, {la['width']:.0f} m x {la['height']:.0f} m; "
        f"target area centre ({ta['cx']:.0f}, {ta['cy']:.0f}) m, {ta['width']:.0f} m x {ta['height']:.0f} m",
    ]
    lines += [f"warning: {w}" for w in s["warnings"]]
    return lines


def cmd_show(args) -> None:
    city = city_of(args.city, args)
    summary = import_summary(city)
    if args.task:  # the radio map, and whether the map decides the path here
        radio = RadioConfig(channel=args.channel)
        same = None
        if args.prior != "truth" and not args.no_same_model:  # fitted on every task city's whole true map
            same, _ = _same_model(RadioConfig(), args.prior)
        shipped = _shipped(city, radio) if args.channel != "analytic" else None
        task = _task_columns(city, radio, shipped, args.prior, same_weight=same)
        summary["task"] = {k: v for k, v in task.items() if k not in ("task", "twin", "same_model")}
    if args.json:
        print(json.dumps(summary, indent=2))
        return
    lines = format_summary(summary)
    if args.task:
        t = summary["task"]
        lines.append(
            f"  task: outage share {t['outage_share']:.2f}, map gap {t['map_gap']:.3f}, best map-blind policy "
            f"{t['best_blind_policy']} (G {t['best_blind_G']:+.2f}), {t['blind_passing']} of 4 map-blind policies meet "
            f"the convergence criterion, the optimum {'meets' if t['optimum_passes'] else 'does NOT meet'} it"
        )
        if t["blind_passing"]:
            lines.append(
                "warning: a map-blind policy meets the criterion here, so a run's T_adapt does not show that "
                "the radio map was learned (docs/task.md)"
            )
        if "prior" in t:
            lines.append(
                f"  twin task (prior {t['prior']}): corr(prior, truth) {t['corr_prior']:+.2f}, outage share of the "
                f"prior {t['outage_prior']:.2f}, prior/truth gap {t['prior_gap']:.3f}, best planner on the prior "
                f"{t['best_prior_planner']} (G {t['best_prior_planner_G']:+.2f}), {t['prior_passing']} planners "
                "on the prior meet the criterion"
            )
            if "same_model_G" in t:
                lines.append(
                    f"  always the same model (one correction fitted on every task city's whole map): best planner "
                    f"G {t['same_model_G']:+.2f}, {t['same_model_passing']} of its planners meet the criterion"
                )
            if t["prior_passing"] or t.get("same_model_passing") or t["prior_gap"] < 1.05:
                lines.append(
                    "warning: planning on the prior, with no learning, meets the criterion here (or leaves under "
                    "5 % of the cost to win back): learning is not what a run's T_adapt measures (docs/task.md)"
                )
    print("\n".join(lines))


def _shipped(city: City, radio: RadioConfig):
    """The shipped ray-traced gain map of ``city`` at these settings, or None."""
    from uav_tl.radio.builder import shipped_gain_map

    return shipped_gain_map(city, map_key(city, RAYTRACE_MODEL, radio, with_versions=False))


def _task_maps(city: City, radio: RadioConfig, shipped, prior: str):
    """The city's true map (its shipped gain map when there is one, else made as a run makes it)
    and its prior ``prior`` (None for ``truth``)."""
    from uav_tl.radio.builder import prior_map, radio_map_from_gain

    rm = radio_map_from_gain(shipped, city, radio) if shipped is not None else city_radio_map(city, radio)
    return rm, None if prior == "truth" else prior_map(prior, CityConfig(name=city.name), city, rm, radio)


def _same_model(radio: RadioConfig, prior: str) -> tuple:
    """The "always the same model" correction, fitted on every task city's whole map, and those
    maps (name -> (truth, prior)), which the cities' rows then reuse."""
    from uav_tl.agent.config import AgentConfig
    from uav_tl.agent.correction import fit_on_maps
    from uav_tl.cities.catalog import task_city_names

    maps, fit = {}, []
    for name in task_city_names():
        city = _city(name)
        rm, pm = maps[name] = _task_maps(city, radio, _shipped(city, radio), prior)
        fit.append((pm, city.heights, rm))
    return fit_on_maps(fit, AgentConfig().map_ridge), maps


def _task_columns(city: City, radio: RadioConfig, shipped, prior: str = "truth", same_weight=None, maps=None) -> dict:
    """How much the map matters in this city's task (uav_tl.training.evaluation.task_report), on its
    shipped gain map when there is one (else the map is made as a run would make it); with ``prior``
    (an ``env.prior`` other than ``truth``) also how far that prior is from the map and whether
    planning on it, with no learning, meets the criterion (``prior_planner_report``), and, given
    ``same_weight``, planning on it corrected by "always the same model" (``same_model_report``).
    ``maps``: the city's (truth, prior) if already made (:func:`_task_maps`)."""
    from uav_tl.env import WorldConfig
    from uav_tl.training.evaluation import EvalConfig, prior_planner_report, same_model_report, task_report

    rm, pm = maps or _task_maps(city, radio, shipped, prior)
    rep = task_report(rm, WorldConfig(), city.launch_area, city.target_area, EvalConfig())
    blind = {k: v for k, v in rep["policies"].items() if k != "optimum"}
    best = max(blind, key=lambda k: blind[k]["gain_share"])
    out = {
        "outage_share": rep["outage_share"],
        "map_gap": rep["map_gap"],
        "best_blind_policy": best,
        "best_blind_G": blind[best]["gain_share"],
        "blind_passing": rep["blind_policies_passing"],
        "optimum_passes": rep["policies"]["optimum"]["passes"],
        "task": rep,
    }
    if prior == "truth":
        return out
    twin = prior_planner_report(rm, pm, WorldConfig(), city.launch_area, city.target_area, EvalConfig())
    if same_weight is not None:
        same = same_model_report(
            rm, pm, city.heights, same_weight, WorldConfig(), city.launch_area, city.target_area, EvalConfig()
        )
        out.update(
            same_model_G=same["best_same_model_planner_gain_share"],
            same_model_passing=same["same_model_passing"],
            same_model=same,
        )
    return {
        **out,
        "prior": prior,
        "corr_prior": twin["corr_prior_truth"],
        "outage_prior": twin["outage_share_prior"],
        "prior_gap": twin["prior_truth_gap"],
        "best_prior_planner": twin["best_prior_planner"],
        "best_prior_planner_G": twin["best_prior_planner_gain_share"],
        "prior_passing": twin["prior_planners_passing"],
        "twin": twin,
    }


def cmd_list(args) -> None:
    from uav_tl.cities.catalog import NOT_TASK_CITIES

    radio = RadioConfig()
    rows = []
    same, maps = None, {}
    if not args.features_only and args.prior != "truth":
        same, maps = _same_model(radio, args.prior)
        print("[uav-tl] the same-model correction fitted on every task city's map", file=sys.stderr, flush=True)
    for name in builtin_names():
        city = _city(name)
        shipped = _shipped(city, radio)
        row = {"city": name, "source": city.source, **city.features().as_dict(), "shipped_map": shipped is not None}
        if not args.features_only:
            if name in NOT_TASK_CITIES:
                row["not_a_task_city"] = NOT_TASK_CITIES[name]
            else:
                row.update(_task_columns(city, radio, shipped, args.prior, same, maps.get(name)))
                print(f"[uav-tl] {name}: task columns done", file=sys.stderr, flush=True)
        rows.append(row)
    if args.json:
        print(json.dumps(rows, indent=2))
        return
    twin = not args.features_only and args.prior != "truth"
    cols = COLUMNS if args.features_only else COLUMNS + TASK_COLUMNS + (PRIOR_COLUMNS if twin else [])
    print("".join(f"{c:>{w}}" if i else f"{c:<{w}}" for i, (c, w) in enumerate(cols)))
    for r in rows:
        cells = []
        for i, (c, w) in enumerate(cols):
            v = r.get(c, "-")
            text = (
                "-"
                if isinstance(v, str) and c not in ("city", "source", "best_blind_policy")
                else f"{v:.0f}"
                if c == "area_m2"
                else f"{v:.3f}"
                if c in ("coverage", "map_gap", "prior_gap")
                else f"{v:+.2f}"
                if c in ("best_blind_G", "best_prior_planner_G", "corr_prior", "same_model_G")
                else f"{v:.2f}"
                if isinstance(v, float)
                else ("yes" if v is True else "no" if v is False else str(v))
            )
            cells.append(f"{text:>{w}}" if i else f"{text:<{w}}")
        print("".join(cells))
    print(
        "twins (birmingham ... ottawa, synthetic_average) are statistical twins of the paper's feature "
        "table, not the real geometry"
    )
    if not args.features_only:
        print(
            "task: outage_share = cells with psi > 0.5; map_gap = mean map-blind / optimal cost over the 256 "
            "evaluation pairs; best_blind_G = the best G of the four map-blind policies (axis-greedy, x-then-y, "
            "y-then-x, random staircase); blind_passing = how many of them meet the convergence criterion "
            "(must be 0); optimum_passes must be yes"
        )
    if twin:
        print(
            f"twin task (prior {args.prior}): corr_prior = corr(psi prior, psi truth); outage_prior = the prior's "
            "outage share; prior_gap = mean truth cost of Dijkstra's route on the prior / the optimum (>= 1.05: "
            "learning has that much to win back); best_prior_planner_G = the best G of the planners over the "
            "prior (Dijkstra, 1..6-step lookahead, the crop planner, replanning with the measurements); "
            "prior_passing = how many of them meet the criterion (must be 0); same_model_G, same_model_passing: "
            "the same for Dijkstra, the crop planner and replanning on the prior corrected by one model of where "
            "it errs fitted on every task city's whole map (always the same model; must be 0)"
        )
        for name, why in NOT_TASK_CITIES.items():
            print(f"{name} is not a task city: {why}")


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
        rows.append(
            {
                "city": name,
                "shipped": True,
                "stations": len(city.stations),
                "rays_per_station": settings.get("samples_shot_per_tx", gm.samples_per_tx),
                "no_ray_fraction": round(gm.no_ray_fraction, 4),
                "trace_s": round(gm.info.get("seconds", 0.0), 1),
                "outage_cells": round(float(rm.outage().mean()), 3),
                "mean_psi": round(float(rm.psi.mean()), 3),
                "median_sinr_db": round(float(np.median(rm.sinr_db)), 1),
                "sionna_rt": gm.info.get("versions", {}).get("sionna-rt"),
            }
        )
    if args.json:
        print(json.dumps(rows, indent=2))
        return
    cols = [
        "city",
        "stations",
        "rays_per_station",
        "no_ray_fraction",
        "trace_s",
        "outage_cells",
        "mean_psi",
        "median_sinr_db",
    ]
    print("".join(f"{c:>17}" if i else f"{c:<18}" for i, c in enumerate(cols)))
    for r in rows:
        if not r["shipped"]:
            print(f"{r['city']:<18}{'(no shipped map at the default settings)':>40}")
            continue
        print(
            "".join(
                f"{r[c]:>17.2e}" if c == "rays_per_station" else f"{r[c]:>17}" if i else f"{r[c]:<18}"
                for i, c in enumerate(cols)
            )
        )


def cmd_render(args) -> None:
    from uav_tl.figures import render_city

    city = city_of(args.name, args)
    radio = RadioConfig(channel=args.channel)
    rm = city_radio_map(city, radio)
    for p in render_city(city, rm, city.launch_area, city.target_area, args.out, city.name):
        print(p)


def cmd_build(args) -> None:
    names = args.names or builtin_names()
    radio = RadioConfig(channel="raytrace", samples_per_tx=int(args.samples))
    data = data_path()
    if args.ship and (files := [n for n in names if n not in builtin_names()]):
        raise CityError(f"--ship writes the package's built-in cities only, not {', '.join(files)}")
    for i, name in enumerate(names, 1):
        start = time.perf_counter()
        if args.ship and name in SIONNA_CITIES and (args.remeasure or not shipped_city_path(name).is_file()):
            from uav_tl.cities.sionna_scenes import sionna_city

            sionna_city(name).save(data / "cities" / f"{name}.npz")
        city = city_of(name, args)
        gm = gain_map_for(city, radio)
        if args.ship:
            gm.info["spec_key"] = map_key(city, RAYTRACE_MODEL, radio, with_versions=False)
            gm.info["command"] = "python -m uav_tl.cities build --ship " + name
            gm.save(data / "gain_maps" / f"{name}.npz")
        print(
            f"[{i}/{len(names)}] {city.name}: {len(city.stations)} stations, no-ray fraction "
            f"{gm.no_ray_fraction:.4f}, {time.perf_counter() - start:.1f} s",
            flush=True,
        )


def main(argv=None) -> None:
    load_plugins_or_exit()
    ap = argparse.ArgumentParser(prog="python -m uav_tl.cities", description=__doc__.split("\n\n")[0])
    ap.add_argument("--version", action="version", version=version_line())
    sub = ap.add_subparsers(dest="cmd", required=True)
    p = sub.add_parser("list", help="the built-in cities, their measured features and how much the map matters")
    p.add_argument("--json", action="store_true")
    p.add_argument("--features-only", action="store_true", help="skip the task columns (no radio maps needed)")
    p.add_argument("--prior", default="analytic", help="the twin task's prior (env.prior; truth: no twin columns)")
    p.set_defaults(func=cmd_list)
    p = sub.add_parser("maps", help="the shipped ray-traced maps: rays, no-ray fraction, outage")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_maps)
    city_help = "a built-in city, an OpenStreetMap file (.osm, .osm.bz2) or a city YAML"

    def own_settings(p) -> None:
        p.add_argument("--altitude", type=float, default=None, help="UAV altitude, m (default: the city's own)")
        p.add_argument("--stations", type=int, default=None, help="number of stations (default: the city's own)")

    p = sub.add_parser("show", help="what a city holds; for an OSM file, what the import used, skipped and cut")
    p.add_argument("city", help=city_help)
    p.add_argument("--json", action="store_true")
    p.add_argument("--task", action="store_true", help="also make its radio map and check how much the map matters")
    p.add_argument("--channel", default="auto", choices=("auto", "raytrace", "analytic"))
    p.add_argument("--prior", default="analytic", help="with --task: the twin task's prior (env.prior; truth: none)")
    p.add_argument(
        "--no-same-model",
        action="store_true",
        help='with --task: leave out "always the same model" (it makes every task city\'s maps to fit it)',
    )
    own_settings(p)
    p.set_defaults(func=cmd_show)
    p = sub.add_parser("render", help="PNG figures of a city's heights, SINR and outage maps")
    p.add_argument("name", help=city_help)
    p.add_argument("--out", default="figures")
    p.add_argument("--channel", default="auto", choices=("auto", "raytrace", "analytic"))
    own_settings(p)
    p.set_defaults(func=cmd_render)
    p = sub.add_parser("build", help="ray-trace cities' gain maps into the cache (or, --ship, the package's)")
    p.add_argument("names", nargs="*", help=city_help + " (default: every built-in city)")
    own_settings(p)
    p.add_argument("--samples", type=float, default=1e7)
    p.add_argument("--ship", action="store_true", help="write into the package's shipped data (maintainers)")
    p.add_argument("--remeasure", action="store_true", help="re-measure Sionna scenes' height maps")
    p.set_defaults(func=cmd_build)
    args = ap.parse_args(argv)
    if args.cmd in ("render", "build"):  # ray tracing reports its progress through logging
        logging.basicConfig(level=logging.WARNING, format="[%(name)s] %(message)s")
        logging.getLogger("uav_tl").setLevel(logging.INFO)
    try:
        args.func(args)
    except (CityError, RadioMapError, ValueError, RuntimeError) as err:
        sys.exit(f"error: {err}")


if __name__ == "__main__":
    main()
