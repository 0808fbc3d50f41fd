"""City geometry, feature measurement on hand-made geometry, and the one-line errors for bad cities."""

import numpy as np
import pytest

from uav_tl.cities import (
    Area,
    Building,
    City,
    CityError,
    GeometryError,
    Window,
    measure_features,
    place_stations,
    rasterise,
)
from uav_tl.cities.catalog import CityConfig, build_city, builtin_names


def box(x0, y0, x1, y1, h, base=0.0):
    return Building([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], h, base)


def small_city(**kw):
    window = Window(0, 0, 200, 100, 5)
    buildings = kw.pop("buildings", [box(20, 20, 60, 60, 10.0), box(100, 0, 120, 100, 30.0)])
    heights, _ = rasterise(buildings, window)
    args = dict(
        name="hand",
        source="test",
        window=window,
        altitude=60.0,
        stations=[[10, 90, 25], [190, 10, 25]],
        heights=heights,
        buildings=buildings,
        launch_area=Area(30, 80, 20, 20),
        target_area=Area(170, 50, 40, 40),
    )
    args.update(kw)
    return City(**args)


def test_features_of_hand_made_geometry():
    # 40 m x 40 m at 10 m (64 cells) and 20 m x 100 m at 30 m (80 cells) on a 40 x 20 cell grid
    f = small_city().features()
    assert f.area_m2 == 200 * 100
    assert f.coverage == pytest.approx((64 + 80) / 800)
    assert f.mean_height == pytest.approx((64 * 10 + 80 * 30) / 144)
    assert f.max_height == 30.0
    assert (f.n_stations, f.uav_altitude) == (2, 60.0)


def test_rasterise_triangle_and_overlap():
    window = Window(0, 0, 40, 40, 1)
    tri = Building([[0, 0], [40, 0], [0, 40]], 5.0)  # half the square; centres on the diagonal are outside
    heights, _ = rasterise([tri, box(0, 0, 10, 10, 20.0)], window)
    assert (heights > 0).sum() == sum(1 for i in range(40) for j in range(40) if i + j + 1 < 40)
    assert heights[:10, :10].max() == 20.0 and heights[:10, :10].min() == 20.0  # tallest wins where they overlap


def test_measure_features_ignores_sub_threshold_noise():
    h = np.zeros((10, 10))
    h[0, 0] = 0.2  # mesh noise, not a building
    h[5, 5] = 12.0
    f = measure_features(h, 5.0, 1, 50.0)
    assert f.coverage == pytest.approx(0.01) and f.mean_height == 12.0


def test_stations_spread_on_streets_and_deterministic():
    city = small_city()
    a = place_stations(city.heights, city.window, 4, seed=3, margin_m=5)
    b = place_stations(city.heights, city.window, 4, seed=3, margin_m=5)
    np.testing.assert_array_equal(a, b)
    ix = ((a[:, 0] - 0) / 5).astype(int)
    iy = ((a[:, 1] - 0) / 5).astype(int)
    assert (city.heights[iy, ix] == 0).all()
    assert len({tuple(p) for p in a[:, :2]}) == 4


@pytest.mark.parametrize(
    "kw, message",
    [
        (dict(altitude=30.0), "UAV altitude 30 m is outside [40, 200] m"),
        (dict(altitude=250.0), "outside [40, 200] m"),
        (dict(stations=[[10, 90, 25], [500, 10, 25]]), "station 1 at (500, 10) m lies outside the map"),
        (dict(heights=np.zeros((20, 40)), buildings=[]), "holds no buildings"),
        (dict(heights=np.zeros((5, 5))), "height raster has shape"),
        (dict(target_area=Area(190, 50, 40, 40)), "target area"),
    ],
)
def test_bad_cities_get_one_line_errors(kw, message):
    with pytest.raises(CityError) as err:
        small_city(**kw)
    assert message in str(err.value) and "\n" not in str(err.value)


def test_footprint_that_is_not_a_polygon():
    for fp in ([[0, 0], [1, 1]], [[0, 0], [1, 1], [2, 2]], [[0, 0], [np.nan, 1], [2, 0]]):
        with pytest.raises(GeometryError):
            Building(fp, 10.0)
    with pytest.raises(GeometryError, match="height"):
        box(0, 0, 1, 1, -3.0)


def test_city_file_round_trip(tmp_path):
    city = small_city()
    back = City.load(city.save(tmp_path / "c.npz"))
    assert back.fingerprint() == city.fingerprint()
    assert back.features() == city.features()
    (tmp_path / "bad.npz").write_bytes(b"garbage")
    with pytest.raises(CityError, match="unreadable or corrupt"):
        City.load(tmp_path / "bad.npz")


def test_fingerprint_changes_with_what_a_map_depends_on():
    base = small_city().fingerprint()
    assert small_city(altitude=61.0).fingerprint() != base
    assert small_city(stations=[[10, 90, 25], [190, 15, 25]]).fingerprint() != base


def test_unknown_city_name_lists_the_choices():
    with pytest.raises(CityError) as err:
        build_city(CityConfig(name="atlantis", source="builtin"))
    assert "unknown city 'atlantis'" in str(err.value) and "york" in str(err.value)
    assert {"york", "ottawa", "munich", "synthetic_average"} <= set(builtin_names())


def test_builtin_twin_overrides():
    city = build_city(CityConfig(name="york", source="builtin", altitude=80.0, n_stations=5))
    assert city.altitude == 80.0 and len(city.stations) == 5
    with pytest.raises(CityError, match="outside"):
        build_city(CityConfig(name="york", source="builtin", altitude=20.0))
