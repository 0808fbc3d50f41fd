"""Ray-traced path gain at the UAV altitude with Sionna RT 2.2 (SBR, 3 reflections, diffraction; docs/method.md §1.4).

:func:`trace_path_gain` shoots rays from every station of a :class:`~uav_tl.cities.City` and
returns the path gain on the city's window grid, ``[K, ny, nx]`` indexed ``[iy, ix]`` (+x east,
+y north; Sionna's planar radio map with orientation (0, 0, 0) uses the same layout, checked by
``tests/test_raytrace.py``).

Scene: ``city.scene`` names one of Sionna's built-in scenes (:mod:`uav_tl.cities.sionna_scenes`);
otherwise ``city.buildings`` are extruded into one closed PLY mesh plus a ground rectangle. A
built-in scene can be traced as a digital twin has it (:class:`SceneEdits`: shapes left out, shapes
stretched vertically; the ray-traced prior, :mod:`uav_tl.radio.twin`).

Materials: Sionna's ITU materials are undefined below 1 GHz, so every surface gets an explicit
radio material: buildings concrete, ground medium-dry ground, with the ITU-R P.2040 formulas
(eps_r = a f^b, sigma = c f^d, f in GHz) extrapolated below their 1 GHz validity limit.

Measurement surface: by default a flat plane at mean ground + UAV altitude (Sionna's planar radio
map). Over terrain (san_francisco: ground 2..88 m in the default window) the UAV's true height
above ground then varies across the map (42..128 m for a 100 m altitude). A terrain-following mesh
at ground + altitude (``surface="terrain"``, Sionna's mesh radio map) fixes that, but Sionna RT
2.2.0 records (almost) no diffracted paths on mesh surfaces (none from wedges below the surface),
so it is used only without diffraction.

Sionna, mitsuba and drjit are imported inside functions only, after :func:`configure_llvm`.
"""

from __future__ import annotations

import logging
import os
import tempfile
import time
import warnings
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path
from typing import Optional, Union

import numpy as np
import shapely
from shapely.geometry import Polygon
from shapely.geometry.polygon import orient

from uav_tl.cities.sionna_scenes import scene_shapes
from uav_tl.radio.antenna import AntennaConfig, AntennaPlan
from uav_tl.sionna_runtime import RayTracerUnavailable, import_sionna, raytracer_available

__all__ = [
    "CONCRETE",
    "MEDIUM_DRY_GROUND",
    "MaterialModel",
    "RayTracerUnavailable",
    "SceneEdits",
    "TraceResult",
    "builtin_scene_xml",
    "extrude_buildings",
    "extruded_scene_xml",
    "load_radio_scene",
    "raytracer_available",
    "sionna",
    "terrain_surface",
    "trace_path_gain",
]

BUILDING_MATERIAL_ID = "uav-building"  # must not be an ITU name: Sionna rejects those for plain radio materials
GROUND_MATERIAL_ID = "uav-ground"

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class MaterialModel:
    """ITU-R P.2040 material: eps_r = a f^b, sigma = c f^d S/m, f in GHz (valid from 1 GHz up)."""

    name: str
    a: float
    b: float
    c: float
    d: float

    def at(self, frequency_hz: float) -> tuple[float, float]:
        """(relative permittivity, conductivity S/m) at a frequency; extrapolated below 1 GHz."""
        f_ghz = frequency_hz / 1e9
        return self.a * f_ghz**self.b, self.c * f_ghz**self.d


CONCRETE = MaterialModel("concrete", 5.24, 0.0, 0.0462, 0.7822)
MEDIUM_DRY_GROUND = MaterialModel("medium_dry_ground", 15.0, -0.1, 0.035, 1.63)
DEFAULT_MATERIALS = {"building": CONCRETE, "ground": MEDIUM_DRY_GROUND}
MATERIAL_THICKNESS_M = 0.2  # only matters with refraction on
MESH_DIFFRACTION_NOTE = (
    "sionna-rt 2.2.0 records (almost) no diffracted paths on a mesh measurement surface "
    "(checked: a flat mesh gets the no-diffraction map, except from wedges above the "
    "surface), so a terrain-following map has practically no diffraction"
)

