"""Procedural cities generated to match target features (docs/method.md §4.1, §7.1).

A street grid splits the window into blocks, blocks into lots and lots hold one rectangular
building each, all on the 5 m cell grid so that rasterisation is exact. Footprints are sized so
the measured coverage hits its target; heights follow a seeded lognormal, one building is raised
to the maximum height and the rest are scaled so the area-weighted mean height is met.

The paper's cities (:data:`PAPER_CITIES`, docs/method.md §7.1) are built as *statistical twins*: they
match the paper's table of features (area, coverage, mean and max height, stations, UAV altitude),
not the real geometry of Birmingham, York, ... whose ray-traced maps are not public.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from uav_tl.cities.city import City, CityError, place_stations
from uav_tl.cities.features import CityFeatures
from uav_tl.cities.geometry import Building, Window, rasterise

MAX_COVERAGE = 0.9
AREA_TOLERANCE = 0.02
LOT_CELLS = (4, 10)  # lot side, cells (20 m .. 50 m at 5 m)
BLOCK_M = (80.0, 500.0)  # smallest and largest nominal block side, metres
LOGNORMAL_SIGMA = 0.6


def _features(area, coverage, mean_h, max_h, n, alt) -> CityFeatures:
    return CityFeatures(float(area), coverage / 100.0, float(mean_h), float(max_h), int(n), float(alt))


PAPER_CITIES: dict[str, CityFeatures] = {  # the paper's feature table (docs/method.md §7.1)
    "birmingham": _features(769034.69, 59.25, 22.61, 91.17, 4, 100),
    "manchester": _features(1032888.38, 58.83, 15.81, 96.44, 5, 100),
    "york": _features(629907.38, 49.18, 9.82, 22.42, 8, 50),
    "beijing": _features(558407.31, 47.15, 10.38, 23.09, 3, 40),
    "london": _features(1290853.62, 70.94, 23.77, 292.94, 10, 200),
    "rosslyn": _features(305200.00, 68.70, 31.20, 123.40, 3, 140),
    "ottawa": _features(604800.00, 71.70, 15.30, 52.00, 4, 70),
}

# Where a twin departs from the paper's table, and why. London's UAV flies at 70 m, not 200 m:
# with its 10 sites (30 sectors) on 1.3 km2, the ray-traced map is in outage almost everywhere at
# 200 m and on 80 % of the cells at 100 m, where a detour gains little (map gap 1.11 < 1.15), so
# there is hardly a route to optimise (docs/task.md).
TWIN_ALTITUDES = {"london": 70.0}


def twin_targets(name: str) -> CityFeatures:
    """The features a built-in twin is generated to: the paper's table with :data:`TWIN_ALTITUDES`."""
    key = name.lower()
    if key not in PAPER_CITIES:
        raise CityError(f"unknown paper city {name!r}; known: {', '.join(PAPER_CITIES)}")
    t = PAPER_CITIES[key]
    return dataclasses.replace(t, uav_altitude=TWIN_ALTITUDES.get(key, t.uav_altitude))


def _check_targets(t: CityFeatures) -> None:
    if not 0 < t.coverage <= MAX_COVERAGE:
        raise CityError(
            f"coverage {t.coverage:g} is unreachable: it must lie in (0, {MAX_COVERAGE:g}] (streets need room)"
        )
    if t.mean_height < 2.0:
        raise CityError(f"mean height {t.mean_height:g} m is unreachable: it must be at least 2 m")
    if t.max_height < t.mean_height:
        raise CityError(f"max height {t.max_height:g} m is below the mean height {t.mean_height:g} m")
    if t.area_m2 <= 0 or t.n_stations < 1:
        raise CityError(f"area {t.area_m2:g} m^2 and station count {t.n_stations} must be positive")


def _window(area_m2: float, aspect: float, cell: float) -> tuple[Window, float]:
    """A window of about ``area_m2`` on whole cells; returns it and its relative area error."""
    ny0 = round(np.sqrt(area_m2 / aspect) / cell)
    shapes = [(ny, max(1, round(area_m2 / (cell**2 * ny)))) for ny in range(max(1, ny0 - 2), ny0 + 3)]
    ny, nx = min(shapes, key=lambda s: abs(s[0] * s[1] * cell**2 - area_m2))  # aspect within a few cells
    window = Window(0.0, 0.0, nx * cell, ny * cell, cell)
    err = window.area_m2 / area_m2 - 1.0
    if abs(err) > AREA_TOLERANCE:
        raise CityError(
            f"area {area_m2:g} m^2 rounds to {window.area_m2:g} m^2 on {cell:g} m cells (off by {err:+.1%})"
        )
    return window, err


