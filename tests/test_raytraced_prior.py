"""The ray-traced prior (``env.prior=raytraced``): the operator's digital twin of a city, ray traced
with Sionna RT as the truth is, from what the operator knows (docs/twin-raytraced.md). It is
registered; its twin drops the small buildings, gives the untagged ones the default height and the
others whole storeys; it is cached under a key that changes with every error; it builds on a tiny
city on the truth's grid; and it is refused in one line where it cannot be made."""

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from uav_tl import CONF_DIR, sionna_runtime
from uav_tl.cities import Building, City, CityError, Window, rasterise
from uav_tl.cities.catalog import CityConfig
from uav_tl.env import WorldConfig
from uav_tl.radio import PRIORS, RadioConfig, city_map_for, city_radio_map
from uav_tl.radio.antenna import AntennaConfig
from uav_tl.radio.builder import prior_map
from uav_tl.radio.config import TwinErrors
from uav_tl.radio.twin import building_draws, raytraced_prior, raytraced_prior_key, twin_city, twin_heights
from uav_tl.ranges import range_errors

AVAILABLE, REASON = sionna_runtime.raytracer_available()
needs_raytracer = pytest.mark.skipif(not AVAILABLE, reason=REASON)
SHADOWING = CityConfig(name="synthetic_small", width_m=480, height_m=320, n_stations=3, map_seed=2)
TINY_CFG = CityConfig(name="tiny_twin", source="procedural")  # what prior_map reads of it: its name


def box(x0, y0, x1, y1, h):
    return Building(np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], dtype=float), h)


def tiny_city() -> City:
    """200 m x 150 m: a 35 m wall, a 60 m tower, a 20 m block and a 6 m x 5 m shed; UAV at 40 m."""
    window = Window(0.0, 0.0, 200.0, 150.0, 5.0)
    buildings = [
        box(45, 5, 60, 45, 35.0),
        box(150, 20, 175, 45, 60.0),
        box(120, 90, 150, 120, 20.0),
        box(80, 100, 86, 105, 4.0),
    ]
    heights, _ = rasterise(buildings, window)
    stations = np.array([[15.0, 15.0, 10.0], [185.0, 135.0, 10.0]])
    return City("tiny_twin", "procedural", window, 40.0, stations, heights, buildings=buildings)


def tiny_radio(tmp_path, **twin) -> RadioConfig:
    return RadioConfig(
        cache_dir=str(tmp_path),
        antenna=AntennaConfig(sectors=0),
        twin_errors=TwinErrors(samples_per_tx=20_000, **twin),
    )


def test_the_registry_and_the_world_config_know_it():
    assert "raytraced" in PRIORS.names()
    assert PRIORS.get("raytraced") is raytraced_prior
    assert not range_errors(WorldConfig(prior="raytraced")) and range_errors(WorldConfig(prior="raytrace"))
    assert "prior: analytic" in (Path(CONF_DIR) / "env" / "twin.yaml").read_text()  # not the default


def test_the_twin_drops_small_buildings_and_knows_heights_in_storeys_or_not_at_all():
    city, errors = tiny_city(), TwinErrors()
    twin, edits, summary = twin_city(city, errors)
    assert edits is None and twin.window == city.window and np.array_equal(twin.stations, city.stations)
    assert len(twin.buildings) == 3  # the 30 m2 shed is not in the twin
    assert summary["buildings"] == 4 and summary["dropped_small"] == 1
    draws = building_draws(city.name, 4, errors)
    for b, d, t in zip(city.buildings[:3], draws[:3], twin.buildings):
        np.testing.assert_array_equal(b.footprint, t.footprint)
        want = errors.default_height_m if d < errors.untagged_share else 3.0 * max(1, round(b.height / 3.0))
        assert t.height == pytest.approx(want)
    assert summary["default_height"] + summary["whole_storeys"] == 3
    assert np.array_equal(draws, building_draws(city.name, 4, errors))  # the same twin in every run
    h = twin_heights(np.array([1.0, 10.0, 31.6]), np.array([0.9, 0.9, 0.1]), errors)
    np.testing.assert_allclose(h, [3.0, 9.0, 9.0])  # one storey at least; 10 m is 3 storeys; untagged: 9 m
    with pytest.raises(ValueError, match="min_footprint_m2"):
        twin_city(city, TwinErrors(min_footprint_m2=1e6))


