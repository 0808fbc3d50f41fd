"""Station antennas: the TR 38.901 element, the steered column, sector plans, and the same gain in
the analytic channel and in Sionna RT."""

import numpy as np
import pytest

from uav_tl.radio.antenna import AntennaConfig, AntennaPlan, array_factor_db, hw_dipole_gain_db, tr38901_element_gain_db
from uav_tl.sionna_runtime import raytracer_available


def test_tr38901_element_pattern():
    assert tr38901_element_gain_db(np.pi / 2, 0.0) == pytest.approx(8.0)  # boresight: 8 dBi
    assert tr38901_element_gain_db(np.pi / 2, np.deg2rad(32.5)) == pytest.approx(5.0)  # half the 65 deg beam: -3 dB
    assert tr38901_element_gain_db(np.pi / 2, np.pi) == pytest.approx(-22.0)  # 30 dB front-to-back
    assert tr38901_element_gain_db(0.0, 0.0) == pytest.approx(8.0 - 12 * (90 / 65) ** 2)  # straight up: -15 dBi


def test_dipole_and_steered_column():
    assert hw_dipole_gain_db(np.pi / 2) == pytest.approx(2.156, abs=1e-3)
    assert hw_dipole_gain_db(0.0) < -100  # its null points straight up
    plan = AntennaPlan(AntennaConfig(rows=8, electrical_tilt_deg=10.0), np.zeros((1, 3)))
    thetas = np.deg2rad(np.linspace(60, 120, 6001))
    af = array_factor_db(np.cos(thetas), plan.element_z(), plan.precoding())
    assert af.max() == pytest.approx(10 * np.log10(8), abs=1e-3)  # the column adds 9 dB ...
    assert np.rad2deg(thetas[af.argmax()]) == pytest.approx(100.0, abs=0.05)  # ... 10 degrees below the horizon
    assert af[np.abs(np.rad2deg(thetas) - 80.0) < 0.01].max() < 0.0  # and less than an element 10 degrees above it


def test_sector_plan_layout_and_gains():
    sites = np.array([[0.0, 0.0, 25.0], [500.0, 0.0, 25.0]])
    plan = AntennaPlan(AntennaConfig(), sites)
    assert len(plan) == 6 and plan.site_of.tolist() == [0, 0, 0, 1, 1, 1]
    assert np.rad2deg([t.yaw for t in plan.transmitters[:3]]).tolist() == pytest.approx([30.0, 150.0, 270.0])
    # a point 300 m from site 0 at 30 deg and 10 deg below the horizon sees sector 0's main lobe: the
    # column's 9 dB on top of the element's gain 10 deg off its horizon
    d = 300.0
    p = np.array([d * np.cos(np.deg2rad(30)), d * np.sin(np.deg2rad(30)), 25.0 - d * np.tan(np.deg2rad(10))])
    g = plan.gain_db(p[None])[:, 0]
    assert g[0] == pytest.approx(8.0 - 12 * (10 / 65) ** 2 + 10 * np.log10(8), abs=0.01)
    assert g[1] < g[0] - 20 and g[2] < g[0] - 20
    omni = AntennaPlan(AntennaConfig(sectors=0), sites)
    assert len(omni) == 2 and omni.gain_db(np.array([[100.0, 0.0, 25.0]]))[0, 0] == pytest.approx(2.156, abs=1e-3)
    with pytest.raises(ValueError, match="radio.antenna.rows=0 is outside its range >= 1"):
        AntennaPlan(AntennaConfig(rows=0), sites)


def test_mechanical_tilt_points_the_panel_down():
    plan = AntennaPlan(
        AntennaConfig(rows=1, electrical_tilt_deg=0.0, mechanical_tilt_deg=20.0, azimuth_offset_deg=0.0),
        np.zeros((1, 3)),
    )
    down = np.array([[np.cos(np.deg2rad(20)), 0.0, -np.sin(np.deg2rad(20))]])
    assert plan.gain_db(down)[0, 0] == pytest.approx(8.0)


def test_analytic_channel_has_one_map_per_sector(tmp_path):
    from uav_tl.cities.catalog import CityConfig, build_city
    from uav_tl.radio import RadioConfig
    from uav_tl.radio.builder import analytic_gain_map

    city = build_city(CityConfig(name="beijing", source="builtin"))
    gm = analytic_gain_map(city, RadioConfig())
    assert gm.gain_db.shape[0] == 3 * len(city.stations)
    assert gm.info["antenna"]["transmitters"] == 3 * len(city.stations)
    omni = analytic_gain_map(city, RadioConfig(antenna=AntennaConfig(sectors=0)))
    assert omni.gain_db.shape[0] == len(city.stations)


@pytest.mark.skipif(not raytracer_available()[0], reason="Sionna RT cannot run here")
def test_sionna_radiates_the_same_pattern():
    """A site in free space traced by Sionna RT matches the plan's gain plus free-space loss."""
    from uav_tl.radio.raytrace import panel_array
    from uav_tl.sionna_runtime import import_sionna

    rt, mi, dr = import_sionna()
    scene = rt.load_scene()
    scene.frequency = 450e6
    plan = AntennaPlan(AntennaConfig(mechanical_tilt_deg=5.0), np.array([[0.0, 0.0, 25.0]]))
    scene.tx_array = panel_array(rt, plan)
    scene.rx_array = rt.PlanarArray(num_rows=1, num_cols=1, pattern="iso", polarization="V")
    for i, t in enumerate(plan.transmitters):
        scene.add(
            rt.Transmitter(
                name=f"tx{i}",
                position=mi.Point3f(*t.position),
                orientation=mi.Point3f(t.yaw, t.pitch, 0.0),
                power_dbm=30.0,
            )
        )
    w = plan.precoding()
    c, n = 10.0, 60
    rm = rt.RadioMapSolver()(
        scene,
        center=mi.Point3f(0, 0, 100.0),
        orientation=mi.Point3f(0, 0, 0),
        size=mi.Point2f(n * c, n * c),
        cell_size=mi.Point2f(c, c),
        samples_per_tx=10**6,
        precoding_vec=(mi.Float(w.real.astype(np.float32)), mi.Float(w.imag.astype(np.float32))),
        max_depth=0,
        los=True,
    )
    got = 10 * np.log10(np.maximum(np.array(rm.path_gain), 1e-30))
    xs = -n * c / 2 + (np.arange(n) + 0.5) * c
    gx, gy = np.meshgrid(xs, xs)
    pts = np.stack([gx, gy, np.full_like(gx, 100.0)], -1)
    d = np.linalg.norm(pts - plan.sites[0], axis=-1)
    want = plan.gain_db(pts) + 20 * np.log10(3e8 / 450e6 / (4 * np.pi * d))
    diff = (got - want)[np.array(rm.path_gain) > 0]
    assert abs(np.median(diff)) < 0.1 and np.percentile(np.abs(diff), 90) < 1.0
