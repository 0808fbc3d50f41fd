"""City features (docs/method.md §4.1), measured from a height raster, never typed in for a city with geometry."""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

FEATURE_NAMES = ("area_m2", "coverage", "mean_height", "max_height", "n_stations", "uav_altitude")


@dataclass(frozen=True)
class CityFeatures:
    area_m2: float  # map (window) area
    coverage: float  # share of grid cells that lie on a building, in [0, 1]
    mean_height: float  # mean building height above ground over building cells (area-weighted), m
    max_height: float  # tallest building above ground, m
    n_stations: int
    uav_altitude: float  # m

    def as_dict(self) -> dict:
        return asdict(self)

    def as_vector(self) -> np.ndarray:
        return np.array([getattr(self, k) for k in FEATURE_NAMES], dtype=np.float64)

    @classmethod
    def from_dict(cls, d: dict) -> "CityFeatures":
        return cls(**{k: (int(d[k]) if k == "n_stations" else float(d[k])) for k in FEATURE_NAMES})


def measure_features(
    heights: np.ndarray, cell_size: float, n_stations: int, uav_altitude: float, min_height: float = 0.5
) -> CityFeatures:
    """Features of a height raster (building height above ground per cell, 0 on streets).

    A cell counts as building when its height exceeds ``min_height`` (kerbs, noise of a mesh).
    """
    heights = np.asarray(heights, dtype=np.float64)
    on_building = heights > min_height
    n_cells = heights.size
    covered = heights[on_building]
    return CityFeatures(
        area_m2=float(n_cells * cell_size**2),
        coverage=float(on_building.mean()) if n_cells else 0.0,
        mean_height=float(covered.mean()) if covered.size else 0.0,
        max_height=float(covered.max()) if covered.size else 0.0,
        n_stations=int(n_stations),
        uav_altitude=float(uav_altitude),
    )
