"""From a city to its radio map: path gain (ray traced or analytic), cached by a content hash,
then SINR of the serving station and outage probability.

``channel``:
* ``raytrace``: Sionna RT (:mod:`uav_tl.radio.raytrace`); an error if it cannot run;
* ``analytic``: 3GPP TR 36.777 air-to-ground path loss with LoS from the building map;
* ``auto``: a shipped or cached ray-traced map, else ray tracing, else the analytic model,
  announced by a warning and recorded in the map's provenance (``fallback`` in its notes).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import logging
import os
import warnings
from dataclasses import asdict, dataclass
from importlib import metadata
from pathlib import Path
from typing import Optional

import numpy as np

from uav_tl.cities import Area, City, Window, default_areas
from uav_tl.cities.catalog import (
    MAP_SOURCES,
    CityConfig,
    as_area,
    build_city,
    check_areas,
    check_city_config,
    city_arg_config,
    data_path,
)
from uav_tl.names import check_name
from uav_tl.radio.analytic import CHANNEL_MODEL, analytic_path_gain
from uav_tl.radio.antenna import AntennaPlan
from uav_tl.radio.config import (  # noqa: F401  (defined there, re-exported)
    CHANNELS,
    PRIORS,
    AntennaConfig,
    RadioConfig,
)
from uav_tl.radio.gain_map import GainMap
from uav_tl.radio.link import fading_name, fill_missing, noise_power_dbm, outage_probability, serving_sinr_db
from uav_tl.radio.procedural import procedural_radio_map
from uav_tl.radio.radio_map import Provenance, RadioMap, RadioMapError
from uav_tl.radio.raytrace import trace_path_gain
from uav_tl.sionna_runtime import RayTracerUnavailable, raytracer_available

log = logging.getLogger(__name__)
ALGORITHM_VERSION = 2  # bump when the way a gain map is computed changes (2: antenna plans)
RAYTRACE_MODEL = "sionna-rt"


class FallbackWarning(UserWarning):
    """The ray tracer could not run; a radio map was made with the analytic channel instead."""


# keys and storage ------------------------------------------------------------------------
def _model_settings(model: str, radio: RadioConfig) -> dict:
    s = {
        "model": model,
        "frequency_hz": float(radio.frequency_hz),
        "algorithm": ALGORITHM_VERSION,
        "antenna": asdict(radio.antenna),
    }
    if model == RAYTRACE_MODEL:
        s.update(
            samples_per_tx=int(radio.samples_per_tx),
            max_depth=int(radio.max_depth),
            diffraction=bool(radio.diffraction),
            max_no_ray_fraction=float(radio.max_no_ray_fraction),
            max_samples_per_tx=int(radio.max_samples_per_tx),
        )
    return s


def _versions(model: str) -> dict:
    names = ("sionna-rt", "mitsuba", "drjit") if model == RAYTRACE_MODEL else ()
    out = {}
    for n in names:
        try:
            out[n] = metadata.version(n)
        except metadata.PackageNotFoundError:
            out[n] = None
    return out


def map_key(city: City, model: str, radio: RadioConfig, with_versions: bool = True) -> str:
    """Hash of everything that determines a gain map: geometry, stations, altitude, frequency,
    samples, model and (for the cache, not for shipped maps) the ray tracer's versions."""
    spec = {"city": city.fingerprint(), **_model_settings(model, radio)}
    if with_versions:
        spec["versions"] = _versions(model)
    return hashlib.sha256(json.dumps(spec, sort_keys=True).encode()).hexdigest()


def default_cache_dir() -> Path:
    return Path(os.environ.get("UAV_TL_CACHE") or Path.home() / ".cache" / "uav-tl" / "radio-maps")


class CacheWarning(UserWarning):
    """The radio-map cache cannot be written; maps are made without it."""


_UNWRITABLE: set[Path] = set()  # cache folders already warned about in this process


