"""Ray-traced path gain with Sionna RT on a tiny hand-built city, the LLVM set-up, and lazy imports."""

import subprocess
import sys

import numpy as np
import pytest

from uav_tl import sionna_runtime as llvm
from uav_tl.cities import Building, City, Window, rasterise
from uav_tl.radio.antenna import AntennaConfig

AVAILABLE, REASON = llvm.raytracer_available()
needs_raytracer = pytest.mark.skipif(not AVAILABLE, reason=REASON)

STATION_SW = (15.0, 15.0, 10.0)
STATION_NE = (185.0, 135.0, 10.0)
ALTITUDE = 40.0
LOS_CELL = (19, 3)  # (iy, ix): centre (17.5, 97.5), 82.5 m north of the SW station, nothing in between
SHADOW_CELL = (4, 19)  # centre (97.5, 22.5), 82.8 m east of it, behind the 35 m wall
TOWER = (150.0, 20.0, 175.0, 45.0)  # 60 m tall: pokes through the 40 m measurement plane


def box(x0, y0, x1, y1, h):
    return Building(np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], dtype=float), h)


def tiny_city() -> City:
    """200 m x 150 m, a 35 m wall east of the SW station, a 60 m tower, a low block; UAV at 40 m."""
    window = Window(0.0, 0.0, 200.0, 150.0, 5.0)
    buildings = [box(45, 5, 60, 45, 35.0), box(*TOWER, 60.0), box(120, 90, 150, 120, 20.0)]
    heights, _ = rasterise(buildings, window)
    return City(
        "tiny", "procedural", window, ALTITUDE, np.array([STATION_SW, STATION_NE]), heights, buildings=buildings
    )


OMNI = AntennaConfig(sectors=0)  # the geometry tests below use one dipole per station


def block_mean(a, iy, ix, r=1):
    return float(a[iy - r : iy + r + 1, ix - r : ix + r + 1].mean())


@pytest.fixture(scope="module")
def traces():
    from uav_tl.radio.raytrace import trace_path_gain

    city = tiny_city()
    return city, {
        f: trace_path_gain(city, antenna=OMNI, frequency_hz=f, samples_per_tx=100_000, seed=1) for f in (450e6, 900e6)
    }


# the ray tracer --------------------------------------------------------------------------------
@needs_raytracer
def test_shape_finiteness_and_record(traces):
    city, runs = traces
    r = runs[450e6]
    assert r.path_gain.shape == (2, *city.window.shape) == (2, 30, 40)
    assert r.path_gain.dtype == np.float64
    assert np.isfinite(r.path_gain).all() and (r.path_gain >= 0).all()
    reached = r.path_gain > 0
    assert np.isfinite(r.path_gain_db[reached]).all()
    assert (r.path_gain[reached] < 1.0).all()  # passive channel
    assert r.no_ray_fraction == pytest.approx(float(np.mean(~reached)))
    assert 0.0 < r.no_ray_fraction < 0.5
    assert r.settings["frequency_hz"] == 450e6 and r.settings["max_depth"] == 3 and r.settings["diffraction"]
    assert r.settings["plane_z_m"] == ALTITUDE
    assert set(r.versions) == {"sionna-rt", "mitsuba", "drjit"} and r.seconds > 0