Material = Union[MaterialModel, tuple[float, float]]


def _resolve_materials(materials: Optional[dict[str, Material]], frequency_hz: float) -> dict[str, tuple[float, float]]:
    """{"building": (eps_r, sigma), "ground": (eps_r, sigma)} at the frequency."""
    out = {}
    for role, default in DEFAULT_MATERIALS.items():
        m = (materials or {}).get(role, default)
        eps_r, sigma = m.at(frequency_hz) if isinstance(m, MaterialModel) else (float(m[0]), float(m[1]))
        if eps_r < 1.0 or sigma < 0.0:
            raise ValueError(f"{role} material needs eps_r >= 1 and sigma >= 0, got ({eps_r}, {sigma})")
        out[role] = (float(eps_r), float(sigma))
    unknown = set(materials or {}) - set(DEFAULT_MATERIALS)
    if unknown:
        raise ValueError(f"unknown material roles {sorted(unknown)}; expected {sorted(DEFAULT_MATERIALS)}")
    return out


@dataclass
class TraceResult:
    """Ray-traced path gain of every station on the city's window grid."""

    path_gain: np.ndarray  # [K, ny, nx] linear, 0 where no ray reached the cell
    no_ray_fraction: float  # share of (station, cell) pairs with zero gain
    seconds: float  # wall time: scene build + solver
    versions: dict  # sionna-rt, mitsuba, drjit
    settings: dict = field(default_factory=dict)  # frequency, samples, depth, materials, plane height, ...

    @property
    def path_gain_db(self) -> np.ndarray:
        with np.errstate(divide="ignore"):
            return 10.0 * np.log10(self.path_gain)


# Sionna, lazily ----------------------------------------------------------------------------
sionna = import_sionna


def versions() -> dict:
    from importlib.metadata import version

    return {d: version(d) for d in ("sionna-rt", "mitsuba", "drjit")}


# scene XML -----------------------------------------------------------------------------------
def _material_element(mat_id: str, eps_r: float, sigma: float) -> ET.Element:
    bsdf = ET.Element("bsdf", {"type": "radio-material", "id": mat_id})
    for name, value in (("relative_permittivity", eps_r), ("conductivity", sigma), ("thickness", MATERIAL_THICKNESS_M)):
        ET.SubElement(bsdf, "float", {"name": name, "value": repr(float(value))})
    return bsdf


def _shape_element(shape_id: str, filename: str, mat_id: str) -> ET.Element:
    shape = ET.Element("shape", {"type": "ply", "id": shape_id})
    ET.SubElement(shape, "string", {"name": "filename", "value": filename})
    ET.SubElement(shape, "boolean", {"name": "face_normals", "value": "true"})
    ET.SubElement(shape, "ref", {"id": mat_id, "name": "bsdf"})
    return shape


def _scene_root(materials: dict[str, tuple[float, float]]) -> ET.Element:
    root = ET.Element("scene", {"version": "2.1.0"})
    root.append(_material_element(BUILDING_MATERIAL_ID, *materials["building"]))
    root.append(_material_element(GROUND_MATERIAL_ID, *materials["ground"]))
    return root


def _write_ply(path: Path, vertices: np.ndarray, faces: np.ndarray) -> None:
    """Binary little-endian PLY with float32 vertices and uint8-counted int32 triangles."""
    vertices = np.ascontiguousarray(vertices, dtype="<f4")
    tri = np.zeros(len(faces), dtype=[("n", "u1"), ("idx", "<i4", (3,))])
    tri["n"], tri["idx"] = 3, faces
    header = (
        f"ply\nformat binary_little_endian 1.0\nelement vertex {len(vertices)}\n"
        "property float x\nproperty float y\nproperty float z\n"
        f"element face {len(faces)}\nproperty list uchar int vertex_indices\nend_header\n"
    )
    with open(path, "wb") as fh:
        fh.write(header.encode("ascii"))
        fh.write(vertices.tobytes())
        fh.write(tri.tobytes())


