"""The built-in cities and `CityConfig`, the typed config behind ``conf/city/*.yaml``.

Built-in cities (``source: builtin``, looked up by ``name``):
* twins of the paper's seven cities (:data:`~uav_tl.cities.procedural.PAPER_CITIES`):
  statistical twins generated to match the paper's feature table, not the real geometry;
* ``synthetic_average``: the neutral city for the fallback model M_G, averaged over the
  paper's library cities (Birmingham, Manchester, London, Rosslyn);
* Sionna RT's real-city scenes (munich, etoile, florence, san_francisco), measured by ray
  casting and shipped as city files (``uav_tl/data/cities``);
* ``real_average``: the neutral city for the second experiment's M_G, averaged over the real
  cities of its library (munich, etoile, san_francisco; florence is held out);
* ``kirchberg_osm``: a small real OpenStreetMap extract (osmnx's test file ``munich-small.osm``,
  whose buildings are in Kirchberg an der Iller) (© OpenStreetMap contributors, ODbL).

Other sources: ``procedural`` (targets given in the config), ``osm`` (any ``.osm``/``.osm.bz2``
file), and two without geometry: ``shadowing`` (a log-distance map with correlated shadowing,
:mod:`uav_tl.radio.procedural`) and ``file`` (a saved :class:`~uav_tl.radio.RadioMap`).
"""

from __future__ import annotations

import dataclasses
import zlib
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Optional

from omegaconf import OmegaConf
from omegaconf.errors import OmegaConfBaseException

from uav_tl.cities import procedural
from uav_tl.cities.city import City, CityError, place_stations, seeded_areas
from uav_tl.cities.features import CityFeatures
from uav_tl.cities.geometry import Area
from uav_tl.cities.osm import is_osm_file, osm_city, osm_city_name
from uav_tl.cities.sionna_scenes import sionna_city
from uav_tl.names import name_error
from uav_tl.ranges import bounded
from uav_tl.registry import Registry

LIBRARY_CITIES = ("birmingham", "manchester", "london", "rosslyn")  # the paper's initial library (docs/method.md §7.2)
SIONNA_CITIES = ("munich", "etoile", "florence", "san_francisco")
OSM_CITIES = {"kirchberg_osm": "munich-small.osm"}  # osmnx's "munich-small" test file lies in Kirchberg an der Iller
# the second experiment (real geometry): its library, and the city its M_G is trained in
REAL_LIBRARY_CITIES = ("munich", "etoile", "san_francisco")
AVERAGE_CITIES = {"synthetic_average": LIBRARY_CITIES, "real_average": REAL_LIBRARY_CITIES}

# city.source -> a function CityConfig -> City: a city with geometry, whose radio map uav_tl.radio
# computes (filled below)
CITY_SOURCES: Registry = Registry("city source")
# city.source -> a function (CityConfig, RadioConfig) -> RadioMap: a map without geometry (no City,
# no features), made by uav_tl.radio and imported when one is used
MAP_SOURCES: Registry = Registry(
    "map source", {"shadowing": "uav_tl.radio.builder:shadowing_map", "file": "uav_tl.radio.builder:saved_map"}
)


@dataclass
class CityConfig:
    name: str = "synthetic_a"
    source: str = bounded("shadowing", choices=(CITY_SOURCES, MAP_SOURCES))
    # cities with geometry: overrides of the city's own settings (None keeps them)
    altitude: Optional[float] = bounded(None, gt=0)
    n_stations: Optional[int] = bounded(None, ge=1)
    station_seed: int = bounded(0, ge=0)
    layout_seed: int = bounded(0, ge=0)  # procedural layouts
    cell_size: float = bounded(5.0, gt=0)
    # source: procedural (targets of the layout)
    area_m2: Optional[float] = bounded(None, gt=0)
    coverage: Optional[float] = bounded(None, gt=0, lt=1)
    mean_height: Optional[float] = bounded(None, gt=0)
    max_height: Optional[float] = bounded(None, gt=0)
    # source: osm
    osm_file: Optional[str] = None
    # source: shadowing (a map without geometry)
    width_m: float = bounded(960.0, gt=0)
    height_m: float = bounded(630.0, gt=0)
    map_seed: int = bounded(0, ge=0)
    # source: file
    radio_map_file: Optional[str] = None
    launch_area: Optional[Area] = None
    target_area: Optional[Area] = None
    # built-in cities: launch and target areas drawn from this seed (seeded_areas); None: from the name
    area_seed: Optional[int] = bounded(None, ge=0)
    # ... along this heading (degrees from east, anticlockwise); None: the city's (AREA_HEADINGS_DEG),
    # drawn from the seed for a city without one
    area_heading_deg: Optional[float] = bounded(None, ge=-180, le=180)


