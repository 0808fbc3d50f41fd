"""The operator's prior of a city's radio map: what a UAV is given to plan on, beside the true map
it flies through and measures.

In a deployed network nobody knows the true outage map. The operator has a prediction of it (a
planning tool, a digital twin of the city), which is wrong in places; the UAV measures its own
link as it flies. ``env.prior`` names the map a policy observes (:data:`~uav_tl.radio.config.PRIORS`):

* ``truth``: the true map itself, an oracle (the task before the twin; ``env=oracle``);
* ``analytic``: the operator's planning model, the 3GPP TR 36.777 air-to-ground channel with line
  of sight from the building map (:mod:`uav_tl.radio.analytic`) on the same grid, stations and
  fading as the truth, with the antennas as the operator's site database lists them
  (``radio.prior_errors``, :class:`~uav_tl.radio.config.PriorErrors`): each site's sectors turned
  by up to +/- 5 degrees, and the panels' down-tilt 2 degrees short of what the network runs at
  every site (8 instead of 10: a re-tilt the database has not caught up with). Where the truth is
  ray traced (every built-in city), the prior also misses what only the rays know: reflections,
  diffraction round the roofs, the side lobes seen through the scattering. On a map without
  geometry (``city.source=shadowing``) the truth is log-distance loss with correlated shadowing
  and the prior the same loss without the shadowing (what a planner knows of such a map: the
  stations and the distance law);
* ``raytraced``: the operator's digital twin, ray traced with Sionna RT as the truth is (the same
  solver, reflections and diffraction, grid, stations and fading), in the city as the operator's
  data has it (``radio.twin_errors``, :class:`~uav_tl.radio.config.TwinErrors`; docs/twin-raytraced.md):
  the buildings under 50 m2 of plan area missing, half the buildings (drawn per building) at the
  9 m an OpenStreetMap importer gives a building without a height, the rest rounded to whole storeys
  of 3 m, one concrete for every surface, the ground included, and the site database's antennas
  (``radio.prior_errors``, as the analytic prior), traced with fewer rays than the truth
  (:func:`raytraced_prior`).

Every prior lies on the truth's grid, so one cell index reads both
(:func:`uav_tl.radio.builder.prior_map` checks it). :func:`twin_report` says how far a prior is
from its truth.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import logging
import time
import zlib
from typing import Optional

import numpy as np
from shapely.geometry import Polygon

from uav_tl.cities.city import City
from uav_tl.cities.geometry import Building, rasterise
from uav_tl.cities.sionna_scenes import scene_buildings
from uav_tl.radio.analytic import CHANNEL_MODEL
from uav_tl.radio.antenna import AntennaPlan
from uav_tl.radio.builder import (
    RAYTRACE_MODEL,
    GainMapCache,
    analytic_gain_map,
    map_key,
    path_gain_db,
    radio_map_from_gain,
    shadowing_map,
)
from uav_tl.radio.config import PriorErrors, RadioConfig, TwinErrors
from uav_tl.radio.gain_map import GainMap
from uav_tl.radio.radio_map import RadioMap
from uav_tl.radio.raytrace import CONCRETE, SceneEdits, trace_path_gain
from uav_tl.sionna_runtime import RayTracerUnavailable, raytracer_available

log = logging.getLogger(__name__)
RAYTRACED_PRIOR_VERSION = 1  # bump when the way the twin is made changes (part of its cache key)


def truth_prior(city_cfg, city, truth: RadioMap, radio: RadioConfig) -> RadioMap:
    """``env.prior=truth``: the policy observes the true map (an oracle)."""
    return truth


def site_errors(city_name: str, n_sites: int, errors: PriorErrors) -> tuple[np.ndarray, np.ndarray]:
    """Per-site (azimuth, down-tilt) errors in degrees of the operator's site database in a city:
    uniform within +/- ``azimuth_deg``, and ``tilt_bias_deg`` plus uniform within +/- ``tilt_deg``,
    drawn from ``errors.seed`` and the city's name (the same in every run)."""
    rng = np.random.default_rng([int(errors.seed), zlib.crc32(city_name.encode())])
    azimuth = rng.uniform(-errors.azimuth_deg, errors.azimuth_deg, n_sites)
    tilt = errors.tilt_bias_deg + rng.uniform(-errors.tilt_deg, errors.tilt_deg, n_sites)
    return azimuth, tilt


