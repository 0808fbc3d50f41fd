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
  stations and the distance law).

Every prior lies on the truth's grid, so one cell index reads both
(:func:`uav_tl.radio.builder.prior_map` checks it). :func:`twin_report` says how far a prior is
from its truth.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import zlib

import numpy as np

from uav_tl.radio.analytic import CHANNEL_MODEL
from uav_tl.radio.antenna import AntennaPlan
from uav_tl.radio.builder import GainMapCache, analytic_gain_map, map_key, radio_map_from_gain, shadowing_map
from uav_tl.radio.config import PriorErrors, RadioConfig
from uav_tl.radio.radio_map import RadioMap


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
    azimuth, tilt = site_errors(city.name, len(city.stations), radio.prior_errors)
    errors = {
        "prior_errors": dataclasses.asdict(radio.prior_errors),
        "azimuth_deg": azimuth.tolist(),
        "tilt_deg": tilt.tolist(),
    }
    key = hashlib.sha256(
        (map_key(city, CHANNEL_MODEL, radio) + json.dumps(errors, sort_keys=True)).encode()
    ).hexdigest()
    cache = GainMapCache(radio.cache_dir)
    gm = cache.get(city, key)
    if gm is None:
        gm = analytic_gain_map(city, radio, plan=AntennaPlan(radio.antenna, city.stations, azimuth, tilt))
        gm.info["site_errors"] = errors
        cache.put(city, key, gm)
        gm.info["origin"] = "computed now"
    return radio_map_from_gain(gm, city, radio)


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
