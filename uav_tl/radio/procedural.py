"""Procedural outage maps made in code: a stand-in channel until ray-traced city maps are used.

Stations at 30 dBm on a seeded layout; log-distance path loss from the free-space loss at
1 m, with spatially correlated log-normal shadowing per station (a Gaussian random field)
standing in for building blockage. SINR takes the strongest station as serving, the others
as interference, plus thermal noise; psi follows from the fading model.
"""

from __future__ import annotations

import numpy as np
from scipy.ndimage import gaussian_filter

from uav_tl.radio.link import fading_name, noise_power_dbm, outage_probability, serving_sinr_db
from uav_tl.radio.radio_map import Provenance, RadioMap


def procedural_radio_map(
    width_m: float = 960.0,
    height_m: float = 630.0,
    cell_size: float = 5.0,
    altitude: float = 100.0,
    n_stations: int = 4,
    seed: int = 0,
    frequency_hz: float = 450e6,
    tx_power_dbm: float = 30.0,
    station_height: float = 25.0,
    pathloss_exponent: float = 2.6,
    shadowing_db: float = 8.0,
    shadowing_corr_m: float = 40.0,
    noise_figure_db: float = 7.0,
    bandwidth_hz: float = 1e6,
    k_factor: float = 0.0,
) -> RadioMap:
    if n_stations < 1:
        raise ValueError(f"n_stations must be >= 1, got {n_stations}")
    rng = np.random.default_rng(seed)
    nx, ny = int(round(width_m / cell_size)), int(round(height_m / cell_size))
    xs = (np.arange(nx) + 0.5) * cell_size
    ys = (np.arange(ny) + 0.5) * cell_size
    gx, gy = np.meshgrid(xs, ys)  # [ny, nx]

    # stations: jittered positions spread over the map (one per slot of a coarse grid)
    stations = np.empty((n_stations, 3))
    cols = int(np.ceil(np.sqrt(n_stations * width_m / height_m)))
    rows = int(np.ceil(n_stations / cols))
    slots = rng.permutation(rows * cols)[:n_stations]
    for k, slot in enumerate(slots):
        r, c = divmod(int(slot), cols)
        stations[k, 0] = (c + rng.uniform(0.2, 0.8)) * width_m / cols
        stations[k, 1] = (r + rng.uniform(0.2, 0.8)) * height_m / rows
        stations[k, 2] = station_height

    wavelength = 299_792_458.0 / frequency_hz
    fspl_1m = 20 * np.log10(4 * np.pi / wavelength)
    sigma_cells = shadowing_corr_m / cell_size
    rx = np.empty((n_stations, ny, nx))
    for k in range(n_stations):  # K is a handful of stations; the grid itself is vectorised
        d = np.sqrt((gx - stations[k, 0]) ** 2 + (gy - stations[k, 1]) ** 2 + (altitude - stations[k, 2]) ** 2)
        field = gaussian_filter(rng.standard_normal((ny, nx)), sigma_cells, mode="wrap")
        field *= shadowing_db / max(field.std(), 1e-12)
        rx[k] = tx_power_dbm - (fspl_1m + 10 * pathloss_exponent * np.log10(d)) - field

    sinr = serving_sinr_db(rx, noise_power_dbm(bandwidth_hz, noise_figure_db))
    psi = outage_probability(sinr, 0.0, k_factor)
    return RadioMap(
        sinr_db=sinr,
        psi=psi,
        origin=(0.0, 0.0),
        cell_size=cell_size,
        altitude=altitude,
        stations=stations,
        provenance=Provenance(
            channel_model="procedural-log-distance",
            frequency_hz=frequency_hz,
            samples_per_tx=0,
            fading=fading_name(k_factor),
            notes=f"seed={seed} n={pathloss_exponent} shadowing={shadowing_db}dB/{shadowing_corr_m}m",
        ),
    )
