"""Offline OpenStreetMap import: an ``.osm`` or ``.osm.bz2`` file -> building prisms -> a :class:`City`.

Read with the standard library's XML parser (no osmnx, no network). Buildings are closed ways
tagged ``building=*`` (any value but ``no``) and the outer rings of ``type=multipolygon``
relations tagged ``building=*`` (open member ways are joined end to end into rings). Not
modelled: inner rings (courtyards are filled), ``building:part`` ways and ``type=building``
relations (3D parts), and ``min_height`` (every building is extruded from the ground, base 0).
"""

from __future__ import annotations

import bz2
import math
import re
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from shapely.geometry import Polygon, box
from shapely.validation import explain_validity

from uav_tl.cities.city import ALTITUDE_RANGE, City, CityError, place_stations
from uav_tl.cities.geometry import Building, Window, polygon_area, rasterise

R_EARTH = 6371008.8  # mean Earth radius (IUGG), m
# the largest map an OSM file may set (5 km x 5 km; a 5 m grid of it is 1e6 cells): larger extents
# (a world-sized <bounds>, a stray node far away) are refused before any raster is allocated
MAX_MAP_AREA_M2 = 25e6
# an imported city's own settings, derived from its map unless given (osm_city): stations at the
# pooled density of the paper's seven cities (37 sites on 5.19 km2), at least 2 so that the UAV
# has a choice of serving station; the UAV 20 m above the tallest building, rounded up to 10 m,
# within the paper's altitudes
STATION_DENSITY_PER_KM2 = 37 / 5.190992
MIN_STATIONS = 2
ALTITUDE_CLEARANCE_M = 20.0
# `show` warns when an import lost more than this share of the file's buildings or footprint area
LOSS_WARNING_SHARE = 0.2
# no building is taller (the tallest, the Burj Khalifa, is 828 m): a height or building:levels tag
# that says more (height=3000000000, building:levels=1e9) is a tag error, ignored like an
# unreadable one (the next tag, else the default height), counted, and warned about by `show`
MAX_BUILDING_HEIGHT_M = 1000.0
_METRES = re.compile(r"^\s*(\d+(?:[.,]\d+)?)\s*(m|metres?|meters?)?\s*$", re.I)
_FEET = re.compile(r"""^\s*(\d+(?:[.,]\d+)?)\s*(?:'|ft|feet)\s*(?:(\d+(?:[.,]\d+)?)\s*(?:"|in))?\s*$""", re.I)


class OsmError(CityError):
    """An OSM file is unreadable, malformed, or holds no usable buildings."""


@dataclass
class OsmBuildings:
    """Buildings read from an OSM file, in local metres about ``origin_latlon``.

    The height counts are per building (footprint); a relation with two outer rings gives two.
    """

    buildings: list[Building]
    ids: list[str]  # "way/<id>" or "relation/<id>", one per building
    origin_latlon: tuple[float, float]  # (lat0, lon0) of the projection, degrees
    bounds: tuple[float, float, float, float]  # (x_min, x_max, y_min, y_max), m
    bounds_from: str = "<bounds>"  # where the bounds come from: the file's "<bounds>", else its "nodes"
    n_from_height_tag: int = 0
    n_from_levels: int = 0
    n_default_height: int = 0
    n_bad_height_tag: int = 0  # unparsable or too tall height tags; those buildings fell back to levels/default
    n_bad_levels_tag: int = 0  # building:levels tags that give no height (unparsable, 0, over the limit): default
    default_height_m: float = 9.0  # the height of a building without height or levels tags
    skipped: dict[str, int] = field(default_factory=dict)  # reason -> number of footprints

    @property
    def total_area_m2(self) -> float:
        return float(sum(b.area_m2 for b in self.buildings))

    def counts(self) -> dict:
        return {
            "n_buildings": len(self.buildings),
            "n_from_height_tag": self.n_from_height_tag,
            "n_from_levels": self.n_from_levels,
            "n_default_height": self.n_default_height,
            "n_bad_height_tag": self.n_bad_height_tag,
            "n_bad_levels_tag": self.n_bad_levels_tag,
            "default_height_m": self.default_height_m,
            "skipped": dict(self.skipped),
        }


def is_osm_file(path) -> bool:
    """Whether a path names an OpenStreetMap file (``.osm`` or ``.osm.bz2``) by its name."""
    return str(path).lower().endswith((".osm", ".osm.bz2"))