def extrude_buildings(buildings) -> tuple[np.ndarray, np.ndarray]:
    """One closed triangle mesh (vertices [V, 3], faces [F, 3]) of prisms, outward-facing.

    Roofs and floors are triangulated with ``shapely.constrained_delaunay_triangles``; each
    prism shares its ring vertices between walls, roof and floor so that Sionna finds the
    roof and corner edges as wedges for diffraction.
    """
    verts, faces, offset = [], [], 0
    for b in buildings:
        ring = np.asarray(b.footprint, dtype=np.float64)
        poly = shapely.make_valid(Polygon(ring))
        if not isinstance(poly, Polygon) or poly.is_empty:  # self-intersecting footprint: keep its largest part
            parts = [g for g in getattr(poly, "geoms", []) if isinstance(g, Polygon)]
            if not parts:
                continue
            poly = max(parts, key=lambda g: g.area)
        poly = orient(Polygon(poly.exterior), 1.0)  # counter-clockwise, no holes
        ring = np.asarray(poly.exterior.coords)[:-1]
        p = len(ring)
        z0, z1 = b.base, b.base + b.height
        v = np.vstack([np.column_stack([ring, np.full(p, z0)]), np.column_stack([ring, np.full(p, z1)])])
        i = np.arange(p)
        j = (i + 1) % p
        walls = np.vstack([np.column_stack([i, j, p + j]), np.column_stack([i, p + j, p + i])])
        roof = []
        for t in shapely.constrained_delaunay_triangles(poly).geoms:
            tc = np.asarray(t.exterior.coords)[:3]
            idx = [int(np.argmin(np.sum((ring - c) ** 2, axis=1))) for c in tc]
            (ax, ay), (bx, by), (cx, cy) = ring[idx]
            if (bx - ax) * (cy - ay) - (by - ay) * (cx - ax) < 0:
                idx = idx[::-1]
            if len(set(idx)) == 3:
                roof.append(idx)
        roof = np.asarray(roof, dtype=np.int64).reshape(-1, 3)
        floor = roof[:, ::-1]
        verts.append(v)
        faces.append(np.vstack([walls, roof + p, floor]) + offset)
        offset += 2 * p
    if not verts:
        return np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int64)
    return np.vstack(verts), np.vstack(faces)


def extruded_scene_xml(
    city, directory: str | os.PathLike, materials: dict[str, tuple[float, float]], ground_margin_m: float = 200.0
) -> Path:
    """Write buildings.ply, ground.ply and scene.xml for a city with footprints; return the XML path.

    The ground is one rectangle at z = mean ground, the window plus ``ground_margin_m`` each side.
    """
    directory = Path(directory)
    if not city.buildings:
        raise ValueError(f"city {city.name!r} has neither footprints nor a mesh scene to ray-trace")
    vertices, faces = extrude_buildings(city.buildings)
    _write_ply(directory / "buildings.ply", vertices, faces)
    x0, x1, y0, y1 = city.window.extent
    m, zg = ground_margin_m, float(np.mean(city.ground_or_zero))
    ground = np.array([[x0 - m, y0 - m, zg], [x1 + m, y0 - m, zg], [x1 + m, y1 + m, zg], [x0 - m, y1 + m, zg]])
    _write_ply(directory / "ground.ply", ground, np.array([[0, 1, 2], [0, 2, 3]]))
    root = _scene_root(materials)
    root.append(_shape_element("mesh-buildings", str(directory / "buildings.ply"), BUILDING_MATERIAL_ID))
    root.append(_shape_element("mesh-ground", str(directory / "ground.ply"), GROUND_MATERIAL_ID))
    path = directory / "scene.xml"
    ET.ElementTree(root).write(path)
    return path


