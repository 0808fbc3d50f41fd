"""Cities: geometry, stations and operating windows, and the features measured from them.

Sources: procedural twins (:mod:`~uav_tl.cities.procedural`), OpenStreetMap files
(:mod:`~uav_tl.cities.osm`) and Sionna RT's real scenes (:mod:`~uav_tl.cities.sionna_scenes`,
which needs the ray tracer); :mod:`~uav_tl.cities.catalog` names the built-in ones.
"""

from uav_tl.cities.catalog import CityConfig, build_city, builtin_names, task_city_names
from uav_tl.cities.city import ALTITUDE_RANGE, City, CityError, default_areas, place_stations, seeded_areas
from uav_tl.cities.features import FEATURE_NAMES, CityFeatures, measure_features
from uav_tl.cities.geometry import Area, Building, GeometryError, Window, rasterise
from uav_tl.cities.osm import OsmError, osm_city, read_osm
from uav_tl.cities.procedural import PAPER_CITIES, average_city, procedural_city, synthetic_average, twin_city

__all__ = [
    "ALTITUDE_RANGE",
    "Area",
    "Building",
    "City",
    "CityConfig",
    "CityError",
    "CityFeatures",
    "FEATURE_NAMES",
    "GeometryError",
    "OsmError",
    "PAPER_CITIES",
    "Window",
    "average_city",
    "build_city",
    "builtin_names",
    "default_areas",
    "measure_features",
    "osm_city",
    "place_stations",
    "procedural_city",
    "rasterise",
    "read_osm",
    "seeded_areas",
    "synthetic_average",
    "task_city_names",
    "twin_city",
]