def osm_city_name(path) -> str:
    """A city's name from its file: ``west-oakland.osm.bz2`` -> ``west_oakland`` (lower case, runs
    of anything but letters and digits replaced by ``_``)."""
    stem = re.sub(r"\.osm(\.bz2)?$", "", Path(str(path)).name, flags=re.I)
    return re.sub(r"[^a-z0-9]+", "_", stem.lower()).strip("_") or "osm_city"


def derived_stations(window: Window) -> int:
    """Base stations for a map of this size: :data:`STATION_DENSITY_PER_KM2`, at least :data:`MIN_STATIONS`."""
    return max(MIN_STATIONS, int(round(STATION_DENSITY_PER_KM2 * window.width * window.height / 1e6)))


def derived_altitude(heights: np.ndarray) -> float:
    """The UAV's altitude over these buildings: :data:`ALTITUDE_CLEARANCE_M` above the tallest,
    rounded up to 10 m, within :data:`~uav_tl.cities.city.ALTITUDE_RANGE`."""
    lo, hi = ALTITUDE_RANGE
    tallest = float(np.max(heights)) if heights.size else 0.0
    return float(min(hi, max(lo, 10.0 * math.ceil((tallest + ALTITUDE_CLEARANCE_M) / 10.0))))


def project(lat, lon, origin_latlon: tuple[float, float]) -> tuple[np.ndarray, np.ndarray]:
    """Local equirectangular projection about ``origin_latlon``: (x east, y north) in metres.

    x = R cos(lat0) dlon, y = R dlat on a sphere of radius R = 6371008.8 m. Against WGS84 the
    sphere's scale is off by a few tenths of a percent (at 48 deg N: -0.3 % east-west, ~0 %
    north-south; up to ~0.5 % elsewhere), and the east-west scale drifts by tan(lat0) * dy / R
    away from the origin (~0.02 % per km at 48 deg N), so a few-km extract is good to ~0.3-0.4 %.
    """
    lat0, lon0 = origin_latlon
    x = R_EARTH * math.cos(math.radians(lat0)) * np.radians(np.asarray(lon, dtype=float) - lon0)
    y = R_EARTH * np.radians(np.asarray(lat, dtype=float) - lat0)
    return x, y


def parse_height(value: str) -> float | None:
    """Metres from an OSM ``height`` value ("12", "12.5 m", "12,5", "40'", "40 ft", "40'6\\""), else None
    (also for 0 and for more than :data:`MAX_BUILDING_HEIGHT_M`)."""
    if m := _METRES.match(value):
        metres = float(m.group(1).replace(",", "."))
    elif m := _FEET.match(value):
        metres = 0.3048 * float(m.group(1).replace(",", ".")) + 0.0254 * float((m.group(2) or "0").replace(",", "."))
    else:
        return None
    return metres if 0 < metres <= MAX_BUILDING_HEIGHT_M else None


def _parse_levels(value: str | None) -> float | None:
    try:
        levels = float(value.replace(",", "."))
    except (AttributeError, ValueError):
        return None
    return levels if math.isfinite(levels) and levels >= 0 else None


def building_height(tags: dict, level_height: float, default_levels: float) -> tuple[float, str]:
    """(height m, where it came from: "height", "levels" or "default"). A tag that gives no height a
    building can have (unreadable, 0, over :data:`MAX_BUILDING_HEIGHT_M`) is passed over."""
    if "height" in tags and (h := parse_height(tags["height"])) is not None:
        return h, "height"
    levels = _parse_levels(tags.get("building:levels"))
    if levels is not None and (levels := levels + (_parse_levels(tags.get("roof:levels")) or 0.0)) > 0:
        if levels * level_height <= MAX_BUILDING_HEIGHT_M:
            return levels * level_height, "levels"
    return default_levels * level_height, "default"


def _load_root(path: Path) -> ET.Element:
    """The ``<osm>`` root element of a plain or bz2-compressed OSM XML file."""
    try:
        raw = path.read_bytes()
    except OSError as err:
        raise OsmError(f"OSM file {path}: cannot be read ({err.strerror or err})") from None
    if path.name.endswith(".bz2"):
        try:
            raw = bz2.decompress(raw)
        except (OSError, EOFError, ValueError) as err:
            raise OsmError(f"OSM file {path}: corrupt bz2 data ({err})") from None
    try:
        root = ET.fromstring(raw)
    except ET.ParseError as err:
        raise OsmError(f"OSM file {path}: not well-formed XML ({err})") from None
    if root.tag != "osm":
        raise OsmError(f"OSM file {path}: root element is <{root.tag}>, not <osm>")
    return root