class GainMapCache:
    """One ``.npz`` per key; writes are atomic; a damaged file is reported, ignored and replaced.

    A cache that cannot be written (a read-only file system, a folder where a file should be) is
    announced once per folder by a :class:`CacheWarning`, and the maps are made without it."""

    def __init__(self, root: str | os.PathLike | None = None):
        self.root = Path(root) if root else default_cache_dir()

    def path(self, city: City, key: str) -> Path:
        check_name("city name", city.name, RadioMapError)  # a file in the cache folder, never outside it
        return self.root / f"{city.name}-{key[:20]}.npz"

    def get(self, city: City, key: str) -> Optional[GainMap]:
        path = self.path(city, key)
        if not path.is_file():  # absent, or not a file (put reports what is in the way)
            return None
        try:
            gm = GainMap.load(path)
        except RadioMapError as err:
            warnings.warn(f"ignoring a damaged cached radio map; it will be recomputed: {err}", stacklevel=2)
            return None
        return gm if gm.info.get("key") == key else None

    def put(self, city: City, key: str, gm: GainMap) -> Optional[Path]:
        """The file written, or None when the cache cannot be written (warned once per folder)."""
        gm.info["key"] = key
        path = self.path(city, key)
        try:
            return gm.save(path)
        except OSError as err:
            if self.root not in _UNWRITABLE:
                _UNWRITABLE.add(self.root)
                warnings.warn(
                    f"radio-map cache {self.root} cannot be written ({path.name}: "
                    f"{err.strerror or err}); making radio maps without caching them",
                    CacheWarning,
                    stacklevel=2,
                )
            return None


def shipped_gain_map(city: City, spec_key: str) -> Optional[GainMap]:
    """A gain map shipped with the package (``uav_tl/data/gain_maps``) for this exact city and settings."""
    path = data_path("gain_maps", f"{city.name}.npz")
    if not path.is_file():
        return None
    try:
        gm = GainMap.load(path)
    except RadioMapError as err:
        warnings.warn(f"ignoring a damaged shipped radio map: {err}", stacklevel=2)
        return None
    return gm if gm.info.get("spec_key") == spec_key else None


# computing -------------------------------------------------------------------------------
def path_gain_db(path_gain: np.ndarray) -> np.ndarray:
    """Path gain in dB, NaN where no path reached (gain 0 or not a number)."""
    g = np.asarray(path_gain, dtype=np.float64)
    with np.errstate(divide="ignore"):
        db = 10.0 * np.log10(g)
    db[~(g > 0)] = np.nan
    return db


def trace_gain_map(city: City, radio: RadioConfig) -> GainMap:
    res = trace_path_gain(
        city,
        frequency_hz=radio.frequency_hz,
        samples_per_tx=radio.samples_per_tx,
        max_depth=radio.max_depth,
        diffraction=radio.diffraction,
        seed=radio.trace_seed,
        max_no_ray_fraction=radio.max_no_ray_fraction,
        max_samples_per_tx=radio.max_samples_per_tx,
        antenna=radio.antenna,
    )
    info = {
        "seconds": res.seconds,
        "no_ray_fraction": res.no_ray_fraction,
        "versions": res.versions,
        "settings": res.settings,
    }
    return GainMap(
        gain_db=path_gain_db(res.path_gain),
        origin=(city.window.x0, city.window.y0),
        cell_size=city.window.cell_size,
        altitude=city.altitude,
        stations=AntennaPlan(radio.antenna, city.stations).positions,
        channel_model=RAYTRACE_MODEL,
        frequency_hz=radio.frequency_hz,
        samples_per_tx=radio.samples_per_tx,
        info=info,
    )


def analytic_gain_map(city: City, radio: RadioConfig, note: str = "", plan: Optional[AntennaPlan] = None) -> GainMap:
    """The analytic channel's gain map of ``city``, with the antennas of ``radio`` or of ``plan`` (a
    plan of one's own, e.g. with the site database's errors: :mod:`uav_tl.radio.twin`)."""
    plan = plan or AntennaPlan(radio.antenna, city.stations)
    info = {"antenna": plan.as_dict(), **({"note": note} if note else {})}
    return GainMap(
        gain_db=path_gain_db(analytic_path_gain(city, radio.frequency_hz, plan=plan)),
        origin=(city.window.x0, city.window.y0),
        cell_size=city.window.cell_size,
        altitude=city.altitude,
        stations=plan.positions,
        channel_model=CHANNEL_MODEL,
        frequency_hz=radio.frequency_hz,
        info=info,
    )


