"""Radio maps: per-transmitter path gain (ray traced or analytic) from the sites' antennas, SINR and outage
probability at the UAV altitude.

Names load on first use (:mod:`uav_tl.lazy`): the typed config (:mod:`uav_tl.radio.config`) is
read without SciPy or the ray tracer."""

from uav_tl.lazy import lazy_exports

__getattr__, __dir__, __all__ = lazy_exports(
    __name__,
    {
        "uav_tl.radio.antenna": ["AntennaPlan"],
        "uav_tl.radio.builder": [
            "CacheWarning",
            "CityMap",
            "FallbackWarning",
            "GainMapCache",
            "city_map_for",
            "city_maps_for",
            "city_radio_map",
            "gain_map_for",
            "prior_map",
            "radio_map_from_gain",
        ],
        "uav_tl.radio.config": ["CHANNELS", "PRIORS", "AntennaConfig", "RadioConfig"],
        "uav_tl.radio.twin": ["twin_report"],
        "uav_tl.radio.gain_map": ["GainMap"],
        "uav_tl.radio.link": ["noise_power_dbm", "outage_probability", "serving_sinr_db"],
        "uav_tl.radio.procedural": ["procedural_radio_map"],
        "uav_tl.radio.radio_map": ["FORMAT_VERSION", "Provenance", "RadioMap", "RadioMapError"],
    },
)