def site_database(city, radio: RadioConfig) -> tuple[np.ndarray, np.ndarray, dict]:
    """The sites' (azimuth, down-tilt) errors in ``city`` (:func:`site_errors`) and their record, which
    every prior planned with the site database keeps in its map's info and its cache key."""
    azimuth, tilt = site_errors(city.name, len(city.stations), radio.prior_errors)
    record = {
        "prior_errors": dataclasses.asdict(radio.prior_errors),
        "azimuth_deg": azimuth.tolist(),
        "tilt_deg": tilt.tolist(),
    }
    return azimuth, tilt, record


def prior_key(city, channel_model: str, radio: RadioConfig, record: dict) -> str:
    """The cache key of a prior: the map's own key (:func:`~uav_tl.radio.builder.map_key`) and the
    record of what the prior gets wrong."""
    return hashlib.sha256(
        (map_key(city, channel_model, radio) + json.dumps(record, sort_keys=True)).encode()
    ).hexdigest()


def analytic_prior(city_cfg, city, truth: RadioMap, radio: RadioConfig) -> RadioMap:
    """``env.prior=analytic``: the analytic channel on the truth's grid, planned with the operator's
    site database (``radio.prior_errors``; see the module's docstring)."""
    if city is not None:
        return _analytic_with_site_errors(city, radio)
    if city_cfg.source == "shadowing":
        return shadowing_map(city_cfg, radio, shadowing_db=0.0)
    raise ValueError(
        f"city {city_cfg.name!r} (source {city_cfg.source!r}) has no geometry to predict its map from: "
        "fly it with env.prior=truth (env=oracle)"
    )


def _analytic_with_site_errors(city, radio: RadioConfig) -> RadioMap:
    """The analytic channel's radio map of ``city`` with the sites' antennas as the operator's database
    lists them (:func:`site_errors`), cached beside the other maps under a key of its own."""
    radio = dataclasses.replace(radio, channel="analytic")
    azimuth, tilt, errors = site_database(city, radio)
    key = prior_key(city, CHANNEL_MODEL, radio, errors)
    cache = GainMapCache(radio.cache_dir)
    gm = cache.get(city, key)
    if gm is None:
        gm = analytic_gain_map(city, radio, plan=AntennaPlan(radio.antenna, city.stations, azimuth, tilt))
        gm.info["site_errors"] = errors
        cache.put(city, key, gm)
        gm.info["origin"] = "computed now"
    return radio_map_from_gain(gm, city, radio)


def raytraced_prior(city_cfg, city, truth: RadioMap, radio: RadioConfig) -> RadioMap:
    """``env.prior=raytraced``: the operator's digital twin of the city, ray traced with Sionna RT on
    the truth's grid, with its stations, solver settings (reflections, diffraction, frequency) and
    fading, from what the operator knows (``radio.twin_errors``, ``radio.prior_errors``):

    * a city of footprints (the statistical twins, the averages, OpenStreetMap imports): the
      footprints under ``min_footprint_m2`` left out; the others extruded to the twin's heights
      (``default_height_m`` for the untagged share, whole storeys for the rest: :func:`twin_heights`);
    * a built-in mesh scene (munich, etoile, florence, san_francisco, which have no footprints): its
      buildings are the meshes named alike (:func:`~uav_tl.cities.sionna_scenes.scene_buildings`);
      one whose plan area (the convex hull of its vertices, which overstates an L- or U-shaped
      building's) is under ``min_footprint_m2`` is left out, and each other one is stretched
      vertically about its lowest vertex to the twin's height (roofs stretched with the walls);
    * everywhere: one ITU concrete for every surface, the ground included (``generic_material``),
      the site database's antennas (:func:`site_errors`), and ``samples_per_tx`` rays per
      transmitter with no top-up (the cells no ray reached are filled with their neighbours' median,
      as for the truth; the map's ``no_ray_fraction`` says how many; a cell whose estimate exceeds
      0 dB of path gain, which no passive channel has, counts as one no ray reached).

    Cached beside the other maps under a key that includes every error. A map without geometry
    (``city.source=shadowing`` or ``file``) has nothing to trace and is refused, as is a city where
    the ray tracer cannot run (:class:`~uav_tl.sionna_runtime.RayTracerUnavailable`, naming what
    is missing; no fallback)."""
    if city is None:
        raise ValueError(
            f"city {city_cfg.name!r} (source {city_cfg.source!r}) has no geometry to ray-trace a twin of: "
            "fly it with env.prior=analytic or env.prior=truth"
        )
    return radio_map_from_gain(raytraced_twin_gain_map(city, radio), city, radio)