@dataclass(frozen=True)
class SceneEdits:
    """A built-in scene as a digital twin holds it: the shapes it lacks (``dropped``, shape ids), and
    shapes whose height it has wrong (``stretched``: shape id -> (base z m, factor), every vertex's
    height above the base multiplied by the factor: the same footprint, another height)."""

    dropped: frozenset = frozenset()
    stretched: dict = field(default_factory=dict)

    def summary(self) -> dict:
        return {"shapes_dropped": len(self.dropped), "shapes_stretched": len(self.stretched)}


def _stretch_element(base_z: float, factor: float) -> ET.Element:
    """Mitsuba's ``to_world`` of a vertical stretch about z = ``base_z``: z' = base + factor (z - base)."""
    transform = ET.Element("transform", {"name": "to_world"})
    m = [1, 0, 0, 0, 0, 1, 0, 0, 0, 0, factor, base_z * (1.0 - factor), 0, 0, 0, 1]
    ET.SubElement(transform, "matrix", {"value": " ".join(repr(float(v)) for v in m)})
    return transform


def builtin_scene_xml(
    scene_name: str,
    materials: dict[str, tuple[float, float]],
    ground_only: bool = False,
    edits: Optional[SceneEdits] = None,
) -> str:
    """Sionna's built-in scene with every material replaced: ground shapes get the ground
    material, all other shapes the building material; mesh paths made absolute; with ``edits``,
    as a digital twin holds it (:class:`SceneEdits`)."""
    root = _scene_root(materials)
    for sid, filename, is_ground in scene_shapes(scene_name, ground_only=ground_only):
        if edits is not None and sid in edits.dropped:
            continue
        shape = _shape_element(sid, filename, GROUND_MATERIAL_ID if is_ground else BUILDING_MATERIAL_ID)
        if edits is not None and sid in edits.stretched:
            shape.append(_stretch_element(*edits.stretched[sid]))
        root.append(shape)
    return ET.tostring(root, encoding="unicode")


def load_radio_scene(
    city,
    frequency_hz: float,
    materials: Optional[dict[str, Material]] = None,
    workdir: Optional[str] = None,
    scene_edits: Optional[SceneEdits] = None,
):
    """The Sionna scene of a city (built-in mesh, as ``scene_edits`` has it, or extruded footprints),
    frequency set, no devices."""
    rt, mi, dr = sionna()
    mats = _resolve_materials(materials, frequency_hz)
    if city.scene:
        scene = rt.load_scene_from_string(builtin_scene_xml(city.scene, mats, edits=scene_edits))
    else:
        if scene_edits is not None:
            raise ValueError(f"city {city.name!r}: scene edits apply to a built-in scene, not to extruded footprints")
        if workdir is None:
            raise ValueError("an extruded scene needs a workdir for its PLY files")
        scene = rt.load_scene(str(extruded_scene_xml(city, workdir, mats)))
    scene.frequency = float(frequency_hz)
    return scene


# the radio map ---------------------------------------------------------------------------------
def _check_grid(radio_map, window, terrain: bool = False) -> None:
    """Fail loudly unless Sionna's cell (iy, ix) is the window's cell (iy, ix) (iy northwards)."""
    ny, nx = window.shape
    xs, ys = window.cell_centers()
    if terrain:  # triangle centroids, two per cell; a pair's mean is the cell centre
        centers = np.array(radio_map.cell_centers, dtype=np.float64).reshape(3, -1).T
        centers = centers.reshape(ny, nx, 2, 3).mean(axis=2)
    else:
        centers = np.array(radio_map.cell_centers, dtype=np.float64)
    tol = 1e-3 * max(abs(window.x0) + window.width, abs(window.y0) + window.height, 1.0)
    if (
        centers.shape[:2] != (ny, nx)
        or np.abs(centers[0, :, 0] - xs).max() > tol
        or np.abs(centers[:, 0, 1] - ys).max() > tol
    ):
        raise RuntimeError(
            f"Sionna's radio map grid {centers.shape[:2]} does not line up with the window's "
            f"{(ny, nx)} (expected cell [iy, ix] at (x0 + (ix + 0.5) c, y0 + (iy + 0.5) c))"
        )


