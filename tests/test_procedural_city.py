from dataclasses import replace

import numpy as np
import pytest

from uav_tl.cities.city import CityError
from uav_tl.cities.features import CityFeatures
from uav_tl.cities.procedural import (
    PAPER_CITIES,
    TWIN_ALTITUDES,
    average_city,
    procedural_city,
    synthetic_average,
    twin_city,
    twin_targets,
)

LIBRARY = ("birmingham", "manchester", "london", "rosslyn")


def assert_hits(city, target: CityFeatures, rel: float = 0.02) -> None:
    got = city.features()
    for key in ("area_m2", "coverage", "mean_height", "max_height"):
        assert getattr(got, key) == pytest.approx(getattr(target, key), rel=rel), key
    assert got.n_stations == target.n_stations
    assert got.uav_altitude == target.uav_altitude


@pytest.mark.parametrize("name", sorted(PAPER_CITIES))
def test_paper_twin_hits_its_targets(name):
    city = twin_city(name)
    assert city.source == "procedural" and city.name == name
    assert_hits(city, twin_targets(name))
    assert city.meta["targets"] == twin_targets(name).as_dict()
    want = replace(PAPER_CITIES[name], uav_altitude=TWIN_ALTITUDES.get(name, PAPER_CITIES[name].uav_altitude))
    assert twin_targets(name) == want  # the paper's table, but for the documented altitude changes
    assert abs(city.meta["layout"]["area_error"]) <= 0.02


def test_paper_table_is_spec_section_7():
    york = PAPER_CITIES["york"]
    assert set(PAPER_CITIES) == {"birmingham", "manchester", "york", "beijing", "london", "rosslyn", "ottawa"}
    assert (york.coverage, york.n_stations, york.uav_altitude) == (0.4918, 8, 50.0)


def test_synthetic_average_of_the_library_is_generated():
    features = [PAPER_CITIES[k] for k in LIBRARY]
    target = synthetic_average(features)
    assert_hits(average_city("average", features, seed=1), target)


def test_synthetic_average_by_hand():
    a = CityFeatures(1e6, 0.4, 10.0, 50.0, 4, 60.0)  # 4 stations / km^2
    b = CityFeatures(5e5, 0.6, 20.0, 100.0, 5, 100.0)  # 10 stations / km^2
    avg = synthetic_average([a, b])
    assert (avg.area_m2, avg.mean_height, avg.max_height, avg.uav_altitude) == (7.5e5, 15.0, 75.0, 80.0)
    assert avg.coverage == pytest.approx(0.5)
    assert avg.n_stations == 4  # pooled density 9 stations / 1.5 km^2 times mean area 0.75 km^2 = 4.5 -> 4
    sparse = [CityFeatures(1e6, 0.5, 10.0, 20.0, 1, 50.0), CityFeatures(1e6, 0.5, 10.0, 20.0, 0, 50.0)]
    assert synthetic_average(sparse).n_stations == 1  # never fewer than one station
    with pytest.raises(CityError):
        synthetic_average([])


def test_same_seed_same_city_other_seed_other_layout():
    a, b, c = twin_city("york", seed=3), twin_city("york", seed=3), twin_city("york", seed=4)
    np.testing.assert_array_equal(a.heights, b.heights)
    np.testing.assert_array_equal(a.stations, b.stations)
    assert not np.array_equal(a.heights > 0, c.heights > 0)
    assert_hits(c, PAPER_CITIES["york"])


def test_stations_stand_on_streets():
    city = twin_city("london")
    c = city.window.cell_size
    ix = ((city.stations[:, 0] - city.window.x0) / c).astype(int)
    iy = ((city.stations[:, 1] - city.window.y0) / c).astype(int)
    assert (city.heights[iy, ix] == 0).all()
    np.testing.assert_allclose(city.stations[:, 2], 25.0)


def test_footprints_rasterise_to_the_height_raster():
    city = twin_city("rosslyn")
    cells = sum(b.area_m2 for b in city.buildings) / city.window.cell_size**2
    assert cells == pytest.approx((city.heights > 0).sum())
    assert max(b.height for b in city.buildings) == pytest.approx(PAPER_CITIES["rosslyn"].max_height)


def test_random_targets_are_met():
    rng = np.random.default_rng(0)
    for seed in range(12):
        mean = rng.uniform(4.0, 40.0)
        target = CityFeatures(
            rng.uniform(3.2e5, 1.5e6),
            rng.uniform(0.1, 0.85),
            mean,
            mean * rng.uniform(1.2, 10.0),
            int(rng.integers(1, 12)),
            rng.uniform(40.0, 200.0),
        )
        assert_hits(procedural_city(f"random{seed}", target, seed=seed), target)


@pytest.mark.parametrize(
    "change",
    [
        dict(coverage=0.95),
        dict(coverage=0.0),
        dict(max_height=5.0),
        dict(mean_height=1.0),
        dict(uav_altitude=20.0),
        dict(n_stations=0),
        dict(area_m2=3e5, coverage=0.05, mean_height=2.0, max_height=3000.0),
    ],
)
def test_unreachable_targets_raise(change):
    with pytest.raises(CityError):
        procedural_city("bad", replace(PAPER_CITIES["york"], **change))


def test_unknown_twin_lists_the_names():
    with pytest.raises(CityError, match="york"):
        twin_city("paris")
