"""Radio maps: per-cell SINR and outage probability at the UAV altitude."""

from uav_tl.radio.link import noise_power_dbm, outage_probability, serving_sinr_db
from uav_tl.radio.procedural import procedural_radio_map
from uav_tl.radio.radio_map import FORMAT_VERSION, Provenance, RadioMap, RadioMapError

__all__ = [
    "FORMAT_VERSION",
    "Provenance",
    "RadioMap",
    "RadioMapError",
    "noise_power_dbm",
    "outage_probability",
    "procedural_radio_map",
    "serving_sinr_db",
]