def _split(length: int, lo: int, hi: int, rng: np.random.Generator) -> list[int]:
    """Cut ``length`` cells into segments of lo..hi cells (one shorter segment if it is short)."""
    parts = []
    while length > hi:
        take = int(rng.integers(lo, hi + 1))
        take = length - lo if length - take < lo else take
        parts.append(take)
        length -= take
    return parts + [length] if length > 0 else parts


def _street_grid(n: int, block: int, street: int, rng: np.random.Generator) -> list[tuple[int, int]]:
    """Blocks (start, length) along one axis of ``n`` cells, separated by streets of ``street`` cells."""
    spans, pos = [], -int(rng.integers(0, block))  # random phase: the first block is cut by the edge
    while pos < n:
        length = int(round(block * rng.uniform(0.8, 1.2)))
        lo, hi = max(pos, 0), min(pos + length, n)
        if hi > lo:
            spans.append((lo, hi - lo))
        pos += length + street
    return spans


def _lots(window: Window, block: int, street: int, rng: np.random.Generator) -> np.ndarray:
    """Lots as [L, 4] int cells (ix, iy, w, h): blocks of the street grid cut into lots."""
    ny, nx = window.shape
    rows = []
    for bx, bw in _street_grid(nx, block, street, rng):
        for by, bh in _street_grid(ny, block, street, rng):
            xs = np.cumsum([0] + _split(bw, *LOT_CELLS, rng))
            ys = np.cumsum([0] + _split(bh, *LOT_CELLS, rng))
            gx, gy = np.meshgrid(xs[:-1], ys[:-1])
            gw, gh = np.meshgrid(np.diff(xs), np.diff(ys))
            rows.append(np.column_stack([bx + gx.ravel(), by + gy.ravel(), gw.ravel(), gh.ravel()]))
    return np.concatenate(rows).astype(np.int64)