def _tags(element: ET.Element) -> dict:
    return {t.get("k"): t.get("v") for t in element.findall("tag")}


def _is_building(tags: dict) -> bool:
    return tags.get("building", "no") != "no"


def _join_rings(pieces: list[list[str]]) -> tuple[list[list[str]], int]:
    """Join node-id sequences end to end into closed rings; returns (rings, pieces left open)."""
    pending, rings, n_open = [list(p) for p in pieces if p], [], 0
    while pending:
        ring = pending.pop(0)
        while not (len(ring) > 1 and ring[0] == ring[-1]):
            nxt = next((i for i, p in enumerate(pending) if ring[-1] in (p[0], p[-1])), None)
            if nxt is None:
                break
            piece = pending.pop(nxt)
            ring += (piece if piece[0] == ring[-1] else piece[::-1])[1:]
        if len(ring) > 1 and ring[0] == ring[-1]:
            rings.append(ring)
        else:
            n_open += 1
    return rings, n_open


def _building_rings(root: ET.Element, skip) -> list[tuple[str, list[str], dict]]:
    """(osm id, node refs of one ring, tags) of every building way and multipolygon outer ring."""
    ways = {w.get("id"): [nd.get("ref") for nd in w.findall("nd")] for w in root.findall("way")}
    rings = [
        (f"way/{w.get('id')}", ways[w.get("id")], tags) for w in root.findall("way") if _is_building(tags := _tags(w))
    ]
    building_ways = {osm_id[4:] for osm_id, _, _ in rings}
    for rel in root.findall("relation"):
        if (tags := _tags(rel)).get("type") != "multipolygon" or not _is_building(tags):
            continue
        outer = [
            m.get("ref")
            for m in rel.findall("member")
            if m.get("type") == "way" and (m.get("role") or "outer") == "outer"
        ]
        if not outer or any(ref not in ways for ref in outer):
            skip("missing members")
        elif len(outer) == 1 and outer[0] in building_ways:
            skip("duplicate of a building way")
        else:
            joined, n_open = _join_rings([ways[ref] for ref in outer])
            for _ in range(n_open):
                skip("not closed")
            rings += [(f"relation/{rel.get('id')}", ring, tags) for ring in joined]
    return rings


def _latlon_extent(root: ET.Element, nodes: dict, path: Path) -> tuple[float, float, float, float]:
    """(min lat, max lat, min lon, max lon) from ``<bounds>``, else from the nodes."""
    bounds = root.find("bounds")
    if bounds is None:
        if not nodes:
            raise OsmError(f"OSM file {path}: has neither <bounds> nor nodes")
        lat, lon = np.array(list(nodes.values())).T
        return float(lat.min()), float(lat.max()), float(lon.min()), float(lon.max())
    try:
        return tuple(float(bounds.get(k)) for k in ("minlat", "maxlat", "minlon", "maxlon"))
    except (TypeError, ValueError):
        raise OsmError(f"OSM file {path}: <bounds> lacks numeric minlat/maxlat/minlon/maxlon") from None


