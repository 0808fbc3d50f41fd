"""Cities from Sionna RT's built-in real-city meshes (Munich, Paris Etoile, Florence, San Francisco).

The height raster is measured, not typed in: one vertical ray per cell centre into the scene
(first hit), and one into a scene holding only the ground/terrain shapes (ground hit);
height above ground = first hit - ground hit. A separate ground-only scene is needed because
``load_scene`` merges the ground into the building meshes that share its material; here the
ground shapes are picked by name (:data:`SCENE_GROUND_SHAPES`, read from the scene XMLs).

Measuring needs the ray tracer (:mod:`uav_tl.radio.raytrace`); the project ships the measured
cities as files (:meth:`City.save`). The scenes' buildings (their meshes grouped by name, with
base, height and plan area: :func:`scene_buildings`) are read from the PLY files without it, for
the digital twin of the ray-traced prior (:mod:`uav_tl.radio.twin`). Importing this module
imports no sionna/mitsuba/drjit.
"""

from __future__ import annotations

import importlib.util
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path
from typing import Optional

import numpy as np
from shapely.geometry import MultiPoint

from uav_tl.cities.city import City, CityError, place_stations
from uav_tl.cities.geometry import Window
from uav_tl.sionna_runtime import import_sionna

SIONNA_SCENES = ("munich", "etoile", "florence", "san_francisco")

# Shapes that make up the ground in each scene's XML (everything else is a building).
SCENE_GROUND_SHAPES = {
    "munich": ("mesh-ground",),
    "etoile": ("mesh-Plane",),
    "florence": ("mesh-ground",),
    "san_francisco": ("mesh-Terrain",),
}

# Scene bounding boxes (x_min, x_max, y_min, y_max, z_min, z_max), metres, measured with
# sionna_scene_bbox() on sionna-rt 2.2.0. The ground meshes set the horizontal extent.
SCENE_BBOXES = {
    "munich": (-805.584, 669.883, -688.601, 517.035, 0.0, 98.57),
    "etoile": (-426.831, 426.831, -338.06, 338.06, 0.0, 50.0),
    "florence": (-478.709, 521.291, -550.0, 550.0, 0.0, 114.5),
    "san_francisco": (-508.155, 713.548, -468.032, 459.661, 0.0, 170.628),
}

PAPER_MAP_SIZE = (960.0, 630.0)  # the paper's map: 192 x 126 cells of 5 m (docs/method.md §1.1)

# Default windows (x0, y0, width, height): the paper's 960 m x 630 m map centred on the scene's
# bounding-box centre (corner rounded to whole metres), shrunk to a multiple of 5 m where the
# scene is smaller. Only etoile is: its ground is 853.7 m wide, so its map is 850 m x 630 m.
DEFAULT_WINDOWS = {
    "munich": (-548.0, -401.0, 960.0, 630.0),
    "etoile": (-425.0, -315.0, 850.0, 630.0),
    "florence": (-459.0, -315.0, 960.0, 630.0),
    "san_francisco": (-377.0, -319.0, 960.0, 630.0),
}

DEFAULT_ALTITUDE = 100.0  # m above ground; Munich's tallest building is 98.6 m


def _check(scene_name: str) -> None:
    if scene_name not in SIONNA_SCENES:
        raise CityError(f"unknown Sionna scene {scene_name!r}; choose one of {', '.join(SIONNA_SCENES)}")


def scene_path(scene_name: str) -> str:
    """Path of a built-in scene's XML inside the installed sionna-rt (found without importing it)."""
    _check(scene_name)
    spec = importlib.util.find_spec("sionna")
    for root in (spec.submodule_search_locations or []) if spec else []:
        path = Path(root) / "rt" / "scenes" / scene_name / f"{scene_name}.xml"
        if path.is_file():
            return str(path)
    raise CityError(f"Sionna scene {scene_name!r} not found: pip install sionna-rt==2.2.0")


def default_window(scene_name: str, cell_size: float = 5.0) -> Window:
    _check(scene_name)
    x0, y0, width, height = DEFAULT_WINDOWS[scene_name]
    return Window(x0, y0, width, height, cell_size)


