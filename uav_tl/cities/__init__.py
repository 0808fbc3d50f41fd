"""Cities: geometry, stations and operating windows, and the features measured from them."""

from uav_tl.cities.city import ALTITUDE_RANGE, City, CityError, default_areas, place_stations
from uav_tl.cities.features import FEATURE_NAMES, CityFeatures, measure_features
from uav_tl.cities.geometry import Area, Building, GeometryError, Window, rasterise

__all__ = [
    "ALTITUDE_RANGE", "Area", "Building", "City", "CityError", "CityFeatures", "FEATURE_NAMES", "GeometryError",
    "Window", "default_areas", "measure_features", "place_stations", "rasterise",
]