def read_osm(
    path, level_height: float = 3.0, default_levels: float = 3, min_area_m2: float = 1.0, strict: bool = False
) -> OsmBuildings:
    """Buildings of an OSM file as prisms in local metres about the data's centre (see :func:`project`).

    Height: the ``height`` tag, else (``building:levels`` + ``roof:levels``) * ``level_height``,
    else ``default_levels * level_height``. Footprints that are not closed, reference absent
    nodes or ways, self-intersect, have zero area or are under ``min_area_m2`` are skipped and
    counted by reason; with ``strict=True`` a self-intersecting or zero-area footprint raises.
    """
    if not (level_height > 0 and default_levels > 0):
        raise ValueError(f"level_height and default_levels must be positive, got {level_height}, {default_levels}")
    path = Path(path)
    root = _load_root(path)
    try:
        nodes = {n.get("id"): (float(n.get("lat")), float(n.get("lon"))) for n in root.findall("node")}
    except (TypeError, ValueError):
        raise OsmError(f"OSM file {path}: a <node> has a missing or non-numeric lat/lon") from None
    skipped: dict[str, int] = {}

    def skip(reason: str) -> None:
        skipped[reason] = skipped.get(reason, 0) + 1

    rings = _building_rings(root, skip)
    if not rings and not skipped:
        raise OsmError(f"OSM file {path}: holds no buildings (no way or multipolygon tagged building=*)")
    lat_lo, lat_hi, lon_lo, lon_hi = _latlon_extent(root, nodes, path)
    origin = ((lat_lo + lat_hi) / 2, (lon_lo + lon_hi) / 2)
    (x_lo, x_hi), (y_lo, y_hi) = project([lat_lo, lat_hi], [lon_lo, lon_hi], origin)
    result = OsmBuildings(
        [],
        [],
        origin,
        (float(x_lo), float(x_hi), float(y_lo), float(y_hi)),
        bounds_from="<bounds>" if root.find("bounds") is not None else "nodes",
        default_height_m=default_levels * level_height,
        skipped=skipped,
    )
    for osm_id, refs, tags in rings:
        footprint = _footprint(refs, nodes, origin, min_area_m2)
        if isinstance(footprint, str):
            if strict and footprint.startswith(("self-intersecting", "zero area")):
                raise OsmError(f"OSM file {path}: {osm_id}: footprint is {footprint} (strict=True)")
            skip(footprint.split(" (")[0])
            continue
        height, source = building_height(tags, level_height, default_levels)
        result.buildings.append(Building(footprint, height))
        result.ids.append(osm_id)
        result.n_bad_height_tag += "height" in tags and source != "height"
        result.n_bad_levels_tag += "building:levels" in tags and source == "default"
        result.n_from_height_tag += source == "height"
        result.n_from_levels += source == "levels"
        result.n_default_height += source == "default"
    if not result.buildings:
        raise OsmError(f"OSM file {path}: none of its buildings is usable (skipped: {skipped})")
    return result


def _footprint(refs: list[str], nodes: dict, origin: tuple[float, float], min_area_m2: float):
    """A counter-clockwise [P, 2] footprint in metres, or the reason the ring is unusable."""
    if len(refs) < 4:
        return "too few nodes"
    if refs[0] != refs[-1]:
        return "not closed"
    if any(ref not in nodes for ref in refs):
        return "missing nodes"
    lat, lon = np.array([nodes[ref] for ref in refs[:-1]]).T
    xy = np.column_stack(project(lat, lon, origin))
    polygon = Polygon(xy)
    if polygon.convex_hull.area <= 1e-9:  # all vertices on a line (a bow-tie's net area is 0 too)
        return "zero area"
    if not polygon.is_valid:
        return f"self-intersecting ({explain_validity(polygon)})"
    if polygon.area < min_area_m2:
        return "too small"
    return xy if polygon_area(xy) > 0 else xy[::-1]


def bounds_window(bounds: tuple[float, float, float, float], cell_size: float) -> Window:
    """The window from the bounds' south-west corner, its size rounded up to whole cells."""
    x_min, x_max, y_min, y_max = bounds
    cells = [max(1, math.ceil((hi - lo) / cell_size - 1e-9)) for lo, hi in ((x_min, x_max), (y_min, y_max))]
    return Window(x_min, y_min, cells[0] * cell_size, cells[1] * cell_size, cell_size)


def _check_map_area(path: Path, area_m2: float, what: str) -> None:
    """Refuse a map larger than :data:`MAX_MAP_AREA_M2` (also NaN or inf) before its raster exists."""
    if not abs(area_m2) <= MAX_MAP_AREA_M2:
        raise OsmError(
            f"OSM file {path}: {what} is {abs(area_m2) / 1e6:,.1f} km², more than the "
            f"{MAX_MAP_AREA_M2 / 1e6:g} km² a map may cover; use a smaller extract"
        )


def clipped_footprints(buildings: list[Building], window: Window) -> dict:
    """How much of the buildings' footprint area lies outside the map window (cut off at the
    file's bounds): total and clipped area, buildings cut and buildings wholly outside."""
    frame = box(*window.extent[::2], *window.extent[1::2])
    total = clipped = 0.0
    n_cut = n_outside = 0
    for b in buildings:
        poly = Polygon(b.footprint)
        inside = poly.intersection(frame).area
        total += poly.area
        clipped += poly.area - inside
        n_outside += inside <= 1e-9
        n_cut += 1e-9 < poly.area - inside and inside > 1e-9
    return {
        "footprint_area_m2": round(total, 1),
        "clipped_area_m2": round(max(clipped, 0.0), 1),
        "clipped_share": round(max(clipped, 0.0) / total, 4) if total > 0 else 0.0,
        "n_cut_at_bounds": int(n_cut),
        "n_outside_bounds": int(n_outside),
    }