def terrain_surface(window, ground: np.ndarray, altitude: float) -> tuple[np.ndarray, np.ndarray]:
    """Measurement surface at ground + altitude: vertices on the cell corners [(ny+1)(nx+1), 3],
    two upward triangles per cell, cell (iy, ix) -> triangles 2 (iy nx + ix) and 2 (iy nx + ix) + 1.

    Corner heights are the mean of the (up to four) cells around each corner.
    """
    ny, nx = window.shape
    c = window.cell_size
    g = np.pad(np.asarray(ground, dtype=np.float64), 1, mode="edge")
    corner = 0.25 * (g[:-1, :-1] + g[1:, :-1] + g[:-1, 1:] + g[1:, 1:])  # [ny+1, nx+1]
    cx, cy = np.meshgrid(window.x0 + np.arange(nx + 1) * c, window.y0 + np.arange(ny + 1) * c)
    vertices = np.column_stack([cx.ravel(), cy.ravel(), corner.ravel() + altitude])
    iy, ix = np.meshgrid(np.arange(ny), np.arange(nx), indexing="ij")
    v00 = (iy * (nx + 1) + ix).ravel()
    v10, v01, v11 = v00 + 1, v00 + nx + 1, v00 + nx + 2  # v10: east, v01: north
    faces = np.stack([np.column_stack([v00, v10, v11]), np.column_stack([v00, v11, v01])], axis=1).reshape(-1, 3)
    return vertices, faces


def _triangle_areas(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    a, b, c = vertices[faces[:, 0]], vertices[faces[:, 1]], vertices[faces[:, 2]]
    return 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1)


def _use_terrain(city, surface: str, diffraction: bool) -> bool:
    if surface not in ("auto", "plane", "terrain"):
        raise ValueError(f"surface must be 'auto', 'plane' or 'terrain', got {surface!r}")
    if surface == "terrain" and diffraction:
        warnings.warn(MESH_DIFFRACTION_NOTE, RuntimeWarning, stacklevel=3)
    if surface == "auto":
        return (not diffraction) and city.ground is not None and float(np.ptp(city.ground)) > 1.0
    return surface == "terrain"