@needs_raytracer
def test_orientation_each_station_is_strongest_near_its_own_corner(traces):
    city, runs = traces
    pg = runs[450e6].path_gain
    xs, ys = city.window.cell_centers()
    for k, (sx, sy, _) in enumerate(city.stations):
        iy, ix = np.unravel_index(np.argmax(pg[k]), pg[k].shape)
        assert np.hypot(xs[ix] - sx, ys[iy] - sy) < 60.0, f"station {k}: strongest cell far from the station"
    ny, nx = pg.shape[1:]
    sw, ne = (slice(0, ny // 2), slice(0, nx // 2)), (slice(ny // 2, ny), slice(nx // 2, nx))
    assert pg[0][sw].mean() > 3 * pg[0][ne].mean()
    assert pg[1][ne].mean() > 3 * pg[1][sw].mean()


@needs_raytracer
def test_cells_behind_a_tall_building_get_less_gain_than_line_of_sight(traces):
    city, runs = traces
    pg = runs[450e6].path_gain[0]
    xs, ys = city.window.cell_centers()
    d = lambda iy, ix: np.hypot(xs[ix] - STATION_SW[0], ys[iy] - STATION_SW[1])  # noqa: E731
    assert abs(d(*LOS_CELL) - d(*SHADOW_CELL)) < 2.0
    los, shadow = block_mean(pg, *LOS_CELL), block_mean(pg, *SHADOW_CELL)
    assert shadow > 0, "diffraction over the wall should reach the shadow"
    assert shadow < los / 10, f"shadow {10 * np.log10(shadow):.1f} dB vs LoS {10 * np.log10(los):.1f} dB"
    # cells inside the tower (above the plane) are never reached
    x0, y0, x1, y1 = TOWER
    gx, gy = np.meshgrid(xs, ys)
    inside = (gx > x0) & (gx < x1) & (gy > y0) & (gy < y1)
    assert inside.any() and (runs[450e6].path_gain[:, inside] == 0).all()


@needs_raytracer
def test_frequency_is_honoured(traces):
    """Line of sight scales with wavelength squared: 900 MHz is about 6 dB below 450 MHz."""
    _, runs = traces
    assert runs[900e6].settings["frequency_hz"] == 900e6
    lo, hi = runs[450e6].path_gain[0], runs[900e6].path_gain[0]
    open_area = (slice(12, 30), slice(0, 8))  # x < 40 m, y > 60 m: line of sight from the SW station
    ratio_db = 10 * np.log10(np.median(lo[open_area] / hi[open_area]))
    assert 4.5 < ratio_db < 7.5, ratio_db
    mats = runs[450e6].settings["materials"]
    assert mats["building"]["relative_permittivity"] == pytest.approx(5.24)
    assert mats["building"]["conductivity_s_per_m"] == pytest.approx(0.0462 * 0.45**0.7822)


@needs_raytracer
def test_sectorised_sites_trace_one_map_per_sector(caplog):
    """Three down-tilted sectors per station: one row each, the boresight sector strongest there.
    Sites are traced one at a time, each reported as it is done."""
    from uav_tl.radio.raytrace import trace_path_gain

    city = tiny_city()
    with caplog.at_level("INFO", logger="uav_tl.radio.raytrace"):
        r = trace_path_gain(
            city, samples_per_tx=100_000, diffraction=False, seed=2, antenna=AntennaConfig(azimuth_offset_deg=90.0)
        )
    done = [m for m in caplog.messages if ": site " in m]
    assert [m.split(": site ")[1].split(" done")[0] for m in done] == ["1/2", "2/2"], caplog.messages
    assert "(3 transmitters, 1.0e+05 rays each, no-ray share" in done[0]
    assert r.settings["samples_shot_per_site"] == [100_000, 100_000]
    assert r.path_gain.shape == (6, *city.window.shape)
    assert r.settings["antenna"]["transmitters"] == 6 and r.settings["antenna"]["sectors"] == 3
    # the SW station's sector 0 points north, along the open strip x < 40 m; sector 1 at 210 deg, off the map
    xs, ys = city.window.cell_centers()
    sx, sy, _ = city.stations[0]
    gx, gy = np.meshgrid(xs, ys)
    ahead = (gx < 40.0) & (gy > 60.0)
    assert ahead.sum() > 20 and (r.path_gain[0][ahead] > 0).mean() > 0.5
    assert r.path_gain[0][ahead].sum() > 10.0 * r.path_gain[1][ahead].sum()


@needs_raytracer
def test_samples_are_shot_in_chunks_and_averaged():
    from uav_tl.radio.raytrace import trace_path_gain

    city = tiny_city()
    one = trace_path_gain(city, antenna=OMNI, samples_per_tx=60_000, diffraction=False, seed=3)
    two = trace_path_gain(city, antenna=OMNI, samples_per_tx=60_000, diffraction=False, seed=3, chunk_samples=30_000)
    assert one.settings["chunks"] == 1 and two.settings["chunks"] == 2
    open_area = (slice(12, 30), slice(0, 8))
    ratio = two.path_gain[0][open_area].mean() / one.path_gain[0][open_area].mean()
    assert 0.8 < ratio < 1.25


@needs_raytracer
def test_terrain_mesh_surface_matches_the_plane_on_flat_ground():
    """The mesh radio map (terrain-following surface) reproduces the planar one on flat ground;
    sionna-rt 2.2.0 adds (almost) no diffraction to mesh surfaces, which is why "auto" avoids them.
    If this starts failing on the diffraction lines, Sionna fixed it: let "auto" use the mesh."""
    from uav_tl.radio.raytrace import trace_path_gain

    city = tiny_city()
    plane = trace_path_gain(city, antenna=OMNI, samples_per_tx=50_000, diffraction=False, surface="plane")
    mesh = trace_path_gain(city, antenna=OMNI, samples_per_tx=50_000, diffraction=False, surface="terrain")
    assert mesh.settings["surface"].startswith("terrain") and plane.settings["surface"].startswith("plane")
    np.testing.assert_allclose(mesh.path_gain, plane.path_gain, rtol=1e-3, atol=1e-14)
    with pytest.warns(RuntimeWarning, match="no diffracted paths"):
        mesh_diff = trace_path_gain(city, antenna=OMNI, samples_per_tx=50_000, diffraction=True, surface="terrain")
    plane_diff = trace_path_gain(city, antenna=OMNI, samples_per_tx=50_000, diffraction=True, surface="plane")
    reached = lambda r: float(np.mean(r.path_gain > 0))  # noqa: E731
    assert reached(plane_diff) > reached(plane) + 0.1  # diffraction fills shadows on the plane ...
    assert reached(mesh_diff) < reached(plane) + 0.01  # ... but (almost) not on a mesh surface
    auto = trace_path_gain(city, antenna=OMNI, samples_per_tx=1_000, diffraction=True)
    assert auto.settings["surface"].startswith("plane")


@needs_raytracer
def test_extruded_scene_casts_the_rasterised_heights(tmp_path):
    from uav_tl.cities.sionna_scenes import _first_hit_z
    from uav_tl.radio.raytrace import load_radio_scene, sionna

    _, mi, _ = sionna()
    city = tiny_city()
    scene = load_radio_scene(city, 450e6, workdir=str(tmp_path))
    top = _first_hit_z(scene.mi_scene, mi, city.window)
    np.testing.assert_allclose(top, city.heights, atol=1e-3)


@needs_raytracer
def test_sionna_city_measures_etoile():
    from uav_tl.cities.sionna_scenes import DEFAULT_WINDOWS, sionna_city

    city = sionna_city("etoile")
    f = city.features()
    assert city.source == "sionna" and city.scene == "etoile" and city.ground is None
    assert (city.window.width, city.window.height) == DEFAULT_WINDOWS["etoile"][2:] == (850.0, 630.0)
    assert 0.15 < f.coverage < 0.35 and 12 < f.mean_height < 25 and 45 < f.max_height < 51
    assert f.n_stations == 5
    ix = ((city.stations[:, 0] - city.window.x0) // 5).astype(int)
    iy = ((city.stations[:, 1] - city.window.y0) // 5).astype(int)
    assert (city.heights[iy, ix] == 0).all()


@needs_raytracer
def test_sionna_city_separates_terrain_from_buildings():
    from uav_tl.cities.sionna_scenes import sionna_city

    city = sionna_city("san_francisco")
    assert city.ground is not None and np.ptp(city.ground) > 30  # hills
    assert city.features().max_height < 110  # above terrain, not above sea level (the scene tops at 170 m)
    np.testing.assert_allclose(
        city.stations[:, 2] - 25.0,
        city.ground[
            ((city.stations[:, 1] - city.window.y0) // 5).astype(int),
            ((city.stations[:, 0] - city.window.x0) // 5).astype(int),
        ],
        atol=1e-4,
    )


# geometry without the ray tracer ----------------------------------------------------------------
def test_extruded_buildings_are_closed_outward_meshes():
    pytest.importorskip("shapely")
    from uav_tl.radio.raytrace import extrude_buildings

    l_shape = Building(np.array([[0, 0], [30, 0], [30, 10], [10, 10], [10, 25], [0, 25]], dtype=float), 12.0, base=3.0)
    buildings = [box(50, 0, 70, 20, 40.0), l_shape]
    v, f = extrude_buildings(buildings)
    edges = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    directed = {tuple(e) for e in edges}
    assert len(directed) == len(edges) and all((b, a) in directed for a, b in directed)  # closed, manifold
    a, b, c = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
    volume = np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6.0  # > 0 only if normals point outward
    assert volume == pytest.approx(sum(x.area_m2 * x.height for x in buildings))
    assert v[:, 2].min() == 0.0 and v[:, 2].max() == 40.0


def test_terrain_surface_has_two_upward_triangles_per_cell():
    from uav_tl.radio.raytrace import terrain_surface

    window = Window(10.0, 20.0, 30.0, 20.0, 5.0)
    ny, nx = window.shape
    ground = np.add.outer(np.arange(ny) * 2.0, np.arange(nx) * 1.0)  # rises north and east
    v, f = terrain_surface(window, ground, 50.0)
    assert v.shape == ((ny + 1) * (nx + 1), 3) and f.shape == (2 * ny * nx, 3)
    a, b, c = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
    assert (np.cross(b - a, c - a)[:, 2] > 0).all()
    centroids = ((a + b + c) / 3).reshape(ny, nx, 2, 3).mean(axis=2)
    xs, ys = window.cell_centers()
    np.testing.assert_allclose(centroids[..., 0], np.broadcast_to(xs, (ny, nx)))
    np.testing.assert_allclose(centroids[..., 1], np.broadcast_to(ys[:, None], (ny, nx)))
    np.testing.assert_allclose(centroids[1:-1, 1:-1, 2], ground[1:-1, 1:-1] + 50.0)


# LLVM set-up and lazy imports ---------------------------------------------------------------------
@pytest.fixture
def no_llvm(monkeypatch):
    monkeypatch.setattr(llvm, "SEARCH_GLOBS", ())
    monkeypatch.setattr(llvm, "DPKG_PACKAGES", ())
    monkeypatch.delitem(sys.modules, "drjit", raising=False)  # as if drjit were not imported yet
    monkeypatch.delenv(llvm.ENV_VAR, raising=False)
    return monkeypatch


def test_configure_llvm_names_the_fix_when_nothing_is_found(no_llvm):
    with pytest.raises(llvm.RayTracerUnavailable) as err:
        llvm.configure_llvm()
    msg = str(err.value)
    assert "\n" not in msg and "apt-get install libllvm19" in msg and "DRJIT_LIBLLVM_PATH" in msg
    no_llvm.setenv(llvm.ENV_VAR, "/nonexistent/libLLVM.so.19.1")
    with pytest.raises(llvm.RayTracerUnavailable, match="does not exist.*libllvm19"):
        llvm.configure_llvm()
    ok, reason = llvm.raytracer_available()
    assert not ok and "libllvm19" in reason


def test_configure_llvm_respects_the_user_and_refuses_llvm15(no_llvm, tmp_path):
    custom = tmp_path / "libLLVM.so"
    custom.write_bytes(b"")
    no_llvm.setenv(llvm.ENV_VAR, str(custom))
    assert llvm.configure_llvm() == str(custom)
    old = tmp_path / "libLLVM-15.so.1"
    old.write_bytes(b"")
    no_llvm.setenv(llvm.ENV_VAR, str(old))
    with pytest.raises(llvm.RayTracerUnavailable, match="LLVM 15"):
        llvm.configure_llvm()


def test_find_libllvm_prefers_a_new_enough_version(no_llvm, tmp_path):
    for name in ("libLLVM-15.so.1", "libLLVM.so.19.1"):
        (tmp_path / name).write_bytes(b"")
    no_llvm.setattr(llvm, "SEARCH_GLOBS", (str(tmp_path / "libLLVM*"),))
    assert llvm.find_libllvm() == str(tmp_path / "libLLVM.so.19.1")
    assert llvm.configure_llvm() == str(tmp_path / "libLLVM.so.19.1")
    assert llvm.llvm_version("/usr/lib/llvm-19/lib/libLLVM.so") == 19


def test_importing_the_radio_package_does_not_import_the_ray_tracer():
    code = (
        "import sys, uav_tl.radio, uav_tl.radio.raytrace, uav_tl.sionna_runtime, uav_tl.cities.sionna_scenes\n"
        "uav_tl.sionna_runtime.raytracer_available()\n"
        "print(sorted({m.split('.')[0] for m in sys.modules} & {'mitsuba', 'drjit', 'sionna'}))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip().splitlines()[-1] == "[]"