def building_draws(city_name: str, n_buildings: int, errors: TwinErrors) -> np.ndarray:
    """One uniform draw in [0, 1) per building of a city (below ``untagged_share``: no height in the
    twin's data), from ``errors.seed`` and the city's name (the same in every run)."""
    return np.random.default_rng([int(errors.seed), zlib.crc32(city_name.encode()), 1]).uniform(size=n_buildings)


def twin_heights(heights: np.ndarray, draws: np.ndarray, errors: TwinErrors) -> np.ndarray:
    """The buildings' heights as the twin has them: ``default_height_m`` where the building's draw is
    below ``untagged_share`` (no height in the data), else the true height in whole storeys of
    ``level_height_m`` (at least one)."""
    storeys = np.maximum(1.0, np.round(np.asarray(heights, dtype=np.float64) / errors.level_height_m))
    return np.where(np.asarray(draws) < errors.untagged_share, errors.default_height_m, storeys * errors.level_height_m)


def twin_city(city: City, errors: TwinErrors) -> tuple[City, Optional[SceneEdits], dict]:
    """The city as the operator's digital twin holds it (:func:`raytraced_prior`): the city with the
    twin's footprints (or the city itself and the edits of its built-in scene), and what changed."""
    if city.scene:
        found = scene_buildings(city.scene)
        draws = building_draws(city.name, len(found), errors)
        heights = twin_heights([b.height_m for b in found], draws, errors)
        dropped, stretched = set(), {}
        for b, h in zip(found, heights):
            if b.plan_area_m2 < errors.min_footprint_m2:
                dropped.update(b.shape_ids)
            elif b.height_m > 0.0:
                stretched.update({sid: (b.base_m, float(h / b.height_m)) for sid in b.shape_ids})
        areas = np.array([b.plan_area_m2 for b in found])
        true_h = np.array([b.height_m for b in found])
        edits = SceneEdits(frozenset(dropped), stretched)
        twin = city
    elif city.buildings:
        areas = np.array([abs(Polygon(b.footprint).area) for b in city.buildings])
        true_h = np.array([b.height for b in city.buildings])
        draws = building_draws(city.name, len(city.buildings), errors)
        heights = twin_heights(true_h, draws, errors)
        kept = [
            Building(b.footprint, float(h), b.base)
            for b, h, a in zip(city.buildings, heights, areas)
            if a >= errors.min_footprint_m2
        ]
        if not kept:
            raise ValueError(
                f"city {city.name!r}: every building is under radio.twin_errors.min_footprint_m2="
                f"{errors.min_footprint_m2:g} m2, so its twin is empty"
            )
        raster, _ = rasterise(kept, city.window)
        twin, edits = dataclasses.replace(city, buildings=kept, heights=raster), None
    else:
        raise ValueError(f"city {city.name!r} has neither footprints nor a mesh scene to ray-trace a twin of")
    small = areas < errors.min_footprint_m2
    untagged = (draws < errors.untagged_share) & ~small
    summary = {
        "buildings": int(len(areas)),
        "dropped_small": int(small.sum()),
        "dropped_plan_area_share": float(areas[small].sum() / max(areas.sum(), 1e-9)),
        "default_height": int(untagged.sum()),
        "whole_storeys": int((~untagged & ~small).sum()),
        "mean_height_true_m": float(true_h[~small].mean()) if (~small).any() else 0.0,
        "mean_height_twin_m": float(heights[~small].mean()) if (~small).any() else 0.0,
        "geometry": "built-in scene's meshes, edited" if city.scene else "footprints, re-extruded",
    }
    return twin, edits, summary


