"""City geometry on the ground plane: areas, the map window, building footprints, height rasters.

Conventions shared with :class:`~uav_tl.radio.RadioMap`: metres, +x east, +y north; a raster is
indexed ``[iy, ix]`` and cell ``(iy, ix)`` covers ``[x0 + ix*c, x0 + (ix+1)*c) x [y0 + iy*c, ...)``
for the window's south-west corner ``(x0, y0)`` and cell size ``c``. A cell belongs to a building
when its centre lies inside the footprint (rasterisation by cell centres, the same sampling as one
vertical ray cast per cell into a mesh).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


class GeometryError(ValueError):
    """City geometry (a footprint, a window, a mesh) is malformed."""


@dataclass
class Area:
    """An axis-aligned rectangle: centre (x, y) and size (width, height), metres."""

    cx: float
    cy: float
    width: float
    height: float

    @property
    def lo(self) -> np.ndarray:
        return np.array([self.cx - self.width / 2, self.cy - self.height / 2])

    @property
    def hi(self) -> np.ndarray:
        return np.array([self.cx + self.width / 2, self.cy + self.height / 2])

    def check_within(self, name: str, extent: tuple[float, float, float, float]) -> None:
        x_min, x_max, y_min, y_max = extent
        (lx, ly), (hx, hy) = self.lo, self.hi
        if lx < x_min or ly < y_min or hx > x_max or hy > y_max:
            raise ValueError(
                f"{name} [{lx:g}, {hx:g}] x [{ly:g}, {hy:g}] m lies outside the map "
                f"[{x_min:g}, {x_max:g}] x [{y_min:g}, {y_max:g}] m"
            )

    def sample(self, rng: np.random.Generator, n: int) -> np.ndarray:
        return rng.uniform(self.lo, self.hi, size=(n, 2))

    def sample_cell_centres(self, rng: np.random.Generator, n: int, origin, cell: float) -> np.ndarray:
        """Uniform positions snapped to the centres of grid cells inside the area."""
        origin = np.asarray(origin, dtype=np.float64)
        lo = np.ceil((self.lo - origin) / cell - 0.5)
        hi = np.floor((self.hi - origin) / cell - 0.5)
        idx = rng.integers(lo, hi + 1, size=(n, 2))
        return origin + (idx + 0.5) * cell


@dataclass(frozen=True)
class Window:
    """The operating area of a city: south-west corner (x0, y0) and size, metres, on a cell grid."""

    x0: float
    y0: float
    width: float
    height: float
    cell_size: float = 5.0

    def __post_init__(self) -> None:
        if not (self.width > 0 and self.height > 0 and self.cell_size > 0):
            raise GeometryError(f"window: width, height and cell_size must be positive, got {self}")

    @property
    def shape(self) -> tuple[int, int]:
        """(ny, nx) cells."""
        return int(round(self.height / self.cell_size)), int(round(self.width / self.cell_size))

    @property
    def extent(self) -> tuple[float, float, float, float]:
        """(x_min, x_max, y_min, y_max)."""
        return (self.x0, self.x0 + self.width, self.y0, self.y0 + self.height)

    @property
    def area_m2(self) -> float:
        ny, nx = self.shape
        return nx * ny * self.cell_size**2

    @property
    def center(self) -> tuple[float, float]:
        return (self.x0 + self.width / 2, self.y0 + self.height / 2)

    def cell_centers(self) -> tuple[np.ndarray, np.ndarray]:
        """(xs [nx], ys [ny]) of the cell centres."""
        ny, nx = self.shape
        return self.x0 + (np.arange(nx) + 0.5) * self.cell_size, self.y0 + (np.arange(ny) + 0.5) * self.cell_size

    def contains(self, xy: np.ndarray) -> np.ndarray:
        xy = np.asarray(xy, dtype=float).reshape(-1, 2)
        x_min, x_max, y_min, y_max = self.extent
        return (xy[:, 0] >= x_min) & (xy[:, 0] <= x_max) & (xy[:, 1] >= y_min) & (xy[:, 1] <= y_max)


@dataclass
class Building:
    """A prism: a simple polygon footprint (exterior ring, [P, 2] metres, not closed) extruded
    from the ground at ``base`` to ``base + height``."""

    footprint: np.ndarray
    height: float
    base: float = 0.0

    def __post_init__(self) -> None:
        self.footprint = np.asarray(self.footprint, dtype=np.float64)
        fp = self.footprint
        if fp.ndim != 2 or fp.shape[1] != 2 or len(fp) < 3:
            raise GeometryError(f"building footprint must be a polygon of >= 3 (x, y) vertices, got shape {fp.shape}")
        if len(fp) > 3 and np.allclose(fp[0], fp[-1]):
            self.footprint = fp = fp[:-1]
        if not np.isfinite(fp).all():
            raise GeometryError("building footprint has NaN or inf vertices")
        if abs(polygon_area(fp)) <= 1e-9:
            raise GeometryError("building footprint has zero area (not a polygon)")
        if not (np.isfinite(self.height) and self.height > 0):
            raise GeometryError(f"building height must be a positive number of metres, got {self.height}")

    @property
    def area_m2(self) -> float:
        return abs(polygon_area(self.footprint))


def polygon_area(ring: np.ndarray) -> float:
    """Signed area of a polygon ring (shoelace; positive when counter-clockwise)."""
    x, y = ring[:, 0], ring[:, 1]
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)))


def points_in_polygon(ring: np.ndarray, px: np.ndarray, py: np.ndarray) -> np.ndarray:
    """Even-odd point-in-polygon test, vectorised over points (and looped over the P edges)."""
    inside = np.zeros(np.broadcast(px, py).shape, dtype=bool)
    xj, yj = ring[-1]
    for xi, yi in ring:
        crosses = (yi > py) != (yj > py)
        with np.errstate(divide="ignore", invalid="ignore"):
            x_cross = (xj - xi) * (py - yi) / (yj - yi) + xi
        inside ^= crosses & (px < x_cross)
        xj, yj = xi, yi
    return inside


def rasterise(buildings: list[Building], window: Window) -> tuple[np.ndarray, np.ndarray]:
    """Height raster of the buildings: (height above ground [ny, nx], base elevation [ny, nx]).

    Cells whose centre lies in several footprints take the tallest building.
    """
    ny, nx = window.shape
    xs, ys = window.cell_centers()
    top = np.zeros((ny, nx))
    height = np.zeros((ny, nx))
    base = np.zeros((ny, nx))
    c = window.cell_size
    for b in buildings:
        (bx0, by0), (bx1, by1) = b.footprint.min(0), b.footprint.max(0)
        ix0 = max(int(np.floor((bx0 - window.x0) / c - 0.5)), 0)
        ix1 = min(int(np.ceil((bx1 - window.x0) / c + 0.5)), nx)
        iy0 = max(int(np.floor((by0 - window.y0) / c - 0.5)), 0)
        iy1 = min(int(np.ceil((by1 - window.y0) / c + 0.5)), ny)
        if ix0 >= ix1 or iy0 >= iy1:
            continue
        gx, gy = np.meshgrid(xs[ix0:ix1], ys[iy0:iy1])
        inside = points_in_polygon(b.footprint, gx, gy)
        sub_top = top[iy0:iy1, ix0:ix1]
        taller = inside & (b.base + b.height > sub_top)
        sub_top[taller] = b.base + b.height
        height[iy0:iy1, ix0:ix1][taller] = b.height
        base[iy0:iy1, ix0:ix1][taller] = b.base
    return height, base