# built-in cities left out of the task's checks and of the protocol, with the reason
NOT_TASK_CITIES = {
    "kirchberg_osm": "its map is 225 m across (11 x 11 moves): trips are a few moves long and no detour pays "
    "(map gap 1.02 at any outage weight), so it stays an example of OSM import only",
}


def task_city_names() -> list[str]:
    """The built-in cities the task is defined on: every built-in city but :data:`NOT_TASK_CITIES`."""
    return [n for n in builtin_names() if n not in NOT_TASK_CITIES]


def builtin_names() -> list[str]:
    return [*procedural.PAPER_CITIES, *AVERAGE_CITIES, *SIONNA_CITIES, *OSM_CITIES]


def data_path(*parts: str) -> Path:
    """A path inside the package's shipped data (``uav_tl/data``)."""
    return Path(str(resources.files("uav_tl").joinpath("data", *parts)))


def shipped_city_path(name: str) -> Path:
    return data_path("cities", f"{name}.npz")


def _builtin(name: str, cfg: CityConfig) -> City:
    if name in procedural.PAPER_CITIES:
        targets = procedural.twin_targets(name)
        if cfg.altitude is not None or cfg.n_stations is not None:
            targets = dataclasses.replace(
                targets,
                uav_altitude=cfg.altitude or targets.uav_altitude,
                n_stations=cfg.n_stations or targets.n_stations,
            )
        return procedural.procedural_city(
            name, targets, seed=cfg.layout_seed, cell_size=cfg.cell_size, station_seed=cfg.station_seed
        )
    if name in AVERAGE_CITIES:  # features averaged over cities: the twins' targets, else measured
        targets = procedural.synthetic_average(
            [
                procedural.twin_targets(c)
                if c in procedural.PAPER_CITIES
                else _builtin(c, CityConfig(name=c)).features()
                for c in AVERAGE_CITIES[name]
            ]
        )
        return procedural.procedural_city(
            name, targets, seed=cfg.layout_seed, cell_size=cfg.cell_size, station_seed=cfg.station_seed
        )
    if name in SIONNA_CITIES:
        path = shipped_city_path(name)
        if path.is_file():
            return City.load(path)
        return sionna_city(name, cell_size=cfg.cell_size, station_seed=cfg.station_seed)
    if name in OSM_CITIES:  # its own altitude and stations, fixed before the importer derived them
        return osm_city(
            data_path("osm", OSM_CITIES[name]),
            name=name,
            cell_size=cfg.cell_size,
            station_seed=cfg.station_seed,
            altitude=50.0,
            n_stations=3,
        )
    raise CityError(f"unknown city {name!r}; built-in cities: {', '.join(builtin_names())}")


# the heading of each task city's trip (launch square's centre to target square's), degrees from
# east, anticlockwise: the golden-angle sequence (137.5 degrees apart) over task_city_names(), so
# that the cities' headings spread evenly over every direction (any first k of them nearly so; a
# new city takes the next term). The seed still places the squares along the heading.
AREA_HEADINGS_DEG = {
    "birmingham": 0.0,
    "manchester": 137.5,
    "york": -85.0,
    "beijing": 52.5,
    "london": -170.0,
    "rosslyn": -32.5,
    "ottawa": 105.0,
    "synthetic_average": -117.4,
    "real_average": 20.1,
    "munich": 157.6,
    "etoile": -64.9,
    "florence": 72.6,
    "san_francisco": -149.9,
}


def area_seed_of(name: str) -> int:
    """The default seed of a built-in city's launch and target areas (a hash of its name)."""
    return zlib.crc32(name.encode()) % 10_000


def builtin_city(cfg: CityConfig) -> City:
    """A built-in city by name, its launch and target areas drawn from its seed, and the config's
    altitude and station count if given."""
    city = _builtin(cfg.name, cfg)
    seed = area_seed_of(cfg.name) if cfg.area_seed is None else int(cfg.area_seed)
    heading = AREA_HEADINGS_DEG.get(cfg.name) if cfg.area_heading_deg is None else cfg.area_heading_deg
    launch, target = seeded_areas(city.window, seed, heading_deg=heading)
    city = dataclasses.replace(city, launch_area=launch, target_area=target, meta={**city.meta, "area_seed": seed})
    if cfg.altitude is not None and cfg.altitude != city.altitude:
        city = dataclasses.replace(city, altitude=float(cfg.altitude))
    if cfg.n_stations is not None and cfg.n_stations != len(city.stations):
        city = dataclasses.replace(
            city,
            stations=place_stations(
                city.heights,
                city.window,
                cfg.n_stations,
                seed=cfg.station_seed,
                antenna_height=city.antenna_height,
                ground=city.ground,
            ),
        )
    return city