def _twin_record(city: City, radio: RadioConfig) -> tuple[dict, str]:
    """What the ray-traced twin of ``city`` is made from (its errors, the sites' drawn errors) and its
    cache key: the true city's, the trace's settings at the twin's rays, the ray tracer's versions
    and that record."""
    errors = radio.twin_errors
    trace_radio = dataclasses.replace(
        radio, channel="raytrace", samples_per_tx=errors.samples_per_tx, max_samples_per_tx=errors.samples_per_tx
    )
    _, _, sites = site_database(city, radio)
    record = {
        "prior": "raytraced",
        "version": RAYTRACED_PRIOR_VERSION,
        "twin_errors": dataclasses.asdict(errors),
        **sites,
    }
    return record, prior_key(city, RAYTRACE_MODEL, trace_radio, record)


def raytraced_prior_key(city: City, radio: RadioConfig) -> str:
    """The cache key of the ray-traced twin of ``city`` (it changes with every error and setting)."""
    return _twin_record(city, radio)[1]


def raytraced_twin_gain_map(city: City, radio: RadioConfig) -> GainMap:
    """The path gain of the operator's digital twin of ``city`` (:func:`raytraced_prior`), from the
    cache or ray traced now."""
    errors = radio.twin_errors
    record, key = _twin_record(city, radio)
    azimuth, tilt = np.asarray(record["azimuth_deg"]), np.asarray(record["tilt_deg"])
    cache = GainMapCache(radio.cache_dir)
    gm = cache.get(city, key)
    if gm is not None:
        gm.info["origin"] = "cache"
        return gm
    ok, reason = raytracer_available()
    if not ok:
        raise RayTracerUnavailable(f"env.prior=raytraced ray-traces a twin of {city.name!r} and cannot: {reason}")
    t0 = time.perf_counter()
    twin, edits, summary = twin_city(city, errors)
    log.info(
        "ray tracing the digital twin of %s (%d sites, %.0e rays per transmitter)",
        city.name,
        len(city.stations),
        errors.samples_per_tx,
    )
    plan = AntennaPlan(radio.antenna, city.stations, azimuth, tilt)
    res = trace_path_gain(
        twin,
        frequency_hz=radio.frequency_hz,
        samples_per_tx=errors.samples_per_tx,
        max_depth=radio.max_depth,
        diffraction=radio.diffraction,
        seed=radio.trace_seed,
        materials={"building": CONCRETE, "ground": CONCRETE} if errors.generic_material else None,
        antenna=radio.antenna,
        plan=plan,
        scene_edits=edits,
    )
    # a passive channel's path gain is below 1 (0 dB): a cell above it is an artefact of the estimate
    # (a few rays' tubes, a diffraction coefficient at its shadow boundary) and counts as no ray
    gain = np.where(np.isfinite(res.path_gain) & (res.path_gain < 1.0), res.path_gain, 0.0)
    gm = GainMap(
        gain_db=path_gain_db(gain),
        origin=(city.window.x0, city.window.y0),
        cell_size=city.window.cell_size,
        altitude=city.altitude,
        stations=plan.positions,
        channel_model=RAYTRACE_MODEL,
        frequency_hz=radio.frequency_hz,
        samples_per_tx=errors.samples_per_tx,
        info={
            "seconds": time.perf_counter() - t0,
            "trace_seconds": res.seconds,
            "no_ray_fraction": float(np.mean(gain <= 0.0)),
            "cells_above_0_db": int(np.sum(res.path_gain >= 1.0)),
            "versions": res.versions,
            "settings": res.settings,
            "twin": summary,
            "site_errors": record,
        },
    )
    cache.put(city, key, gm)
    gm.info["origin"] = "traced now"
    return gm


def twin_report(truth: RadioMap, prior: RadioMap) -> dict:
    """How far a prior is from its truth: the correlation of their psi over the cells, the share of
    cells in outage (psi > 0.5) of each, the mean absolute psi error and the share of cells whose
    outage the prior gets wrong."""
    a, b = truth.psi.reshape(-1).astype(np.float64), prior.psi.reshape(-1).astype(np.float64)
    corr = float(np.corrcoef(a, b)[0, 1]) if a.std() > 0 and b.std() > 0 else float("nan")
    return {
        "corr_prior_truth": corr,
        "outage_share_truth": float((a > 0.5).mean()),
        "outage_share_prior": float((b > 0.5).mean()),
        "mean_abs_psi_error": float(np.abs(a - b).mean()),
        "outage_misread_share": float(((a > 0.5) != (b > 0.5)).mean()),
    }
