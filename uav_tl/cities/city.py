"""`CityConfig` and the radio map it stands for.

Sources: ``procedural`` (an outage map made in code, :mod:`uav_tl.radio.procedural`) and
``file`` (a saved :class:`~uav_tl.radio.RadioMap` ``.npz``).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Optional

from uav_tl.env.users import Area
from uav_tl.radio import RadioMap, procedural_radio_map

SOURCES = ("procedural", "file")


@dataclass
class CityConfig:
    name: str = "synthetic_a"
    source: str = "procedural"
    # procedural maps
    width_m: float = 960.0
    height_m: float = 630.0
    cell_size: float = 5.0
    altitude: float = 100.0
    n_stations: int = 4
    map_seed: int = 0
    frequency_hz: float = 450e6
    k_factor: float = 0.0  # 0: Rayleigh fading behind psi; > 0: Rician with this K
    # saved maps
    radio_map_file: Optional[str] = None
    launch_area: Area = field(default_factory=lambda: Area(150.0, 150.0, 200.0, 200.0))
    target_area: Area = field(default_factory=lambda: Area(700.0, 380.0, 400.0, 400.0))


def radio_map_for(city: CityConfig) -> RadioMap:
    if city.source == "procedural":
        return procedural_radio_map(
            width_m=city.width_m, height_m=city.height_m, cell_size=city.cell_size, altitude=city.altitude,
            n_stations=city.n_stations, seed=city.map_seed, frequency_hz=city.frequency_hz, k_factor=city.k_factor,
        )
    if city.source == "file":
        if not city.radio_map_file:
            raise ValueError(f"city {city.name!r}: source 'file' needs city.radio_map_file")
        return RadioMap.load(city.radio_map_file)
    raise ValueError(f"city {city.name!r}: unknown source {city.source!r}; choose one of {', '.join(SOURCES)}")
