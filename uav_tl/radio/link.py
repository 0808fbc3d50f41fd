"""Link-level maths shared by every channel model: received power, missing-cell filling, SINR of the
serving station, outage probability."""

from __future__ import annotations

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view
from scipy import stats

BOLTZMANN = 1.380649e-23


def noise_power_dbm(bandwidth_hz: float = 1e6, noise_figure_db: float = 7.0, temperature_k: float = 290.0) -> float:
    """Thermal noise N0 = k T B 10^(NF/10), in dBm."""
    return 10 * np.log10(BOLTZMANN * temperature_k * bandwidth_hz * 1e3) + noise_figure_db


def rx_power_dbm(path_gain: np.ndarray, tx_power_dbm: float | np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Received power (dBm) for linear path gains; returns ``(power_dbm, missing)``.

    A gain that is not positive (or NaN: no ray reached the cell) is marked missing and its power is NaN.
    ``tx_power_dbm`` is a scalar or broadcasts against ``path_gain`` (e.g. ``[K, 1, 1]`` per station).
    """
    gain = np.asarray(path_gain, dtype=np.float64)
    missing = ~(gain > 0.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        power = np.asarray(tx_power_dbm, dtype=np.float64) + 10.0 * np.log10(np.where(missing, np.nan, gain))
    return power, missing


def fill_missing(values: np.ndarray, missing: np.ndarray, max_iter: int | None = None) -> np.ndarray:
    """Fill the cells flagged in ``missing`` with the median of their valid 8-neighbours (docs/method.md §1.4).

    Arrays are ``[..., ny, nx]``; each leading index (e.g. a station) is an independent map. Holes
    wider than one cell fill ring by ring from their edge, each pass using only values known before
    it. Raises ValueError when a whole map is missing, or when ``max_iter`` passes leave cells unfilled.
    """
    out = np.array(values, dtype=np.float64)
    if out.ndim < 2 or np.shape(missing) != out.shape:
        raise ValueError(
            f"fill_missing expects values and mask of one shape [..., ny, nx], got {out.shape} and {np.shape(missing)}"
        )
    missing = np.array(missing, dtype=bool)
    all_missing = missing.all(axis=(-2, -1))
    if all_missing.any():
        where = "" if out.ndim == 2 else f" of map(s) {[tuple(map(int, i)) for i in np.argwhere(all_missing)][:5]}"
        raise ValueError(f"fill_missing: every cell{where} is missing; there is no neighbour to fill from")
    out[missing] = np.nan
    passes = 0
    while missing.any():
        if max_iter is not None and passes >= max_iter:
            raise ValueError(f"fill_missing: {int(missing.sum())} cells still missing after {max_iter} passes")
        pad = [(0, 0)] * (out.ndim - 2) + [(1, 1), (1, 1)]
        windows = sliding_window_view(np.pad(out, pad, constant_values=np.nan), (3, 3), axis=(-2, -1))
        has_valid = missing & (~np.isnan(windows)).any(axis=(-2, -1))  # a missing centre is NaN itself
        neighbours = windows[has_valid].reshape(-1, 9)
        out[has_valid] = np.nanmedian(neighbours, axis=1)
        missing &= ~has_valid
        passes += 1
    return out


def serving_sinr_db(rx_power_dbm: np.ndarray, noise_dbm: float, load: float = 1.0) -> np.ndarray:
    """SINR (dB) per cell for received powers ``[K, ...]`` (dBm) from K transmitters.

    The strongest transmitter serves; every other one interferes, scaled by ``load`` (the share
    of its resources a neighbouring cell has in use: 1 is full buffer); thermal noise is added.
    """
    if not 0.0 <= load <= 1.0:
        raise ValueError(f"load must lie in [0, 1], got {load}")
    p_mw = 10.0 ** (np.asarray(rx_power_dbm, dtype=np.float64) / 10.0)
    serving = p_mw.max(axis=0)
    interference = load * (p_mw.sum(axis=0) - serving)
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
