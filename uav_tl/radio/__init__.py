"""Radio maps: per-transmitter path gain (ray traced or analytic) from the sites' antennas, SINR and outage
probability at the UAV altitude."""

from uav_tl.radio.antenna import AntennaConfig, AntennaPlan
from uav_tl.radio.builder import (
    CHANNELS,
    CacheWarning,
    CityMap,
    FallbackWarning,
    GainMapCache,
    RadioConfig,
    city_map_for,
    city_radio_map,
    gain_map_for,
    radio_map_from_gain,
)
from uav_tl.radio.gain_map import GainMap
from uav_tl.radio.link import noise_power_dbm, outage_probability, serving_sinr_db
from uav_tl.radio.procedural import procedural_radio_map
from uav_tl.radio.radio_map import FORMAT_VERSION, Provenance, RadioMap, RadioMapError

__all__ = [
    "AntennaConfig",
    "AntennaPlan",
    "CHANNELS",
    "CacheWarning",
    "CityMap",
    "FORMAT_VERSION",
    "FallbackWarning",
    "GainMap",
    "GainMapCache",
    "Provenance",
    "RadioConfig",
    "RadioMap",
    "RadioMapError",
    "city_map_for",
    "city_radio_map",
    "gain_map_for",
    "noise_power_dbm",
    "outage_probability",
    "procedural_radio_map",
    "radio_map_from_gain",
    "serving_sinr_db",
]
