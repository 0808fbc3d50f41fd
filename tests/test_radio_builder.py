"""From a city to its radio map: cache keys, recovery from a damaged cache file, the analytic
fallback recorded in the provenance, and the SINR/psi derived from a gain map."""

import warnings

import numpy as np
import pytest
from test_city import small_city

from uav_tl.radio import (
    FallbackWarning,
    GainMap,
    GainMapCache,
    RadioConfig,
    RadioMapError,
    builder,
    city_radio_map,
    gain_map_for,
)
from uav_tl.radio.link import noise_power_dbm


@pytest.fixture
def radio(tmp_path):
    return RadioConfig(channel="analytic", cache_dir=str(tmp_path / "cache"))


def test_key_covers_everything_that_determines_the_map(radio):
    city = small_city()
    key = builder.map_key(city, builder.RAYTRACE_MODEL, radio)
    assert builder.map_key(small_city(), builder.RAYTRACE_MODEL, radio) == key  # deterministic
    changed = [
        builder.map_key(small_city(altitude=70.0), builder.RAYTRACE_MODEL, radio),
        builder.map_key(small_city(stations=[[15, 90, 25], [190, 10, 25]]), builder.RAYTRACE_MODEL, radio),
        builder.map_key(city, builder.RAYTRACE_MODEL, RadioConfig(frequency_hz=3.5e9)),
        builder.map_key(city, builder.RAYTRACE_MODEL, RadioConfig(samples_per_tx=10**6)),
        builder.map_key(city, builder.RAYTRACE_MODEL, RadioConfig(diffraction=False)),
        builder.map_key(city, "3gpp-tr36777-uma-av", radio),
    ]
    assert len(set(changed + [key])) == len(changed) + 1
    # noise figure and fading are applied after the gain map, so they share it
    assert builder.map_key(city, builder.RAYTRACE_MODEL, RadioConfig(k_factor=5.0, noise_figure_db=9.0)) == key


def test_cache_hit_and_recovery_from_a_damaged_file(radio):
    city = small_city()
    first = gain_map_for(city, radio)
    cache = GainMapCache(radio.cache_dir)
    path = cache.path(city, builder.map_key(city, "3gpp-tr36777-uma-av", radio))
    assert path.exists()
    assert GainMap.load(path).checksum() == first.checksum()
    path.write_bytes(path.read_bytes()[:200])  # truncated by a crash or a full disk
    with pytest.warns(UserWarning, match="damaged cached radio map"):
        again = gain_map_for(city, radio)
    assert again.checksum() == first.checksum()
    assert GainMap.load(path).checksum() == first.checksum()  # recomputed and rewritten


def test_checksum_catches_a_silently_altered_file(tmp_path, radio):
    gm = gain_map_for(small_city(), radio)
    path = gm.save(tmp_path / "g.npz")
    data = dict(np.load(path))
    data["gain_db"] = data["gain_db"] - 1.0
    np.savez_compressed(path, **data)
    with pytest.raises(RadioMapError, match="checksum"):
        GainMap.load(path)


def test_fallback_is_loud_and_recorded(monkeypatch, tmp_path):
    monkeypatch.setattr("uav_tl.radio.builder.raytracer_available", lambda: (False, "no libLLVM >= 17 (test)"))
    radio = RadioConfig(channel="auto", cache_dir=str(tmp_path))
    with pytest.warns(FallbackWarning, match="ray tracer unavailable"):
        rm = city_radio_map(small_city(), radio)
    assert rm.provenance.channel_model == "3gpp-tr36777-uma-av"
    assert "fallback" in rm.provenance.notes and "no libLLVM" in rm.provenance.notes
    from uav_tl.sionna_runtime import RayTracerUnavailable

    with pytest.raises(RayTracerUnavailable):
        city_radio_map(small_city(), RadioConfig(channel="raytrace", cache_dir=str(tmp_path)))


