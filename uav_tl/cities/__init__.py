"""Cities: where a radio map comes from, and where the launch and target areas lie."""

from uav_tl.cities.city import CityConfig, radio_map_for

__all__ = ["CityConfig", "radio_map_for"]