def raytraced_channel(city: City, radio: RadioConfig, cache: "GainMapCache") -> GainMap:
    """``channel=raytrace``: the shipped or cached ray-traced map, else Sionna RT now;
    :class:`RayTracerUnavailable` (naming what to install) if it cannot run."""
    spec_key = map_key(city, RAYTRACE_MODEL, radio, with_versions=False)
    key = map_key(city, RAYTRACE_MODEL, radio)
    found = shipped_gain_map(city, spec_key)
    if found is not None:
        found.info["origin"] = "shipped with uav-tl"
        return found
    found = cache.get(city, key)
    if found is not None:
        found.info["origin"] = "cache"
        return found
    ok, reason = raytracer_available()
    if not ok:
        raise RayTracerUnavailable(reason)
    log.info(
        "ray tracing %s (%d sites, %s, %.0e samples per transmitter)",
        city.name,
        len(city.stations),
        radio.antenna.describe(),
        radio.samples_per_tx,
    )
    gm = trace_gain_map(city, radio)
    gm.info["spec_key"] = spec_key
    cache.put(city, key, gm)
    gm.info["origin"] = "traced now"
    return gm


def analytic_channel(city: City, radio: RadioConfig, cache: "GainMapCache") -> GainMap:
    """``channel=analytic``: the 3GPP air-to-ground model with line of sight from the building map."""
    return _cached_analytic(city, radio, cache)


def auto_channel(city: City, radio: RadioConfig, cache: "GainMapCache") -> GainMap:
    """``channel=auto``: ray traced where it can be, else the analytic model, with a warning and
    ``fallback`` in the map's provenance."""
    try:
        return raytraced_channel(city, radio, cache)
    except RayTracerUnavailable as err:
        note = f"fallback: ray tracer unavailable ({err})"
    warnings.warn(
        f"city {city.name!r}: {note}; using the analytic 3GPP air-to-ground channel instead",
        FallbackWarning,
        stacklevel=3,
    )
    return _cached_analytic(city, radio, cache, note)


def gain_map_for(city: City, radio: RadioConfig) -> GainMap:
    """The path gain of every station to every cell, by the channel ``radio.channel`` names."""
    radio.validate()
    return CHANNELS.get(radio.channel)(city, radio, GainMapCache(radio.cache_dir))


def _cached_analytic(city: City, radio: RadioConfig, cache: GainMapCache, note: str = "") -> GainMap:
    key = map_key(city, CHANNEL_MODEL, radio)
    gm = cache.get(city, key)
    if gm is None:
        gm = analytic_gain_map(city, radio)
        cache.put(city, key, gm)
        gm.info["origin"] = "computed now"
    else:
        gm.info["origin"] = "cache"
    if note:
        gm.info["note"] = note
    return gm


def radio_map_from_gain(gm: GainMap, city: City, radio: RadioConfig) -> RadioMap:
    """Received power per station (missing cells filled with their neighbours' median), SINR of
    the strongest station against the others plus kTB·NF noise, and psi from the fading model."""
    rx_dbm = city.tx_power_dbm + fill_missing(gm.gain_db.astype(np.float64), gm.missing)
    sinr = serving_sinr_db(rx_dbm, noise_power_dbm(radio.bandwidth_hz, radio.noise_figure_db), radio.load)
    psi = outage_probability(sinr, radio.outage_threshold_db, radio.k_factor)
    notes = gm.info.get("note", "")
    return RadioMap(
        sinr_db=sinr,
        psi=psi,
        origin=gm.origin,
        cell_size=gm.cell_size,
        altitude=gm.altitude,
        stations=city.stations,
        provenance=Provenance(
            channel_model=gm.channel_model,
            frequency_hz=gm.frequency_hz,
            samples_per_tx=gm.samples_per_tx,
            fading=fading_name(radio.k_factor),
            notes=notes,
        ),
        outage_threshold_db=radio.outage_threshold_db,
        extra={
            "city": city.name,
            "city_source": city.source,
            "no_ray_fraction": gm.no_ray_fraction,
            "features": city.features().as_dict(),
            "gain_map": {k: v for k, v in gm.info.items() if k != "note"},
            "radio": asdict(radio),
        },
    )