def import_warnings(meta: dict) -> list[str]:
    """What an import lost that a user should know about (more than :data:`LOSS_WARNING_SHARE`)."""
    out = []
    skipped = sum(meta.get("skipped", {}).values())
    found = meta.get("n_buildings", 0) + skipped
    if found and skipped / found > LOSS_WARNING_SHARE:
        reasons = ", ".join(f"{n} {why}" for why, n in sorted(meta["skipped"].items()))
        out.append(
            f"{skipped} of {found} buildings ({skipped / found:.0%}) were skipped ({reasons}): "
            "the extract may be cut mid-way; download it again with its nodes (e.g. 'complete ways')"
        )
    if meta.get("clipped_share", 0.0) > LOSS_WARNING_SHARE:
        out.append(
            f"{meta['clipped_share']:.0%} of the footprint area lies outside the file's bounds and was cut off; "
            "use an extract whose <bounds> hold its buildings"
        )
    bad = {
        "height": meta.get("n_bad_height_tag", 0),
        "building:levels": meta.get("n_bad_levels_tag", 0),
    }
    if any(bad.values()):
        out.append(
            " and ".join(f"{n} {tag}" for tag, n in bad.items() if n)
            + f" tags give no height a building can have (unreadable, 0 or over {MAX_BUILDING_HEIGHT_M:g} m) and "
            "were ignored: those buildings take their next tag, else the default height"
        )
    n = meta.get("n_buildings", 0)
    if n and meta.get("n_default_height", 0) / n > 0.5:
        out.append(
            f"{meta['n_default_height']} of {n} buildings have neither height nor building:levels and are "
            f"{meta['default_height_m']:g} m tall by default"
        )
    return out


def osm_city(
    path,
    name: str | None = None,
    window: Window | None = None,
    cell_size: float = 5.0,
    altitude: float | None = None,
    n_stations: int | None = None,
    station_seed: int = 0,
    antenna_height: float = 25.0,
    **read_kwargs,
) -> City:
    """A :class:`City` from an OSM file: its buildings rasterised on ``window`` (default: the
    data's bounds on a ``cell_size`` grid; a given window keeps its own cell size) with
    street-level stations placed at least min(50 m, 10 % of the window's shorter side) from the edge.

    Unless given, the name comes from the file (:func:`osm_city_name`), the number of stations
    from the map's area (:func:`derived_stations`) and the UAV altitude from the tallest building
    (:func:`derived_altitude`); ``meta`` records which were derived and what the import did
    (buildings used and skipped, height sources, footprint area cut off at the bounds).
    A map over :data:`MAX_MAP_AREA_M2` is refused (:class:`OsmError`) before its raster is made."""
    path = Path(path)
    osm = read_osm(path, **read_kwargs)
    if window is None:
        x_min, x_max, y_min, y_max = osm.bounds
        what = "the area of its <bounds>" if osm.bounds_from == "<bounds>" else "the area its nodes span"
        _check_map_area(path, (x_max - x_min) * (y_max - y_min), what)
        window = bounds_window(osm.bounds, cell_size)
    else:
        _check_map_area(path, window.width * window.height, "the given window's area")
    heights, _ = rasterise(osm.buildings, window)
    derived = [k for k, v in (("altitude", altitude), ("n_stations", n_stations)) if v is None]
    altitude = derived_altitude(heights) if altitude is None else float(altitude)
    n_stations = derived_stations(window) if n_stations is None else int(n_stations)
    margin = min(50.0, 0.1 * min(window.width, window.height))
    stations = place_stations(
        heights, window, n_stations, seed=station_seed, antenna_height=antenna_height, margin_m=margin
    )
    meta = {
        "file": path.name,
        "origin_latlon": list(osm.origin_latlon),
        "bounds_from": osm.bounds_from,
        **osm.counts(),
        **clipped_footprints(osm.buildings, window),
        "derived": derived,
    }
    return City(
        name or osm_city_name(path),
        "osm",
        window,
        altitude,
        stations,
        heights,
        buildings=osm.buildings,
        antenna_height=antenna_height,
        meta=meta,
    )
