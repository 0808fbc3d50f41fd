"""Link-level maths shared by every channel model: SINR of the serving station, outage probability."""

from __future__ import annotations

import numpy as np
from scipy import stats

BOLTZMANN = 1.380649e-23


def noise_power_dbm(bandwidth_hz: float = 1e6, noise_figure_db: float = 7.0, temperature_k: float = 290.0) -> float:
    """Thermal noise N0 = k T B 10^(NF/10), in dBm."""
    return 10 * np.log10(BOLTZMANN * temperature_k * bandwidth_hz * 1e3) + noise_figure_db


def serving_sinr_db(rx_power_dbm: np.ndarray, noise_dbm: float) -> np.ndarray:
    """SINR (dB) per cell for received powers ``[K, ...]`` (dBm) from K stations.

    The strongest station serves; every other station interferes; thermal noise is added.
    """
    p_mw = 10.0 ** (np.asarray(rx_power_dbm, dtype=np.float64) / 10.0)
    serving = p_mw.max(axis=0)
    interference = p_mw.sum(axis=0) - serving
    return 10.0 * np.log10(serving / (interference + 10.0 ** (noise_dbm / 10.0)))


def outage_probability(sinr_db: np.ndarray, threshold_db: float = 0.0, k_factor: float = 0.0) -> np.ndarray:
    """psi = Pr(|h|^2 * SINR_mean <= threshold) for unit-power small-scale fading h on the serving link.

    ``k_factor = 0`` is Rayleigh fading: psi = 1 - exp(-thr / SINR_mean).
    ``k_factor > 0`` is Rician with that K (linear): 2 (K+1) |h|^2 is non-central chi-square
    with 2 degrees of freedom and non-centrality 2K.
    """
    ratio = 10.0 ** ((threshold_db - np.asarray(sinr_db, dtype=np.float64)) / 10.0)
    if k_factor <= 0.0:
        return -np.expm1(-ratio)
    return stats.ncx2.cdf(2.0 * (k_factor + 1.0) * ratio, df=2, nc=2.0 * k_factor)


def fading_name(k_factor: float) -> str:
    return "rayleigh" if k_factor <= 0.0 else f"rician(K={k_factor:g})"