def city_radio_map(city: City, radio: Optional[RadioConfig] = None) -> RadioMap:
    radio = radio or RadioConfig()
    return radio_map_from_gain(gain_map_for(city, radio), city, radio)


def radio_summary(rm: RadioMap) -> dict:
    """What a run's radio map is, in a few numbers: channel, where it came from (shipped, cache,
    traced now), tracing time and rays, the share of station-cell pairs no ray reached, and the
    share of cells in outage (psi > 0.5). ``results.json`` records it as ``radio_summary``."""
    gm_info = rm.extra.get("gain_map", {})
    settings = gm_info.get("settings", {})
    traced = rm.provenance.channel_model == RAYTRACE_MODEL
    return {
        "city": rm.extra.get("city"),
        "channel_model": rm.provenance.channel_model,
        "from": gm_info.get("origin", "computed now"),
        "stations": int(len(rm.stations)),
        "trace_s": round(float(gm_info["seconds"]), 1) if traced and "seconds" in gm_info else None,
        "rays_per_transmitter": int(settings.get("samples_shot_per_tx", rm.provenance.samples_per_tx))
        if traced
        else None,
        "no_ray_share": round(float(rm.extra["no_ray_fraction"]), 4)
        if traced and "no_ray_fraction" in rm.extra
        else None,
        "outage_share": round(float(rm.outage().mean()), 4),
        "mean_psi": round(float(rm.psi.mean()), 4),
        "fallback": "fallback" in rm.provenance.notes,
    }


def format_radio_summary(s: dict) -> str:
    """:func:`radio_summary` as one line."""
    parts = [f"radio map of {s['city']}: {s['channel_model']} ({s['from']})", f"{s['stations']} stations"]
    if s["rays_per_transmitter"] is not None:
        parts.append(f"{s['rays_per_transmitter']:.1e} rays per transmitter")
    if s["trace_s"] is not None:
        parts.append(f"traced in {s['trace_s']:.0f} s")
    if s["no_ray_share"] is not None:
        parts.append(f"no-ray share {100 * s['no_ray_share']:.1f} %")
    parts.append(f"outage share {100 * s['outage_share']:.0f} %")
    return ", ".join(parts) + (" (FALLBACK: analytic channel, no ray tracer)" if s["fallback"] else "")


@dataclass
class CityMap:
    """What a training run needs from a city: its radio map and its launch and target areas."""

    radio_map: RadioMap  # the truth: what the UAV flies through, pays for and measures
    launch_area: Area
    target_area: Area
    city: Optional[City] = None  # None for sources without geometry (shadowing, file)
    # the map the policy observes (env.prior: the operator's prediction, uav_tl.radio.twin); None: the truth
    prior: Optional[RadioMap] = None

    @property
    def observed_map(self) -> RadioMap:
        """The map a policy is shown: the prior, or the truth where there is none (an oracle)."""
        return self.radio_map if self.prior is None else self.prior

    @property
    def heights(self) -> Optional[np.ndarray]:
        """The building heights on the map's grid, or None for a source without geometry."""
        return None if self.city is None else self.city.heights

    def with_prior(self, name: str, city_cfg, radio: Optional[RadioConfig] = None) -> "CityMap":
        """This city map with the prior ``name`` (an ``env.prior``) made for it (``truth``: none)."""
        radio = radio or RadioConfig()
        made = prior_map(name, city_cfg, self.city, self.radio_map, radio)
        return dataclasses.replace(self, prior=None if made is self.radio_map else made)


PRIOR_NOTE = "the operator's prior (env.prior={name}), not the map the UAV flies through"


