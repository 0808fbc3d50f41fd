import numpy as np
import pytest

from uav_tl.cities import Area, City, Window
from uav_tl.radio.analytic import CHANNEL_MODEL, a2g_path_loss_db, analytic_path_gain, line_of_sight
from uav_tl.radio.antenna import AntennaConfig, hw_dipole_gain_db

# 200 m x 100 m at 5 m: ny = 20, nx = 40. A wall at x in [95, 105), y in [40, 60) between the
# station at (20, 50) and the UAV cells east of it.
STATION = (20.0, 50.0, 25.0)
BEHIND, BESIDE = (10, 30), (18, 30)  # (iy, ix): cell centres (152.5, 52.5) and (152.5, 92.5)


def wall_city(wall_height: float = 150.0, ground: float = 0.0, altitude: float = 60.0) -> City:
    window = Window(0.0, 0.0, 200.0, 100.0, 5.0)
    heights = np.zeros(window.shape)
    heights[8:12, 19:21] = wall_height
    x, y, z = STATION
    return City(
        name="wall",
        source="hand-made",
        window=window,
        altitude=altitude,
        stations=[[x, y, z + ground], [180.0, 10.0, 25.0 + ground]],
        heights=heights,
        ground=np.full(window.shape, ground),
        launch_area=Area(20.0, 20.0, 20.0, 20.0),
        target_area=Area(180.0, 80.0, 20.0, 20.0),
    )


def test_a_tall_building_blocks_the_cells_behind_it_only():
    los = line_of_sight(wall_city())
    assert los.shape == (2, 20, 40) and los.dtype == bool
    assert not los[0][BEHIND] and los[0][BESIDE]
    assert los[0][10, 4]  # directly above the station
    assert los[0][10, 17]  # in front of the wall
    assert los[1][BEHIND]  # the second station, south-east, has the wall off to its west
    assert not los[0][10, 19:21].any()  # a UAV at 60 m inside the 150 m wall is blocked too


def test_a_low_building_under_the_segment_does_not_block():
    # the segment passes x = 100 m at about 25 + 35 * 80 / 132.5 = 46 m
    assert line_of_sight(wall_city(wall_height=40.0))[0][BEHIND]
    assert not line_of_sight(wall_city(wall_height=50.0))[0][BEHIND]


def test_terrain_lifts_everything_together():
    flat, raised = line_of_sight(wall_city()), line_of_sight(wall_city(ground=120.0))
    np.testing.assert_array_equal(flat, raised)


def test_line_of_sight_rejects_bad_sampling():
    with pytest.raises(ValueError, match="samples_per_100m"):
        line_of_sight(wall_city(), samples_per_100m=0.0)


@pytest.mark.parametrize(
    "d3d, h, los, fc, env, expected",
    [
        (100.0, 100.0, True, 450e6, "urban", 65.0643),  # 28 + 44 + 20 log10(0.45)
        (100.0, 100.0, False, 450e6, "urban", 72.0060),  # -17.5 + 32 * 2 + 20 log10(6 pi)
        (1000.0, 50.0, True, 450e6, "urban", 87.0643),
        (1000.0, 50.0, False, 450e6, "urban", 110.3277),
        (100.0, 100.0, True, 2e9, "urban", 78.0206),
        (100.0, 100.0, True, 450e6, "rural", 66.1060),  # 20.3 * 2 + 20 log10(6 pi)
        (100.0, 100.0, False, 450e6, "rural", 66.1060),  # NLoS formula 62.31 < LoS: floored at LoS
        (1000.0, 50.0, False, 450e6, "rural", 91.4924),
    ],
)
def test_path_loss_at_hand_computed_points(d3d, h, los, fc, env, expected):
    assert float(a2g_path_loss_db(d3d, h, los, fc, env)) == pytest.approx(expected, abs=1e-3)


def test_nlos_is_never_below_los():
    d = np.geomspace(5.0, 4000.0, 50)[:, None]
    h = np.linspace(23.0, 300.0, 20)[None, :]
    for env in ("urban", "rural"):
        assert (a2g_path_loss_db(d, h, False, 450e6, env) >= a2g_path_loss_db(d, h, True, 450e6, env)).all()
    # at short range and high altitude UMa-AV's NLoS formula drops below LoS; the floor applies
    assert float(a2g_path_loss_db(10.0, 300.0, False, 450e6)) == pytest.approx(28 + 22 + 20 * np.log10(0.45))


def test_path_loss_rejects_unknown_environment():
    with pytest.raises(ValueError, match="environment"):
        a2g_path_loss_db(100.0, 100.0, True, 450e6, "suburban")


def test_analytic_path_gain_shape_and_values():
    city = wall_city()
    gain = analytic_path_gain(city, 450e6, antenna=AntennaConfig(sectors=0))  # one dipole per station
    assert gain.shape == (2, 20, 40)
    assert analytic_path_gain(city, 450e6).shape == (6, 20, 40)  # default: three sectors per station
    assert np.isfinite(gain).all() and (gain > 0).all() and (gain < 1).all()
    assert gain[0][BEHIND] < gain[0][BESIDE]  # blocked, although nearer (132.5 m vs 139 m)
    x, y, z = STATION
    d = np.sqrt((152.5 - x) ** 2 + (92.5 - y) ** 2 + (60.0 - z) ** 2)
    theta = np.arccos((60.0 - z) / d)  # the dipole's gain towards the UAV
    want = -float(a2g_path_loss_db(d, 60.0, True, 450e6)) + float(hw_dipole_gain_db(theta))
    assert 10 * np.log10(gain[0][BESIDE]) == pytest.approx(want)
    assert CHANNEL_MODEL == "3gpp-tr36777-uma-av"