def test_its_key_changes_with_every_error(tmp_path):
    city, radio = tiny_city(), tiny_radio(tmp_path)
    base = raytraced_prior_key(city, radio)
    assert base == raytraced_prior_key(city, tiny_radio(tmp_path))
    changed = [
        dataclasses.replace(radio, twin_errors=dataclasses.replace(radio.twin_errors, **{k: v}))
        for k, v in (
            ("min_footprint_m2", 10.0),
            ("untagged_share", 0.2),
            ("default_height_m", 12.0),
            ("level_height_m", 3.5),
            ("generic_material", False),
            ("samples_per_tx", 40_000),
            ("seed", 1),
        )
    ]
    changed += [
        dataclasses.replace(radio, prior_errors=dataclasses.replace(radio.prior_errors, **{k: v}))
        for k, v in (("azimuth_deg", 0.0), ("tilt_bias_deg", 0.0), ("tilt_deg", 1.0), ("seed", 3))
    ]
    changed += [dataclasses.replace(radio, max_depth=2), dataclasses.replace(radio, frequency_hz=900e6)]
    keys = [raytraced_prior_key(city, r) for r in changed]
    assert base not in keys and len(set(keys)) == len(keys)


def test_it_is_refused_in_one_line_without_geometry(tmp_path):
    with pytest.raises(ValueError, match="no geometry to ray-trace") as err:
        city_map_for(SHADOWING, RadioConfig(cache_dir=str(tmp_path)), prior="raytraced")
    assert "\n" not in str(err.value) and "env.prior=analytic" in str(err.value)
    saved = tmp_path / "map.npz"
    city_map_for(SHADOWING, RadioConfig(cache_dir=str(tmp_path))).radio_map.save(saved)
    from_file = CityConfig(name="saved_map", source="file", radio_map_file=str(saved))
    with pytest.raises(ValueError, match="no geometry to ray-trace"):
        city_map_for(from_file, RadioConfig(cache_dir=str(tmp_path)), prior="raytraced")


def test_it_fails_in_one_line_where_the_ray_tracer_cannot_run(tmp_path, monkeypatch):
    city, radio = tiny_city(), tiny_radio(tmp_path)
    truth = city_radio_map(city, dataclasses.replace(radio, channel="analytic"))
    reason = "no libLLVM >= 17 found for Dr.Jit: install LLVM"
    monkeypatch.setattr("uav_tl.radio.twin.raytracer_available", lambda: (False, reason))
    with pytest.raises(sionna_runtime.RayTracerUnavailable) as err:
        prior_map("raytraced", TINY_CFG, city, truth, radio)
    assert reason in str(err.value) and "raytraced" in str(err.value) and "\n" not in str(err.value)


def test_a_built_in_scene_is_edited_as_its_twin_has_it():
    from uav_tl.cities.catalog import build_city
    from uav_tl.cities.sionna_scenes import scene_buildings, scene_path
    from uav_tl.radio.raytrace import builtin_scene_xml

    try:
        scene_path("etoile")  # the scene's meshes (found without importing sionna)
    except CityError as err:
        pytest.skip(str(err))
    city, errors = build_city(CityConfig(name="etoile", source="builtin")), TwinErrors()
    twin, edits, summary = twin_city(city, errors)
    assert twin is city and summary["dropped_small"] > 0 and summary["default_height"] > 0
    found = scene_buildings("etoile")
    small = [b for b in found if b.plan_area_m2 < errors.min_footprint_m2]
    assert edits.dropped == frozenset(s for b in small for s in b.shape_ids)
    tall = max(found, key=lambda b: b.height_m)
    base, factor = edits.stretched[tall.shape_ids[0]]
    assert base == tall.base_m and factor * tall.height_m in (errors.default_height_m, 3.0 * round(tall.height_m / 3))
    xml = builtin_scene_xml("etoile", {"building": (5.0, 0.01), "ground": (5.0, 0.01)}, edits=edits)
    assert all(f'id="{s}"' not in xml for s in edits.dropped) and xml.count('name="to_world"') == len(edits.stretched)


@needs_raytracer
@pytest.mark.slow
def test_it_builds_on_a_tiny_city_on_the_truths_grid_and_is_cached(tmp_path):
    city, radio = tiny_city(), tiny_radio(tmp_path)
    truth = city_radio_map(city, dataclasses.replace(radio, channel="analytic"))
    prior = prior_map("raytraced", TINY_CFG, city, truth, radio)
    assert prior.shape == truth.shape and prior.origin == truth.origin and prior.cell_size == truth.cell_size
    np.testing.assert_array_equal(prior.stations, truth.stations)
    assert prior.extra["prior"] == "raytraced" and "not the map the UAV flies through" in prior.extra["note"]
    assert prior.provenance.channel_model == "sionna-rt" and prior.provenance.fading == truth.provenance.fading
    gm = prior.extra["gain_map"]
    assert gm["origin"] == "traced now" and gm["twin"]["dropped_small"] == 1
    assert (
        gm["settings"]["samples_shot_per_tx"] == 20_000
        and gm["settings"]["materials"]["ground"] == (gm["settings"]["materials"]["building"])
    )
    assert 0.0 <= prior.extra["no_ray_fraction"] < 0.5 and np.isfinite(prior.psi).all()
    again = prior_map("raytraced", TINY_CFG, city, truth, radio)
    assert again.extra["gain_map"]["origin"] == "cache"
    np.testing.assert_array_equal(again.psi, prior.psi)