def prior_map(name: str, city_cfg, city, truth: RadioMap, radio: RadioConfig) -> RadioMap:
    """The prior ``name`` (an ``env.prior``, :data:`~uav_tl.radio.config.PRIORS`; the makers are in
    :mod:`uav_tl.radio.twin`) of the city whose true map is ``truth``, checked to lie on the truth's
    grid and recorded as a prior in its metadata (``truth`` is returned as it is)."""
    prior = PRIORS.get(name)(city_cfg, city, truth, radio)
    if prior is truth:
        return truth
    same_grid = (
        prior.shape == truth.shape
        and np.allclose(prior.origin, truth.origin)
        and np.isclose(prior.cell_size, truth.cell_size)
    )
    if not same_grid:
        raise ValueError(
            f"city {city_cfg.name!r}: the {name} prior's grid ({prior.shape}, origin {prior.origin}, "
            f"{prior.cell_size:g} m) is not the true map's ({truth.shape}, origin {truth.origin}, "
            f"{truth.cell_size:g} m)"
        )
    prior.extra["prior"] = name
    prior.extra["note"] = PRIOR_NOTE.format(name=name)
    prior.extra.setdefault("city", city_cfg.name)
    return prior


def shadowing_map(city_cfg, radio: RadioConfig, shadowing_db: float = 8.0) -> RadioMap:
    """``city.source=shadowing``: a log-distance map with correlated shadowing (of ``shadowing_db``),
    no geometry."""
    return procedural_radio_map(
        width_m=city_cfg.width_m,
        height_m=city_cfg.height_m,
        cell_size=city_cfg.cell_size,
        altitude=city_cfg.altitude if city_cfg.altitude is not None else 100.0,
        n_stations=city_cfg.n_stations if city_cfg.n_stations is not None else 4,
        seed=city_cfg.map_seed,
        frequency_hz=radio.frequency_hz,
        k_factor=radio.k_factor,
        shadowing_db=shadowing_db,
    )


def saved_map(city_cfg, radio: RadioConfig) -> RadioMap:
    """``city.source=file``: a radio map saved with :meth:`RadioMap.save` (``city.radio_map_file``)."""
    if not city_cfg.radio_map_file:
        raise ValueError(f"city {city_cfg.name!r}: source 'file' needs city.radio_map_file")
    return RadioMap.load(city_cfg.radio_map_file)


def city_map_for(city_cfg, radio: Optional[RadioConfig] = None, prior: str = "truth") -> CityMap:
    """The radio map and areas a :class:`~uav_tl.cities.catalog.CityConfig` stands for: a city of
    :data:`~uav_tl.cities.catalog.CITY_SOURCES` and its radio map, or a map of
    :data:`~uav_tl.cities.catalog.MAP_SOURCES` (no geometry); with the map the policy observes,
    ``prior`` (an ``env.prior``: ``truth``, the default, observes the true map)."""
    radio = radio or RadioConfig()
    radio.validate()
    if city_cfg.source in MAP_SOURCES:  # (build_city checks the config of a city with geometry)
        check_city_config(city_cfg)
        rm = MAP_SOURCES.get(city_cfg.source)(city_cfg, radio)
        x0, x1, y0, y1 = rm.extent
        launch, target = default_areas(Window(x0, y0, x1 - x0, y1 - y0, rm.cell_size))
        launch, target = as_area(city_cfg.launch_area) or launch, as_area(city_cfg.target_area) or target
        check_areas(city_cfg.name, launch, target, rm.extent)
        cm = CityMap(rm, launch, target)
    else:
        city = build_city(city_cfg)
        cm = CityMap(city_radio_map(city, radio), city.launch_area, city.target_area, city)
    cm.radio_map.extra.setdefault("city", city_cfg.name)
    cm.radio_map.extra["summary"] = radio_summary(cm.radio_map)
    log.info(format_radio_summary(cm.radio_map.extra["summary"]))
    return cm.with_prior(prior, city_cfg, radio)


def city_maps_for(cities: list, radio: Optional[RadioConfig] = None, prior: str = "truth") -> dict[str, CityMap]:
    """``{name: CityMap}`` of several city arguments (built-in names, ``.osm`` files, city YAMLs or
    :class:`~uav_tl.cities.catalog.CityConfig`), as a run over several cities trains in. The same
    city twice is refused: it would weigh that city double without saying so."""
    cfgs = [c if isinstance(c, CityConfig) else city_arg_config(c) for c in cities]
    names = [c.name for c in cfgs]
    twice = sorted({n for n in names if names.count(n) > 1})
    if twice:
        raise ValueError(f"cities=[...] names {', '.join(twice)} more than once")
    return {c.name: city_map_for(c, radio, prior) for c in cfgs}