def test_no_warning_when_analytic_is_asked_for(radio):
    with warnings.catch_warnings():
        warnings.simplefilter("error", FallbackWarning)
        rm = city_radio_map(small_city(), radio)
    assert rm.provenance.notes == ""


def test_sinr_and_psi_from_a_hand_made_gain_map():
    city = small_city()
    ny, nx = city.window.shape
    gain = np.full((2, ny, nx), -100.0)
    gain[1] = -110.0
    gain[0, 3, 4] = np.nan  # no ray: filled with the median of its neighbours (-100 dB)
    gm = GainMap(
        gain_db=gain,
        origin=(0, 0),
        cell_size=5.0,
        altitude=60.0,
        stations=city.stations,
        channel_model="hand",
        frequency_hz=450e6,
    )
    radio = RadioConfig(k_factor=0.0)  # Rayleigh
    rm = builder.radio_map_from_gain(gm, city, radio)
    serving, interf = 10 ** ((30 - 100) / 10), 10 ** ((30 - 110) / 10)
    noise = 10 ** (noise_power_dbm(1e6, 7.0) / 10)
    expected = 10 * np.log10(serving / (interf + noise))
    np.testing.assert_allclose(rm.sinr_db, expected, rtol=1e-5)
    np.testing.assert_allclose(rm.psi, 1 - np.exp(-1 / 10 ** (expected / 10)), rtol=1e-5)
    assert rm.provenance.fading == "rayleigh"
    rician = builder.radio_map_from_gain(gm, city, RadioConfig(k_factor=10.0))
    assert rician.provenance.fading == "rician(K=10)" and (rician.psi < rm.psi).all()


def test_gain_map_rejects_bad_values():
    with pytest.raises(RadioMapError, match="<= 0 dB"):
        GainMap(
            gain_db=np.full((1, 2, 2), 3.0),
            origin=(0, 0),
            cell_size=5,
            altitude=50,
            stations=[[0, 0, 1]],
            channel_model="x",
            frequency_hz=1e9,
        )
    with pytest.raises(RadioMapError, match="expected"):
        GainMap(
            gain_db=np.zeros((2, 2)),
            origin=(0, 0),
            cell_size=5,
            altitude=50,
            stations=[[0, 0, 1]],
            channel_model="x",
            frequency_hz=1e9,
        )


def test_a_failed_build_leaves_the_cache_untouched(radio, monkeypatch):
    city = small_city()
    gain_map_for(city, radio)
    before = {p: p.read_bytes() for p in GainMapCache(radio.cache_dir).root.iterdir()}

    def broken(*args, **kwargs):
        raise RuntimeError("solver crashed")

    monkeypatch.setattr(builder, "analytic_gain_map", broken)
    with pytest.raises(RuntimeError, match="solver crashed"):
        gain_map_for(small_city(altitude=70.0), radio)  # a new key: must be computed, and fails
    after = {p: p.read_bytes() for p in GainMapCache(radio.cache_dir).root.iterdir()}
    assert after == before  # no partial file, nothing overwritten


def test_shipped_maps_match_their_cities():
    """Every shipped gain map belongs to its built-in city at the default radio settings."""

    from uav_tl.cities.catalog import CityConfig, build_city, builtin_names, data_path

    folder = data_path("gain_maps")
    shipped = sorted(folder.glob("*.npz"))
    assert {p.stem for p in shipped} == set(builtin_names())  # every built-in city has its map
    for path in shipped:
        city = build_city(CityConfig(name=path.stem, source="builtin"))
        gm = GainMap.load(path)
        assert gm.gain_db.shape == (3 * len(city.stations), *city.window.shape), path.stem  # 3 sectors per site
        assert (
            builder.shipped_gain_map(
                city, builder.map_key(city, builder.RAYTRACE_MODEL, RadioConfig(), with_versions=False)
            )
            is not None
        ), path.stem
        assert gm.channel_model == "sionna-rt" and gm.info["versions"]["sionna-rt"]