def trace_path_gain(
    city,
    frequency_hz: float = 450e6,
    samples_per_tx: int = 10_000_000,
    max_depth: int = 3,
    diffraction: bool = True,
    seed: int = 0,
    materials: Optional[dict[str, Material]] = None,
    refraction: bool = False,
    chunk_samples: int = 10_000_000,
    antenna: Optional[AntennaConfig] = None,
    surface: str = "auto",
    max_no_ray_fraction: Optional[float] = None,
    max_samples_per_tx: Optional[int] = None,
    plan: Optional[AntennaPlan] = None,
    scene_edits: Optional[SceneEdits] = None,
) -> TraceResult:
    """Path gain [T, ny, nx] (linear) of every transmitter of ``city`` on its window grid at the UAV altitude.

    SBR with up to ``max_depth`` specular reflections, LoS, and wedge diffraction when
    ``diffraction``; no transmission through walls unless ``refraction``. Every transmitter of
    the sites' :class:`~uav_tl.radio.antenna.AntennaPlan` (``antenna``; default 3 down-tilted
    TR 38.901 sectors per site, ``sectors=0`` one vertical half-wave dipole) radiates
    ``city.tx_power_dbm``: a Sionna ``Transmitter`` with the panel's orientation, the panel a
    ``PlanarArray`` column steered by a shared precoding vector (electrical tilt). Sionna's radio
    map has an isotropic receiver. ``plan``: a plan of one's own instead (e.g. a site database's, with
    its azimuth and tilt errors); ``scene_edits``: a built-in scene as a digital twin holds it
    (:class:`SceneEdits`). Rows of the result follow the plan's order. More than ``chunk_samples``
    rays per station are shot in chunks (seeds ``seed``, ``seed + 1``, ...) and averaged,
    weighted by chunk size. ``materials`` maps "building"/"ground" to a :class:`MaterialModel`
    or to (eps_r, sigma S/m). Maps are not bit-identical between runs: cache them.

    ``surface``: "plane" measures on a flat plane at mean ground + altitude (Sionna's planar
    radio map); "terrain" on a mesh at ground + altitude that follows ``city.ground`` (two
    triangles per cell, area-weighted back onto the grid). Sionna RT 2.2.0 adds (almost) no
    diffracted paths to mesh surfaces, so "auto" takes the plane whenever ``diffraction`` is on,
    and the terrain mesh only without diffraction on varying ground (san_francisco).

    Coverage check: with ``max_no_ray_fraction``, while more than that share of station-cell
    pairs got no ray, another ``samples_per_tx`` rays per station are shot and averaged in, up to
    ``max_samples_per_tx`` in all. Cells no ray reached stay at 0 (the caller fills them).
    """
    if samples_per_tx < 1 or chunk_samples < 1:
        raise ValueError("samples_per_tx and chunk_samples must be positive")
    t0 = time.perf_counter()
    rt, mi, dr = sionna()
    w = city.window
    ny, nx = w.shape
    c = w.cell_size
    plane_z = float(np.mean(city.ground_or_zero)) + city.altitude
    terrain = _use_terrain(city, surface, diffraction)
    center = [w.x0 + nx * c / 2, w.y0 + ny * c / 2, plane_z]
    with tempfile.TemporaryDirectory(prefix="uav_tl_scene_") as workdir:
        scene = load_radio_scene(city, frequency_hz, materials, workdir, scene_edits)
        plan = plan or AntennaPlan(antenna or AntennaConfig(), city.stations)
        scene.tx_array = panel_array(rt, plan)
        scene.rx_array = rt.PlanarArray(num_rows=1, num_cols=1, pattern="iso", polarization="V")
        w_pre = plan.precoding()
        precoding = (mi.Float(w_pre.real.astype(np.float32)), mi.Float(w_pre.imag.astype(np.float32)))
        where = dict(
            center=mi.Point3f(*center),
            orientation=mi.Point3f(0, 0, 0),
            size=mi.Point2f(nx * c, ny * c),
            cell_size=mi.Point2f(c, c),
        )
        if terrain:
            vertices, faces = terrain_surface(w, city.ground_or_zero, city.altitude)
            _write_ply(Path(workdir) / "surface.ply", vertices, faces)
            mesh = mi.load_dict({"type": "ply", "filename": str(Path(workdir) / "surface.ply"), "face_normals": True})
            areas = _triangle_areas(vertices, faces).reshape(ny, nx, 2)
            where = dict(measurement_surface=mesh)
        solver = rt.RadioMapSolver()
        gain = np.zeros((len(plan), ny, nx))
        budget = max(int(max_samples_per_tx or samples_per_tx), int(samples_per_tx))
        sites = sorted({t.site for t in plan.transmitters})
        shot_per_site, chunks = [], 0
        # one site at a time (its sectors together), so a long trace reports its progress per site
        for k, site in enumerate(sites, 1):
            rows = [i for i, t in enumerate(plan.transmitters) if t.site == site]
            names = [f"tx-{i}-site-{site}" for i in rows]
            for i, name in zip(rows, names):
                t = plan.transmitters[i]
                scene.add(
                    rt.Transmitter(
                        name=name,
                        position=mi.Point3f(*t.position),
                        orientation=mi.Point3f(t.yaw, t.pitch, 0.0),
                        power_dbm=float(city.tx_power_dbm),
                    )
                )
            site_gain = np.zeros((len(rows), ny, nx))
            left, chunk, shot = int(samples_per_tx), 0, 0
            while left > 0:
                n = min(left, int(chunk_samples))
                rm = solver(
                    scene,
                    **where,
                    precoding_vec=precoding,
                    samples_per_tx=n,
                    max_depth=int(max_depth),
                    los=True,
                    specular_reflection=True,
                    diffuse_reflection=False,
                    refraction=bool(refraction),
                    diffraction=bool(diffraction),
                    edge_diffraction=False,
                    seed=int(seed) + chunk,
                )
                pg = np.array(rm.path_gain, dtype=np.float64)
                if terrain:
                    pg = (pg.reshape(-1, ny, nx, 2) * areas).sum(-1) / areas.sum(-1)
                if chunk == 0 and k == 1:
                    _check_grid(rm, w, terrain)
                pg = np.where(np.isfinite(pg), pg, 0.0)
                site_gain = (site_gain * shot + pg * n) / (shot + n)
                shot += n
                left -= n
                chunk += 1
                if (
                    left == 0
                    and max_no_ray_fraction is not None
                    and float(np.mean(site_gain <= 0.0)) > max_no_ray_fraction
                    and shot < budget
                ):
                    left = min(int(samples_per_tx), budget - shot)
            for name in names:
                scene.remove(name)
            gain[rows] = site_gain
            shot_per_site.append(shot)
            chunks = max(chunks, chunk)
            log.info(
                "ray tracing %s: site %d/%d done (%d transmitter%s, %.1e rays each, no-ray share %.1f %%), "
                "%.0f s so far",
                city.name,
                k,
                len(sites),
                len(rows),
                "" if len(rows) == 1 else "s",
                shot,
                100 * float(np.mean(site_gain <= 0.0)),
                time.perf_counter() - t0,
            )
    mats = _resolve_materials(materials, frequency_hz)
    settings = {
        "frequency_hz": float(frequency_hz),
        "samples_per_tx": int(samples_per_tx),
        "chunks": chunks,  # per site (the most any site needed)
        "samples_shot_per_tx": int(max(shot_per_site)),  # the most any site needed
        "samples_shot_per_site": [int(n) for n in shot_per_site],
        "max_no_ray_fraction": max_no_ray_fraction,
        "max_depth": int(max_depth),
        "diffraction": bool(diffraction),
        "refraction": bool(refraction),
        "seed": int(seed),
        "scene": city.scene or "extruded footprints",
        **({"scene_edits": scene_edits.summary()} if scene_edits is not None else {}),
        "surface": (
            (
                "terrain-following mesh at ground + altitude"
                + ("; practically no diffraction (sionna-rt 2.2.0)" if diffraction else "")
            )
            if terrain
            else "plane at mean ground + altitude"
        ),
        "plane_z_m": None if terrain else plane_z,
        "altitude_m": float(city.altitude),
        "antenna": plan.as_dict(),
        "receiver": "isotropic (Sionna radio map)",
        "tx_power_dbm": float(city.tx_power_dbm),
        "materials": {role: {"relative_permittivity": e, "conductivity_s_per_m": s} for role, (e, s) in mats.items()},
        "materials_note": "ITU-R P.2040 concrete / medium-dry ground formulas, extrapolated below 1 GHz",
    }
    return TraceResult(
        path_gain=gain,
        no_ray_fraction=float(np.mean(gain <= 0.0)),
        seconds=time.perf_counter() - t0,
        versions=versions(),
        settings=settings,
    )


def panel_array(rt, plan: AntennaPlan):
    """Sionna's transmit array for ``plan``: one vertical column of the plan's elements."""
    return rt.PlanarArray(
        num_rows=plan.rows,
        num_cols=1,
        vertical_spacing=plan.cfg.spacing_wavelengths,
        pattern=plan.pattern,
        polarization="V",
    )
