import numpy as np
import pytest

from uav_tl.radio.link import fill_missing, noise_power_dbm, outage_probability, rx_power_dbm, serving_sinr_db


def test_thermal_noise_is_kTB_times_noise_figure():
    assert noise_power_dbm(1e6, 0.0) == pytest.approx(-113.98, abs=0.01)
    assert noise_power_dbm(1e6, 7.0) == pytest.approx(-106.98, abs=0.01)
    assert noise_power_dbm(2e6, 0.0) - noise_power_dbm(1e6, 0.0) == pytest.approx(10 * np.log10(2))


def test_strongest_station_serves_and_the_others_interfere():
    # two cells, three stations; the strongest is station 0 in cell 0 and station 2 in cell 1
    rx = np.array([[-60.0, -80.0], [-70.0, -70.0], [-80.0, -60.0]])
    sinr = serving_sinr_db(rx, noise_dbm=-100.0)
    expected = 10 * np.log10(1e-6 / (1e-7 + 1e-8 + 1e-10))  # mW
    np.testing.assert_allclose(sinr, [expected, expected])
    assert expected == pytest.approx(9.5821, abs=1e-3)


def test_single_station_sinr_is_snr():
    sinr = serving_sinr_db(np.full((1, 2, 2), -90.0), noise_dbm=-110.0)
    np.testing.assert_allclose(sinr, 20.0)


def test_rayleigh_outage_at_hand_computed_points():
    psi = outage_probability(np.array([0.0, 10.0, -10.0]), threshold_db=0.0)
    np.testing.assert_allclose(psi, [1 - np.exp(-1), 1 - np.exp(-0.1), 1 - np.exp(-10)])
    assert outage_probability(np.array(3.0), threshold_db=3.0) == pytest.approx(0.632121, abs=1e-6)
    assert outage_probability(np.array(13.0), threshold_db=3.0) == pytest.approx(0.0951626, abs=1e-6)


def test_rician_tends_to_a_step_and_k0_is_rayleigh():
    sinr = np.array([-20.0, -3.0, 0.0, 3.0, 20.0])
    rayleigh = outage_probability(sinr, k_factor=0.0)
    np.testing.assert_allclose(outage_probability(sinr, k_factor=1e-9), rayleigh, rtol=1e-6)
    step = outage_probability(np.array([-1.0, 1.0]), k_factor=1e4)
    assert step[0] > 0.999 and step[1] < 1e-3
    assert outage_probability(sinr, k_factor=10.0)[-1] < rayleigh[-1]  # a strong LoS fades less


def test_rx_power_marks_no_ray_as_missing():
    power, missing = rx_power_dbm(np.array([1e-9, 0.0, np.nan, 1e-12]), tx_power_dbm=30.0)
    np.testing.assert_array_equal(missing, [False, True, True, False])
    np.testing.assert_allclose(power[[0, 3]], [-60.0, -90.0])
    assert np.isnan(power[1]) and np.isnan(power[2])
    per_station, _ = rx_power_dbm(np.full((2, 1, 1), 1e-10), np.array([30.0, 20.0])[:, None, None])
    np.testing.assert_allclose(per_station.ravel(), [-70.0, -80.0])


def test_fill_missing_takes_the_median_of_valid_neighbours():
    values = np.array([[1.0, 2.0, 3.0], [4.0, -99.0, 5.0], [6.0, 7.0, 8.0]])
    missing = np.zeros((3, 3), bool)
    missing[1, 1] = True
    filled = fill_missing(values, missing)
    assert filled[1, 1] == 4.5  # median of 1..8
    np.testing.assert_array_equal(filled[~missing], values[~missing])
    corner = np.zeros((3, 3), bool)
    corner[0, 0] = True  # neighbours 2, 4, -99
    assert fill_missing(values, corner)[0, 0] == 2.0


def test_fill_missing_fills_a_3x3_hole_outward():
    values = np.tile(np.arange(5.0), (5, 1))  # value = column index
    missing = np.zeros((5, 5), bool)
    missing[1:4, 1:4] = True
    values[missing] = np.nan
    filled = fill_missing(values, missing)
    # first ring from the known edge, then the centre from the ring (median of 0,0,0,2,2,4,4,4)
    expected_ring = np.array([[0.0, 2.0, 4.0], [0.0, np.nan, 4.0], [0.0, 2.0, 4.0]])
    np.testing.assert_array_equal(np.delete(filled[1:4, 1:4].ravel(), 4), np.delete(expected_ring.ravel(), 4))
    assert filled[2, 2] == 2.0
    with pytest.raises(ValueError, match="still missing after 1 passes"):
        fill_missing(values, missing, max_iter=1)


def test_fill_missing_treats_leading_maps_independently():
    values = np.stack([np.full((4, 4), 1.0), np.full((4, 4), 5.0)])
    missing = np.zeros((2, 4, 4), bool)
    missing[0, :2] = True
    missing[1, :, 3] = True
    filled = fill_missing(values, missing)
    np.testing.assert_array_equal(filled[0], 1.0)
    np.testing.assert_array_equal(filled[1], 5.0)


def test_fill_missing_refuses_an_all_missing_map():
    with pytest.raises(ValueError, match="every cell is missing"):
        fill_missing(np.zeros((3, 3)), np.ones((3, 3), bool))
    missing = np.zeros((2, 3, 3), bool)
    missing[1] = True
    with pytest.raises(ValueError, match=r"every cell of map\(s\) \[\(1,\)\] is missing"):
        fill_missing(np.zeros((2, 3, 3)), missing)
    with pytest.raises(ValueError, match="one shape"):
        fill_missing(np.zeros((3, 3)), np.zeros((3, 4), bool))
