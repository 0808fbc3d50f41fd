import numpy as np
import pytest
from conftest import make_map

from uav_tl.radio import RadioMap, RadioMapError, noise_power_dbm, outage_probability, serving_sinr_db


def test_save_load_roundtrip(tmp_path, flat_map):
    flat_map.psi[3, 4] = 0.25
    path = flat_map.save(tmp_path / "m.npz")
    back = RadioMap.load(path)
    np.testing.assert_array_equal(back.psi, flat_map.psi)
    np.testing.assert_array_equal(back.sinr_db, flat_map.sinr_db)
    assert back.provenance == flat_map.provenance
    assert back.origin == flat_map.origin and back.cell_size == 5.0 and back.altitude == 100.0


@pytest.mark.parametrize(
    "field, value, match",
    [
        ("psi", np.full((40, 41), 0.1), "RadioMap.psi: shape"),
        ("psi", np.full((40, 40), 1.5), r"RadioMap.psi: values must lie in \[0, 1\]"),
        ("psi", np.where(np.eye(40) > 0, np.nan, 0.0), "RadioMap.psi: 40 cells are NaN or inf"),
        ("sinr_db", np.full((40, 40), np.inf), "RadioMap.sinr_db: 1600 cells are NaN or inf"),
        ("sinr_db", np.zeros(40), "RadioMap.sinr_db: expected a 2-D grid"),
        ("stations", np.zeros((2, 2)), r"RadioMap.stations: expected shape \[K>=1, 3\]"),
        ("cell_size", -5.0, "RadioMap.cell_size"),
    ],
)
def test_malformed_maps_name_the_field(flat_map, field, value, match):
    kwargs = dict(
        sinr_db=flat_map.sinr_db,
        psi=flat_map.psi,
        origin=flat_map.origin,
        cell_size=5.0,
        altitude=100.0,
        stations=flat_map.stations,
        provenance=flat_map.provenance,
    )
    kwargs[field] = value
    with pytest.raises(RadioMapError, match=match):
        RadioMap(**kwargs)


def test_corrupt_and_foreign_files(tmp_path, flat_map):
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"not a zip file")
    with pytest.raises(RadioMapError, match="unreadable or corrupt"):
        RadioMap.load(bad)
    with pytest.raises(RadioMapError, match="does not exist"):
        RadioMap.load(tmp_path / "missing.npz")


def test_failed_save_keeps_the_old_file(tmp_path, flat_map, monkeypatch):
    path = flat_map.save(tmp_path / "m.npz")
    before = path.read_bytes()

    def boom(*a, **k):
        raise OSError("disk full")

    monkeypatch.setattr(np, "savez_compressed", boom)
    with pytest.raises(OSError):
        flat_map.save(path)
    assert path.read_bytes() == before
    assert [p.name for p in tmp_path.iterdir()] == ["m.npz"]


def test_serving_interference_noise():
    # two stations: -60 dBm and -70 dBm; noise -107 dBm (B = 1 MHz, NF = 7 dB)
    noise = noise_power_dbm(1e6, 7.0)
    assert noise == pytest.approx(-174.0 + 60.0 + 7.0, abs=0.05)
    rx = np.array([[[-60.0]], [[-70.0]]])
    sinr = serving_sinr_db(rx, noise)
    expected = 10 * np.log10(1e-6 / (1e-7 + 10 ** (noise / 10)))
    assert sinr[0, 0] == pytest.approx(expected, abs=1e-6)
    # a lone station is limited by noise only
    assert serving_sinr_db(np.array([[[-90.0]]]), noise)[0, 0] == pytest.approx(-90.0 - noise, abs=1e-6)


def test_rayleigh_and_rician_outage():
    sinr = np.array([-10.0, 0.0, 10.0, 20.0])
    np.testing.assert_allclose(outage_probability(sinr), 1 - np.exp(-(10 ** (-sinr / 10))), rtol=1e-12)
    # Rician with a strong line of sight fades less than Rayleigh at a good mean SINR
    assert outage_probability(np.array([10.0]), k_factor=10.0)[0] < outage_probability(np.array([10.0]))[0]
    # K -> 0 recovers Rayleigh
    np.testing.assert_allclose(outage_probability(sinr, k_factor=1e-9), outage_probability(sinr), rtol=1e-5)


def test_procedural_map_is_valid_and_seeded():
    from uav_tl.radio import procedural_radio_map

    a, b = procedural_radio_map(seed=3), procedural_radio_map(seed=3)
    np.testing.assert_array_equal(a.psi, b.psi)
    assert a.shape == (126, 192)  # the paper's 960 m x 630 m at 5 m
    assert 0.0 < a.psi.mean() < 1.0
    assert a.provenance.channel_model == "procedural-log-distance"
    assert make_map(np.zeros((2, 2))).shape == (2, 2)
