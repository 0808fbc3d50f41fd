"""`City`: the geometry, stations and operating window that a radio map is computed for.

A city is built by one of the sources in :mod:`uav_tl.cities` (procedural twins, OSM files,
Sionna RT's real-city scenes) and always carries a height raster on its window's grid, from
which its features are measured (:func:`~uav_tl.cities.features.measure_features`).
"""

from __future__ import annotations

import hashlib
import json
import os
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Optional

import numpy as np

from uav_tl.cities.features import CityFeatures, measure_features
from uav_tl.cities.geometry import Area, Building, Window
from uav_tl.names import name_error
from uav_tl.npzfile import read_npz, write_npz

ALTITUDE_RANGE = (40.0, 200.0)  # the paper's UAV altitudes, m (docs/method.md §1.2)
LAUNCH_SIZE, TARGET_SIZE = 200.0, 400.0  # sides of the launch and target squares, m (docs/method.md §1.3)
CITY_FORMAT_VERSION = 1


class CityError(ValueError):
    """A city is malformed or cannot be built."""


@dataclass
class City:
    name: str
    source: str  # "procedural", "osm", "sionna", ...
    window: Window
    altitude: float  # UAV altitude, metres above ground
    stations: np.ndarray  # [K, 3] (x, y, z) metres; z = ground + antenna height
    heights: np.ndarray  # [ny, nx] building height above ground per cell (0: street)
    ground: Optional[np.ndarray] = None  # [ny, nx] ground elevation (terrain); None: flat at 0
    buildings: list[Building] = field(default_factory=list)  # footprints, where the source has them
    scene: Optional[str] = None  # a mesh the ray tracer loads instead of extruding footprints
    launch_area: Optional[Area] = None
    target_area: Optional[Area] = None
    tx_power_dbm: float = 30.0
    antenna_height: float = 25.0
    meta: dict = field(default_factory=dict)  # how the city was made (seed, targets, file, ...)

    def __post_init__(self) -> None:
        self.stations = np.asarray(self.stations, dtype=np.float64).reshape(-1, 3)
        self.heights = np.asarray(self.heights, dtype=np.float64)
        if self.ground is not None:
            self.ground = np.asarray(self.ground, dtype=np.float64)
        if self.launch_area is None or self.target_area is None:
            launch, target = default_areas(self.window)
            self.launch_area = self.launch_area or launch
            self.target_area = self.target_area or target
        self.validate()

    def validate(self) -> None:
        def bad(why: str) -> CityError:
            return CityError(f"city {self.name!r}: {why}")

        if why := name_error("city name", self.name):  # it names the city's cache files and library entries
            raise CityError(why)

        lo, hi = ALTITUDE_RANGE
        if not (lo <= self.altitude <= hi):
            raise bad(f"UAV altitude {self.altitude:g} m is outside [{lo:g}, {hi:g}] m")
        if self.heights.shape != self.window.shape:
            raise bad(f"height raster has shape {self.heights.shape}, the window's grid is {self.window.shape}")
        if not np.isfinite(self.heights).all():
            raise bad("height raster contains NaN or inf")
        if self.ground is not None and self.ground.shape != self.window.shape:
            raise bad(f"ground raster has shape {self.ground.shape}, the window's grid is {self.window.shape}")
        if not (self.heights > 0.5).any():
            raise bad(f"the window {self.window.extent} holds no buildings")
        if len(self.stations) == 0:
            raise bad("has no stations")
        outside = ~self.window.contains(self.stations[:, :2])
        if outside.any():
            k = int(np.flatnonzero(outside)[0])
            x, y = self.stations[k, :2]
            x0, x1, y0, y1 = self.window.extent
            raise bad(f"station {k} at ({x:g}, {y:g}) m lies outside the map [{x0:g}, {x1:g}] x [{y0:g}, {y1:g}] m")
        try:
            self.launch_area.check_within("launch area", self.window.extent)
            self.target_area.check_within("target area", self.window.extent)
        except ValueError as err:
            raise bad(str(err)) from None

    # features ---------------------------------------------------------------------------
    def features(self) -> CityFeatures:
        return measure_features(self.heights, self.window.cell_size, len(self.stations), self.altitude)

    @property
    def ground_or_zero(self) -> np.ndarray:
        return self.ground if self.ground is not None else np.zeros(self.window.shape)

    def fingerprint(self) -> str:
        """Hash of everything about the city that a radio map depends on."""
        h = hashlib.sha256()
        h.update(
            json.dumps(
                {
                    "window": asdict(self.window),
                    "altitude": self.altitude,
                    "scene": self.scene,
                    "tx_power_dbm": self.tx_power_dbm,
                },
                sort_keys=True,
            ).encode()
        )
        for arr in (self.stations, self.heights, self.ground_or_zero):
            h.update(np.ascontiguousarray(arr, dtype=np.float64).tobytes())
        for b in self.buildings:
            h.update(np.ascontiguousarray(b.footprint).tobytes())
            h.update(np.array([b.height, b.base]).tobytes())
        return h.hexdigest()

    # persistence (for cities measured from a mesh, e.g. Sionna's scenes) ------------------
    def save(self, path: str | os.PathLike) -> Path:
        meta = {
            "name": self.name,
            "source": self.source,
            "window": asdict(self.window),
            "altitude": self.altitude,
            "scene": self.scene,
            "launch_area": asdict(self.launch_area),
            "target_area": asdict(self.target_area),
            "tx_power_dbm": self.tx_power_dbm,
            "antenna_height": self.antenna_height,
            "meta": self.meta,
        }
        arrays = {"stations": self.stations, "heights": self.heights.astype(np.float32)}
        if self.ground is not None:
            arrays["ground"] = self.ground.astype(np.float32)
        if self.buildings:
            arrays["footprints"] = np.array(
                json.dumps([[b.footprint.tolist(), b.height, b.base] for b in self.buildings])
            )
        return write_npz(path, meta, CITY_FORMAT_VERSION, **arrays)

    @classmethod
    def load(cls, path: str | os.PathLike) -> "City":
        arrays, meta = read_npz(path, "city", CITY_FORMAT_VERSION, CityError)
        buildings = []
        if "footprints" in arrays:
            buildings = [Building(np.array(fp), h, b) for fp, h, b in json.loads(str(arrays["footprints"]))]
        return cls(
            name=meta["name"],
            source=meta["source"],
            window=Window(**meta["window"]),
            altitude=meta["altitude"],
            stations=arrays["stations"],
            heights=arrays["heights"],
            ground=arrays.get("ground"),
            buildings=buildings,
            scene=meta["scene"],
            launch_area=Area(**meta["launch_area"]),
            target_area=Area(**meta["target_area"]),
            tx_power_dbm=meta["tx_power_dbm"],
            antenna_height=meta["antenna_height"],
            meta=meta["meta"],
        )