def scene_shapes(scene_name: str, ground_only: bool = False) -> list[tuple[str, str, bool]]:
    """(shape id, absolute mesh path, is ground) of a built-in scene's shapes, read from its XML."""
    path = Path(scene_path(scene_name))
    ground_ids = set(SCENE_GROUND_SHAPES[scene_name])
    shapes = []
    for shape in ET.parse(path).getroot().findall("shape"):
        sid = shape.attrib.get("id", "")
        if ground_only and sid not in ground_ids:
            continue
        fn = shape.find("string[@name='filename']")
        shapes.append((sid, str(path.parent / fn.attrib["value"]), sid in ground_ids))
    missing = ground_ids - {sid for sid, _, _ in shapes}
    if missing:
        raise CityError(f"scene {scene_name!r}: ground shapes {sorted(missing)} not found in {path}")
    return shapes


PLY_TYPES = {"char": "i1", "uchar": "u1", "short": "<i2", "ushort": "<u2", "int": "<i4", "uint": "<u4"}
PLY_TYPES.update({"float": "<f4", "double": "<f8", "float32": "<f4", "float64": "<f8", "int32": "<i4", "uint8": "u1"})


def ply_vertices(path: str | Path) -> np.ndarray:
    """The vertices [V, 3] (x, y, z metres) of a binary little-endian PLY mesh whose first element is
    its vertices (as in every built-in scene)."""
    data = Path(path).read_bytes()
    end = data.find(b"end_header\n")
    if not data.startswith(b"ply") or end < 0:
        raise CityError(f"{path}: not a PLY mesh")
    header = data[:end].decode("ascii", "replace").splitlines()
    if "format binary_little_endian 1.0" not in header:
        raise CityError(f"{path}: only binary little-endian PLY meshes are read")
    elements = [line.split() for line in header if line.startswith(("element", "property"))]
    if not elements or elements[0][:2] != ["element", "vertex"]:
        raise CityError(f"{path}: the PLY mesh does not start with its vertices")
    props = []
    for fields in elements[1:]:
        if fields[0] == "element":
            break
        if fields[1] == "list" or fields[1] not in PLY_TYPES:
            raise CityError(f"{path}: unexpected vertex property {' '.join(fields)}")
        props.append((fields[2], PLY_TYPES[fields[1]]))
    v = np.frombuffer(data, dtype=np.dtype(props), count=int(elements[0][2]), offset=end + len(b"end_header\n"))
    return np.column_stack([v["x"], v["y"], v["z"]]).astype(np.float64)


@dataclass(frozen=True)
class SceneBuilding:
    """One building of a built-in scene: the shapes (meshes) it is made of, its base and height
    (lowest and highest vertex) and its plan area (the convex hull of its vertices seen from above)."""

    name: str
    shape_ids: tuple[str, ...]
    base_m: float
    height_m: float
    plan_area_m2: float


def scene_buildings(scene_name: str) -> list[SceneBuilding]:
    """The buildings of a built-in scene, in the order of its XML: its non-ground shapes grouped by
    the name before their last ``-`` (``mesh-Altes_Rathaus-itu_marble`` and ``-itu_metal`` are one
    building, ``mesh-element_001-wall`` and ``-roof`` another), measured from their PLY meshes."""
    groups: dict[str, list[tuple[str, str]]] = {}
    for sid, filename, is_ground in scene_shapes(scene_name):
        if not is_ground:
            groups.setdefault(sid.removeprefix("mesh-").rsplit("-", 1)[0], []).append((sid, filename))
    out = []
    for name, shapes in groups.items():
        v = np.vstack([ply_vertices(fn) for _, fn in shapes])
        z0, z1 = float(v[:, 2].min()), float(v[:, 2].max())
        area = float(MultiPoint(v[:, :2]).convex_hull.area)
        out.append(SceneBuilding(name, tuple(sid for sid, _ in shapes), z0, z1 - z0, area))
    return out


def _load(scene_name: str, ground_only: bool):
    """The scene's meshes as a plain Mitsuba scene (geometry only: heights need no radio materials)."""
    _, mi, _ = import_sionna()  # sets the Mitsuba variant
    shapes = "".join(
        f'<shape type="ply" id="{sid}"><string name="filename" value="{fn}"/>'
        '<boolean name="face_normals" value="true"/></shape>'
        for sid, fn, _ in scene_shapes(scene_name, ground_only)
    )
    return mi.load_string(f'<scene version="2.1.0">{shapes}</scene>'), mi