def procedural_from_config(cfg: CityConfig) -> City:
    """A layout generated to match the config's targets (area, coverage, heights, altitude, stations)."""
    missing = [k for k in ("area_m2", "coverage", "mean_height", "max_height") if getattr(cfg, k) is None]
    unset = [k for k in ("altitude", "n_stations") if getattr(cfg, k) is None]
    if missing or unset:
        raise CityError(
            f"city {cfg.name!r}: a procedural city needs area_m2, coverage, mean_height, max_height, "
            f"altitude and n_stations (missing: {', '.join(missing + unset)})"
        )
    targets = CityFeatures(
        area_m2=cfg.area_m2,
        coverage=cfg.coverage,
        mean_height=cfg.mean_height,
        max_height=cfg.max_height,
        n_stations=cfg.n_stations,
        uav_altitude=cfg.altitude,
    )
    return procedural.procedural_city(
        cfg.name, targets, seed=cfg.layout_seed, cell_size=cfg.cell_size, station_seed=cfg.station_seed
    )


# settings that only some sources read: setting one for another source is a mistake
_SOURCE_ONLY = {
    "area_m2": ("procedural",),
    "coverage": ("procedural",),
    "mean_height": ("procedural",),
    "max_height": ("procedural",),
    "osm_file": ("osm",),
    "radio_map_file": ("file",),
    "width_m": ("shadowing",),
    "height_m": ("shadowing",),
    "map_seed": ("shadowing",),
    "area_seed": ("builtin",),
    "area_heading_deg": ("builtin",),
}


def city_config_errors(cfg: CityConfig) -> list[str]:
    """What is inconsistent in a city's config, each with the override that fixes it (empty: none).

    Catches the overrides of a built-in city that would silently mean something else: a source's
    setting given to another source (``city.osm_file`` on the default shadowing city), and a city
    of another source still carrying a built-in city's name (its runs and library entry would be
    filed under that city)."""
    if why := name_error("city.name", cfg.name):  # it names folders and files: nothing else matters first
        return [why]
    defaults = CityConfig()
    if cfg.source != "builtin" and cfg.name in builtin_names():
        return [  # the fix (a name of its own, or city=osm) makes the rest of a built-in city's settings moot
            f"city.name={cfg.name!r} is a built-in city, but city.source={cfg.source!r}: its runs and library "
            f"models would be filed under {cfg.name!r}; give it its own name (city.name=...)"
            + (" or use city=osm city.osm_file=<file>" if cfg.source == "osm" else "")
        ]
    if cfg.name == defaults.name and cfg.source != defaults.source:
        return [
            f"city.source={cfg.source!r} on the default city {defaults.name!r} keeps its name, areas, altitude and "
            "stations: "
            + (
                "use city=osm city.osm_file=<file> instead (the importer's defaults, named after the file)"
                if cfg.source == "osm"
                else "choose a city (city=<name>) or set city.name=<name> city.launch_area=null city.target_area=null"
            )
        ]
    errors = []
    for key, sources in _SOURCE_ONLY.items():
        value = getattr(cfg, key)
        if cfg.source not in sources and value is not None and value != getattr(defaults, key):
            fix = (
                "use city=osm city.osm_file=<file> (a city of its own, named after the file)"
                if key == "osm_file"
                else f"set city.source={sources[0]} or drop city.{key}"
            )
            errors.append(f"city.{key} is read only by source {sources[0]!r}, not {cfg.source!r}: {fix}")
    return errors


def check_city_config(cfg: CityConfig) -> None:
    """Raise :class:`CityError` with every inconsistency :func:`city_config_errors` finds."""
    if errors := city_config_errors(cfg):
        raise CityError(f"city {cfg.name!r}: " + "; ".join(errors))


def check_areas(name: str, launch: Area, target: Area, extent: tuple[float, float, float, float]) -> None:
    """Launch and target areas must lie on the map; the error names the overrides that fix it."""
    for key, area in (("launch_area", launch), ("target_area", target)):
        try:
            area.check_within(f"city.{key}", extent)
        except ValueError as err:
            raise CityError(
                f"city {name!r}: {err}; set city.{key}=null to place it on the map (city.launch_area=null "
                "city.target_area=null for both), or give an area inside it"
            ) from None


def _given(cfg: CityConfig) -> dict:
    return {k: v for k, v in (("altitude", cfg.altitude), ("n_stations", cfg.n_stations)) if v is not None}


def osm_from_config(cfg: CityConfig) -> City:
    """The buildings of an OpenStreetMap file (``city.osm_file``); its altitude and stations derived
    from the map unless the config gives them (:func:`uav_tl.cities.osm.osm_city`)."""
    if not cfg.osm_file:
        raise CityError(f"city {cfg.name!r}: source 'osm' needs city.osm_file")
    return osm_city(cfg.osm_file, name=cfg.name, cell_size=cfg.cell_size, station_seed=cfg.station_seed, **_given(cfg))