def default_areas(window: Window) -> tuple[Area, Area]:
    """The paper's launch (200 m square, south-west) and target (400 m square, north-east) areas.

    On the paper's 960 m x 630 m map they are centred at (150, 150) and (700, 380) m: 50 m from
    the west and south edges, 60 m from the east and 50 m from the north. A window too small to
    hold both squares apart with these margins (narrower than 710 m or lower than 500 m) scales
    squares and margins by one factor s = min((w - 110) / 600, (h - 100) / 400), so the areas keep
    their shape and never overlap.
    """
    x0, y0, w, h = window.x0, window.y0, window.width, window.height
    s = min(1.0, (w - 110.0) / (LAUNCH_SIZE + TARGET_SIZE), (h - 100.0) / TARGET_SIZE)
    if s <= 0.05:
        s = min(w / (LAUNCH_SIZE + TARGET_SIZE + 110.0), h / (TARGET_SIZE + 100.0))  # tiny windows: margins shrink too
        m = s
    else:
        m = 1.0
    launch = LAUNCH_SIZE * s
    target = TARGET_SIZE * s
    return (
        Area(x0 + 50.0 * m + launch / 2, y0 + 50.0 * m + launch / 2, launch, launch),
        Area(x0 + w - 60.0 * m - target / 2, y0 + h - 50.0 * m - target / 2, target, target),
    )


PAPER_TRIP_M = float(np.hypot(700.0 - 150.0, 380.0 - 150.0))  # default_areas' centres on the paper's map