def sionna_scene_bbox(scene_name: str) -> tuple[float, float, float, float, float, float]:
    """(x_min, x_max, y_min, y_max, z_min, z_max) of a built-in scene, metres (loads the mesh)."""
    mi_scene, _ = _load(scene_name, ground_only=False)
    bb = mi_scene.bbox()
    lo, hi = [float(v) for v in bb.min], [float(v) for v in bb.max]
    return (lo[0], hi[0], lo[1], hi[1], lo[2], hi[2])


def _first_hit_z(mi_scene, mi, window: Window) -> np.ndarray:
    """Elevation [ny, nx] of the first surface under each cell centre (NaN where none)."""
    xs, ys = window.cell_centers()
    gx, gy = np.meshgrid(xs, ys)
    top = float(mi_scene.bbox().max[2]) + 10.0
    n = gx.size
    origin = mi.Point3f(
        mi.Float(gx.ravel().astype(np.float32)),
        mi.Float(gy.ravel().astype(np.float32)),
        mi.Float(np.full(n, top, dtype=np.float32)),
    )
    ray = mi.Ray3f(origin, mi.Vector3f(0.0, 0.0, -1.0))
    si = mi_scene.ray_intersect(ray)
    t = np.array(si.t, dtype=np.float64)
    hit = np.array(si.is_valid(), dtype=bool) & np.isfinite(t)
    return np.where(hit, top - t, np.nan).reshape(window.shape)


def measure_height_raster(scene_name: str, window: Window) -> tuple[np.ndarray, np.ndarray, int]:
    """(building height above ground [ny, nx], ground elevation [ny, nx], cells without ground hit)."""
    full, mi = _load(scene_name, ground_only=False)
    first = _first_hit_z(full, mi, window)
    ground_scene, _ = _load(scene_name, ground_only=True)
    ground = _first_hit_z(ground_scene, mi, window)
    missing = ~np.isfinite(ground)
    if missing.mean() > 0.5:
        raise CityError(f"scene {scene_name!r}: the window {window.extent} lies mostly off the ground mesh")
    if missing.any():
        ground = np.where(missing, np.nanmedian(ground), ground)
    first = np.where(np.isfinite(first), first, ground)
    heights = np.clip(first - ground, 0.0, None)
    heights[heights < 1e-3] = 0.0
    return heights, ground, int(missing.sum())


def sionna_city(
    scene_name: str,
    window: Optional[Window] = None,
    cell_size: float = 5.0,
    altitude: float = DEFAULT_ALTITUDE,
    n_stations: int = 5,
    station_seed: int = 0,
    antenna_height: float = 25.0,
) -> City:
    """A :class:`City` on one of Sionna's built-in scenes, its height raster measured by ray casting.

    ``window`` defaults to :data:`DEFAULT_WINDOWS` (the paper's 960 m x 630 m map). Stations
    are placed on street cells with :func:`place_stations`. Over terrain (san_francisco) the
    ground raster is kept; flat scenes get ``ground=None``.
    """
    _check(scene_name)
    window = window or default_window(scene_name, cell_size)
    heights, ground, missing = measure_height_raster(scene_name, window)
    flat = float(np.ptp(ground)) < 1e-3 and abs(float(ground.mean())) < 1e-3
    ground_raster = None if flat else ground
    stations = place_stations(
        heights, window, n_stations, seed=station_seed, antenna_height=antenna_height, ground=ground_raster
    )
    from importlib.metadata import version

    meta = {
        "scene": scene_name,
        "sionna_rt": version("sionna-rt"),
        "station_seed": station_seed,
        "height_raster": "one vertical ray per cell centre; height = first hit - ground-only hit",
        "ground_shapes": list(SCENE_GROUND_SHAPES[scene_name]),
        "cells_without_ground_hit": missing,
        "default_window": window == default_window(scene_name, window.cell_size),
    }
    return City(
        name=scene_name,
        source="sionna",
        window=window,
        altitude=float(altitude),
        stations=stations,
        heights=heights,
        ground=ground_raster,
        scene=scene_name,
        antenna_height=float(antenna_height),
        meta=meta,
    )