def sionna_from_config(cfg: CityConfig) -> City:
    """One of Sionna RT's scenes, measured by ray casting (needs Sionna RT)."""
    return sionna_city(cfg.name, cell_size=cfg.cell_size, station_seed=cfg.station_seed, **_given(cfg))


for _name, _build in (
    ("builtin", builtin_city),
    ("procedural", procedural_from_config),
    ("osm", osm_from_config),
    ("sionna", sionna_from_config),
):
    CITY_SOURCES.register(_name, _build)


def build_city(cfg: CityConfig) -> City:
    """The `City` a config names (:data:`CITY_SOURCES`), with its launch and target areas if given."""
    check_city_config(cfg)
    if cfg.source in MAP_SOURCES:
        raise CityError(
            f"city {cfg.name!r}: source {cfg.source!r} has no geometry "
            f"(sources with geometry: {', '.join(CITY_SOURCES.names())})"
        )
    return _with_areas(CITY_SOURCES.get(cfg.source)(cfg), cfg)


def _with_areas(city: City, cfg: CityConfig) -> City:
    if cfg.launch_area is None and cfg.target_area is None:
        return city
    launch, target = as_area(cfg.launch_area) or city.launch_area, as_area(cfg.target_area) or city.target_area
    check_areas(cfg.name, launch, target, city.window.extent)
    return dataclasses.replace(city, launch_area=launch, target_area=target)


DEFAULT_CITY = CityConfig().name  # "synthetic_a", the shadowing map conf/city/synthetic_a.yaml describes


def city_config_of(city: "str | CityConfig | None") -> CityConfig:
    """The :class:`CityConfig` a city argument stands for: a config as it is; a built-in city's name
    (:func:`builtin_names`); ``None`` or ``"synthetic_a"``: the default city, ``CityConfig()`` (a
    960 m x 630 m shadowing map without geometry, the command line's default). An unknown name
    raises :class:`CityError` listing the known ones."""
    if isinstance(city, CityConfig):
        return city
    if city is None or city == DEFAULT_CITY:
        return CityConfig()
    if not isinstance(city, str):
        raise TypeError(f"city must be a built-in city's name or a CityConfig, got {type(city).__name__}")
    if city not in builtin_names():
        raise CityError(f"unknown city {city!r}; built-in cities: {', '.join([DEFAULT_CITY, *builtin_names()])}")
    return CityConfig(name=city, source="builtin")


def city_arg_config(arg: str, altitude: float | None = None, n_stations: int | None = None) -> CityConfig:
    """The :class:`CityConfig` a city argument of a command line or of ``cities=[...]`` stands for:
    an OpenStreetMap file (``.osm``/``.osm.bz2``: named after the file, its altitude and stations
    derived from the map unless given), a city YAML (the fields of ``conf/city/*.yaml``) or a
    built-in name. A missing file, a bad YAML or an unknown name raises :class:`CityError`."""
    if is_osm_file(arg) or arg.lower().endswith((".yaml", ".yml")):
        if not Path(arg).is_file():
            raise CityError(f"no such file: {arg}")
    if is_osm_file(arg):
        cfg = CityConfig(name=osm_city_name(arg), source="osm", osm_file=str(Path(arg).resolve()))
    elif arg.lower().endswith((".yaml", ".yml")):
        try:
            node = OmegaConf.merge(OmegaConf.structured(CityConfig), OmegaConf.load(arg))
            cfg = OmegaConf.to_object(node)
        except (OmegaConfBaseException, ValueError) as err:
            raise CityError(f"city file {arg}: {str(err).splitlines()[0]}") from None
    else:
        if arg not in builtin_names() and arg != DEFAULT_CITY:
            raise CityError(
                f"unknown city {arg!r}: give a built-in city ({', '.join(builtin_names())}), "
                "an OpenStreetMap file (.osm, .osm.bz2) or a city YAML"
            )
        cfg = city_config_of(arg)
    if altitude is not None:
        cfg.altitude = altitude
    if n_stations is not None:
        cfg.n_stations = n_stations
    return cfg


def _osm_name(osm_file) -> str:
    """``${osm_name:${.osm_file}}`` in ``conf/city/osm.yaml``: the city's name from its file."""
    if osm_file in (None, "", "???"):
        return "osm_city"
    return osm_city_name(osm_file)


# conf/city/osm.yaml names the city after its file before the run folder is named
OmegaConf.register_new_resolver("osm_name", _osm_name, replace=True)


def as_area(a) -> Optional[Area]:
    """An :class:`Area` from a config's area (a dataclass, a dict from YAML, or None)."""
    if a is None or isinstance(a, Area):
        return a
    return Area(**dict(a))