def _footprints(lots: np.ndarray, target_cells: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Footprint sizes (w, h) per lot with sum(w*h) as close to ``target_cells`` as whole cells allow."""
    lw, lh = lots[:, 2], lots[:, 3]
    gx, gy = rng.uniform(0.75, 1.0, len(lots)), rng.uniform(0.75, 1.0, len(lots))

    def sizes(r: float) -> tuple[np.ndarray, np.ndarray]:
        return np.minimum(lw, np.round(lw * r * gx)).astype(np.int64), np.minimum(lh, np.round(lh * r * gy)).astype(
            np.int64
        )

    lo, hi = 0.0, 1.0 / 0.75
    if (lw * lh).sum() < target_cells:
        raise CityError(
            f"the street grid leaves {(lw * lh).sum()} lot cells, fewer than the {target_cells} the coverage needs"
        )
    for _ in range(50):  # bisection on the fill ratio; keep `lo` at or below the target
        mid = 0.5 * (lo + hi)
        w, h = sizes(mid)
        lo, hi = (mid, hi) if (w * h).sum() <= target_cells else (lo, mid)
    w, h = sizes(lo)
    deficit = target_cells - int((w * h).sum())
    while deficit > 0:  # grow single buildings by one row or column of cells
        add_w = np.where((w < lw) & (h > 0) & (h <= deficit), h, 0)
        add_h = np.where((h < lh) & (w > 0) & (w <= deficit), w, 0)
        if max(add_w.max(), add_h.max()) == 0:
            break
        if add_w.max() >= add_h.max():
            i = int(np.argmax(add_w))
            w[i] += 1
        else:
            i = int(np.argmax(add_h))
            h[i] += 1
        deficit = target_cells - int((w * h).sum())
    return w, h


def _heights(cells: np.ndarray, mean_h: float, max_h: float, rng: np.random.Generator) -> np.ndarray:
    """Per-building heights: one at ``max_h``, the rest lognormal, scaled and clipped so the
    cell-weighted mean equals ``mean_h``."""
    floor = min(3.0, mean_h / 2)
    total = cells.sum()
    fits = np.flatnonzero(cells * (max_h - floor) <= 0.5 * total * (mean_h - floor))
    if len(fits) == 0:
        raise CityError(
            f"max height {max_h:g} m with mean {mean_h:g} m cannot be met: even the smallest building is too big"
        )
    big = fits[cells[fits] >= np.median(cells[fits])]
    tallest = int(rng.choice(big))
    raw = rng.lognormal(0.0, LOGNORMAL_SIGMA, len(cells))

    def heights(scale: float) -> np.ndarray:
        h = np.clip(scale * raw, floor, max_h)
        h[tallest] = max_h
        return h

    lo, hi = 0.0, max_h / raw.min()
    if (cells * heights(hi)).sum() / total < mean_h:
        raise CityError(f"mean height {mean_h:g} m cannot be met with max {max_h:g} m in this layout")
    for _ in range(100):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if (cells * heights(mid)).sum() / total < mean_h else (lo, mid)
    return heights(0.5 * (lo + hi))


def procedural_city(
    name: str,
    targets: CityFeatures,
    seed: int = 0,
    cell_size: float = 5.0,
    aspect: float = 960 / 630,
    street_width_m: float = 15.0,
    antenna_height: float = 25.0,
    station_seed: int | None = None,
) -> City:
    """A procedural city whose measured features (``City.features()``) match ``targets``."""
    _check_targets(targets)
    rng = np.random.default_rng(seed)
    window, area_error = _window(targets.area_m2, aspect, cell_size)
    street = max(1, round(street_width_m / cell_size))
    # blocks big enough that buildings fill about 85 % of the lots (a full lot is allowed when needed)
    share = min(np.sqrt(targets.coverage / 0.85), 0.99)
    block_m = float(np.clip(street * cell_size * share / (1 - share), *BLOCK_M))
    block = round(block_m / cell_size)
    lots = _lots(window, block, street, rng)
    ny, nx = window.shape
    w, h = _footprints(lots, round(targets.coverage * nx * ny), rng)
    keep = (w > 0) & (h > 0)
    built, w, h = lots[keep], w[keep], h[keep]
    ix = built[:, 0] + (rng.random(len(built)) * (built[:, 2] - w + 1)).astype(np.int64)
    iy = built[:, 1] + (rng.random(len(built)) * (built[:, 3] - h + 1)).astype(np.int64)
    tops = _heights(w * h, targets.mean_height, targets.max_height, rng)
    c = cell_size
    buildings = [
        Building(np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], dtype=float) * c, float(t))
        for x0, y0, x1, y1, t in zip(ix, iy, ix + w, iy + h, tops)
    ]
    heights, _ = rasterise(buildings, window)
    in_lot = np.zeros(window.shape, dtype=bool)
    for x, y, lot_w, lot_h in lots:
        in_lot[y : y + lot_h, x : x + lot_w] = True
    siting = np.where(in_lot, np.maximum(heights, 1.0), heights)  # stations go on streets, not in yards
    stations = place_stations(
        siting,
        window,
        targets.n_stations,
        seed=seed if station_seed is None else station_seed,
        antenna_height=antenna_height,
    )
    layout = {
        "street_width_m": street * c,
        "block_m": block * c,
        "n_lots": len(lots),
        "n_buildings": len(buildings),
        "area_error": float(area_error),
    }
    return City(
        name=name,
        source="procedural",
        window=window,
        altitude=targets.uav_altitude,
        stations=stations,
        heights=heights,
        buildings=buildings,
        antenna_height=antenna_height,
        meta={"targets": targets.as_dict(), "seed": seed, "layout": layout},
    )


def twin_city(name: str, seed: int = 0) -> City:
    """The statistical twin of one of the paper's cities (docs/method.md §7.1), e.g. ``twin_city("york")``."""
    return procedural_city(name.lower(), twin_targets(name), seed=seed)


def synthetic_average(features: list[CityFeatures]) -> CityFeatures:
    """The neutral city for M_G (docs/method.md §4.4): mean area, coverage, heights and altitude; stations
    from the cities' pooled station density (all their stations over all their area) times the
    mean area (rounded, at least one). Pooling keeps one tiny city (kirchberg_osm: 3 stations on
    0.05 km2) from doubling the density of the average."""
    if not features:
        raise CityError("synthetic_average needs at least one city's features")
    mean = lambda key: float(np.mean([getattr(f, key) for f in features]))  # noqa: E731
    density = float(sum(f.n_stations for f in features) / sum(f.area_m2 for f in features))
    area = mean("area_m2")
    return CityFeatures(
        area,
        mean("coverage"),
        mean("mean_height"),
        mean("max_height"),
        max(1, int(round(density * area))),
        mean("uav_altitude"),
    )


def average_city(name: str, cities_features: list[CityFeatures], seed: int = 0) -> City:
    """A procedural city generated from :func:`synthetic_average` of ``cities_features``."""
    return procedural_city(name, synthetic_average(cities_features), seed=seed)