def seeded_areas(
    window: Window,
    seed: int,
    margin_m: float = 20.0,
    min_reach: float = 0.7,
    min_trip: float = 0.5,
    heading_deg: Optional[float] = None,
    max_trip_m: float = PAPER_TRIP_M,
) -> tuple[Area, Area]:
    """Launch and target areas drawn from ``seed``: where the UAV starts and which way it flies.

    The squares have the paper's sizes (200 m and 400 m, scaled down together on small windows as
    in :func:`default_areas`) and lie ``margin_m`` inside the window. The heading from the launch
    square's centre to the target square's is ``heading_deg`` (degrees from east, anticlockwise;
    turned to the nearest direction allowed below where the map does not allow it), or drawn first,
    uniform over the directions along which
    the window allows a trip at least ``min_trip`` as long as along the best one and long enough for
    the squares not to overlap along it (their centres half their widths' sum apart: on the
    paper's 960 m x 630 m map, up to 75 degrees from east-west); the launch centre is then uniform
    over the places from which a trip along that heading can reach at least ``min_reach`` of the
    longest such trip the window allows (and the squares' separation), and the target centre
    uniform along the heading over that stretch, no farther than ``max_trip_m`` (the paper's trip,
    about 600 m: on the largest maps a longer one leaves some pairs' cheapest routes longer than an
    episode's 100 steps). Cities thus differ in where the UAV starts and in which way it
    flies, north-south as often as east-west, while trips stay as long as the heading allows, so
    that no fixed heading ("fly north-east") is a policy that transfers.
    """
    launch0, target0 = default_areas(window)
    launch_w, target_w = launch0.width, target0.width
    rng = np.random.default_rng(seed)
    x0, x1, y0, y1 = window.extent

    def box(size: float) -> tuple[np.ndarray, np.ndarray]:
        lo = np.array([x0, y0]) + margin_m + size / 2.0
        hi = np.array([x1, y1]) - margin_m - size / 2.0
        mid = (lo + hi) / 2.0
        return np.minimum(lo, mid), np.maximum(hi, mid)

    (llo, lhi), (tlo, thi) = box(launch_w), box(target_w)
    grid = np.stack(np.meshgrid(*(np.linspace(llo[k], lhi[k], 41) for k in (0, 1))), -1).reshape(-1, 2)

    def longest(theta: float) -> float:
        return float(_reach(grid, np.array([np.cos(theta), np.sin(theta)]), tlo, thi)[1].max())

    longest_any = max(longest(t) for t in np.linspace(-np.pi, np.pi, 72, endpoint=False))
    apart = (launch_w + target_w) / 2.0  # centres this far apart: the squares do not overlap along the trip
    shortest = min(max(min_trip * longest_any, apart), longest_any)
    if heading_deg is None:
        for _ in range(1000):  # a heading along which the map allows a trip of at least `shortest`
            theta = rng.uniform(-np.pi, np.pi)
            far = longest(theta)
            if far >= shortest:
                break
    else:  # the heading given, or the nearest one along which the map allows that trip
        turns = np.radians(heading_deg) + np.radians(np.arange(0.0, 180.5, 0.5))[:, None] * [1.0, -1.0]
        theta = next(float(t) for t in turns.ravel() if longest(t) >= shortest)
        far = longest(theta)
    far = min(far, max_trip_m)
    shortest = max(min_reach * far, min(apart, far))
    u = np.array([np.cos(theta), np.sin(theta)])
    for _ in range(10_000):
        lc = rng.uniform(llo, lhi)
        s_in, s_out = _reach(lc[None], u, tlo, thi)
        if s_out[0] >= shortest:
            tc = lc + rng.uniform(max(s_in[0], shortest), min(s_out[0], max_trip_m)) * u
            break
    else:  # a window too small for any trip along it: the farthest target corner
        lc = (llo + lhi) / 2.0
        corners = np.array([[cx, cy] for cx in (tlo[0], thi[0]) for cy in (tlo[1], thi[1])])
        tc = corners[int(np.hypot(*(corners - lc).T).argmax())]
    tc = np.clip(tc, tlo, thi)
    return (Area(float(lc[0]), float(lc[1]), launch_w, launch_w), Area(float(tc[0]), float(tc[1]), target_w, target_w))


def _reach(starts: np.ndarray, u: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """For rays ``starts + s u`` (s >= 0): the stretch [s_in, s_out] of s inside the box [lo, hi]
    (s_out < s_in, or -inf, where a ray misses it)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        a, b = (lo - starts) / u, (hi - starts) / u
    flat = np.isclose(u, 0.0)
    inside = (starts >= lo) & (starts <= hi)
    enter = np.where(flat, np.where(inside, -np.inf, np.inf), np.minimum(a, b)).max(-1)
    leave = np.where(flat, np.where(inside, np.inf, -np.inf), np.maximum(a, b)).min(-1)
    enter = np.maximum(enter, 0.0)
    return enter, np.where(leave >= enter, leave, -np.inf)


def place_stations(
    heights: np.ndarray,
    window: Window,
    n: int,
    seed: int = 0,
    antenna_height: float = 25.0,
    ground: Optional[np.ndarray] = None,
    margin_m: float = 50.0,
) -> np.ndarray:
    """Deterministic street-level station sites spread over the map.

    Candidates are street cells (no building) at least ``margin_m`` from the window's edge;
    the first site is a seeded random candidate, each next one the candidate farthest from the
    sites chosen so far (farthest-point sampling), so sites spread evenly and never coincide.
    Returns [n, 3] with z = ground + antenna height.
    """
    if n < 1:
        raise CityError(f"need at least one station, got {n}")
    xs, ys = window.cell_centers()
    gx, gy = np.meshgrid(xs, ys)
    x0, x1, y0, y1 = window.extent
    street = (
        (heights <= 0.5) & (gx >= x0 + margin_m) & (gx <= x1 - margin_m) & (gy >= y0 + margin_m) & (gy <= y1 - margin_m)
    )
    idx = np.flatnonzero(street)
    if len(idx) < n:
        raise CityError(f"only {len(idx)} street cells away from the edge; cannot place {n} stations")
    rng = np.random.default_rng(seed)
    pts = np.stack([gx.ravel()[idx], gy.ravel()[idx]], 1)
    chosen = [int(rng.integers(len(idx)))]
    dist = np.linalg.norm(pts - pts[chosen[0]], axis=1)
    for _ in range(n - 1):
        nxt = int(np.argmax(dist))
        chosen.append(nxt)
        dist = np.minimum(dist, np.linalg.norm(pts - pts[nxt], axis=1))
    g = (ground if ground is not None else np.zeros_like(heights)).ravel()[idx[chosen]]
    return np.column_stack([pts[chosen], g + antenna_height])
