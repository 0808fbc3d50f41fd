"""Analytic ground-to-air channel: building-map line of sight plus 3GPP TR 36.777 aerial-UE path loss.

The paper's synthetic training cities use this kind of model instead of ray tracing (docs/method.md §1.4;
here it is ``radio=analytic`` and the fallback of ``radio=auto``): each station's
link to the UAV at every grid cell is LoS when the straight segment clears every building of
the city's height raster, and NLoS otherwise; the path loss then follows TR 36.777 Annex B.
"""

from __future__ import annotations

import numpy as np

from uav_tl.cities.city import City
from uav_tl.radio.antenna import AntennaConfig, AntennaPlan

CHANNEL_MODEL = "3gpp-tr36777-uma-av"
CHANNEL_MODELS = {"urban": CHANNEL_MODEL, "rural": "3gpp-tr36777-rma-av"}
MIN_DISTANCE_M = 1.0  # the log-distance formulas are clamped below this 3-D distance


def line_of_sight(city: City, samples_per_100m: float | None = None, chunk: int = 64) -> np.ndarray:
    """Bool [K, ny, nx]: the segment from station k to the UAV above cell (iy, ix) clears all buildings.

    The UAV sits at the cell centre, ``ground + altitude`` high. The segment is sampled every
    ``100 / samples_per_100m`` metres along its horizontal projection (default: two samples per
    cell, spacing ``cell_size / 2``); a sample is blocked when the segment there is below the
    building top (ground + height) of the nearest cell. The station's own cell never blocks (a
    mast or rooftop antenna stands above its own building).
    """
    win = city.window
    ny, nx = win.shape
    c = win.cell_size
    if samples_per_100m is not None and not (np.isfinite(samples_per_100m) and samples_per_100m > 0):
        raise ValueError(f"samples_per_100m must be a positive number, got {samples_per_100m}")
    spacing = c / 2.0 if samples_per_100m is None else 100.0 / float(samples_per_100m)
    ground = city.ground_or_zero
    top = (ground + city.heights).ravel()
    xs, ys = win.cell_centers()
    gx, gy = (a.ravel() for a in np.meshgrid(xs, ys))
    uav_z = ground.ravel() + city.altitude
    los = np.ones((len(city.stations), ny * nx), dtype=bool)
    steps = spacing * np.arange(1, chunk + 1)[:, None]  # [J, 1] sample offsets within a chunk, metres
    for k, (sx, sy, sz) in enumerate(city.stations):
        own = min(max(int((sy - win.y0) // c), 0), ny - 1) * nx + min(max(int((sx - win.x0) // c), 0), nx - 1)
        top_k = top.copy()
        top_k[own] = -np.inf
        dist_h = np.hypot(gx - sx, gy - sy)
        # per cell, in grid units: start (fx, fy) and unit direction per metre of horizontal travel
        with np.errstate(divide="ignore", invalid="ignore"):
            ux, uy = (gx - sx) / dist_h / c, (gy - sy) / dist_h / c
            slope = (uav_z - sz) / dist_h
        fx, fy = (sx - win.x0) / c, (sy - win.y0) / c
        active = np.flatnonzero(dist_h > spacing)
        start = 0.0
        while active.size:
            s = start + steps  # [J, 1]
            ix = np.clip((fx + ux[active] * s).astype(np.intp), 0, nx - 1)
            iy = np.clip((fy + uy[active] * s).astype(np.intp), 0, ny - 1)
            seg_z = sz + slope[active] * s
            inside = s < dist_h[active]  # samples beyond the UAV are not on the segment
            blocked = ((seg_z < top_k[iy * nx + ix]) & inside).any(axis=0)
            los[k, active[blocked]] = False
            start += chunk * spacing
            active = active[~blocked & (dist_h[active] > start + spacing)]
    return los.reshape(-1, ny, nx)


def a2g_path_loss_db(d3d, h_uav, los, frequency_hz: float, environment: str = "urban") -> np.ndarray:
    """Mean path loss (dB) of 3GPP TR 36.777 Annex B, Table B-2, for an aerial UE at height ``h_uav``.

    ``environment="urban"`` is UMa-AV (valid 22.5 m < h_UT <= 300 m, BS at 25 m):
      LoS   28.0 + 22 log10(d3D) + 20 log10(fc)
      NLoS  max(LoS, -17.5 + (46 - 7 log10(h_UT)) log10(d3D) + 20 log10(40 pi fc / 3))
    ``environment="rural"`` is RMa-AV (valid 10 m < h_UT <= 300 m, BS at 35 m):
      LoS   max(23.9 - 1.8 log10(h_UT), 20) log10(d3D) + 20 log10(40 pi fc / 3)
      NLoS  max(LoS, -12 + (35 - 5.3 log10(h_UT)) log10(d3D) + 20 log10(40 pi fc / 3))
    with fc in GHz and d3D in metres (clamped to >= 1 m). TR 36.777 is specified for 0.7-4 GHz;
    at the paper's 450 MHz carrier it is extrapolated through its frequency terms. ``los`` is given by
    the caller (here: the building map), not drawn from the 3GPP LoS probability; no shadow fading.
    """
    if environment not in CHANNEL_MODELS:
        raise ValueError(f"environment must be one of {sorted(CHANNEL_MODELS)}, got {environment!r}")
    if not frequency_hz > 0:
        raise ValueError(f"frequency_hz must be positive, got {frequency_hz}")
    log_d = np.log10(np.maximum(np.asarray(d3d, dtype=np.float64), MIN_DISTANCE_M))
    log_h = np.log10(np.asarray(h_uav, dtype=np.float64))
    fc = frequency_hz / 1e9
    free_space_term = 20.0 * np.log10(40.0 * np.pi * fc / 3.0)
    if environment == "urban":
        pl_los = 28.0 + 22.0 * log_d + 20.0 * np.log10(fc)
        pl_nlos = -17.5 + (46.0 - 7.0 * log_h) * log_d + free_space_term
    else:
        pl_los = np.maximum(23.9 - 1.8 * log_h, 20.0) * log_d + free_space_term
        pl_nlos = -12.0 + (35.0 - 5.3 * log_h) * log_d + free_space_term
    return np.where(los, pl_los, np.maximum(pl_los, pl_nlos))


def analytic_path_gain(
    city: City,
    frequency_hz: float,
    environment: str = "urban",
    samples_per_100m: float | None = None,
    antenna: AntennaConfig | None = None,
    plan: AntennaPlan | None = None,
) -> np.ndarray:
    """Linear path gain [T, ny, nx] from each transmitter to the UAV above each cell.

    10^((G_tx - PL) / 10): the TR 36.777 path loss times the transmitter's antenna gain towards
    the UAV along the direct path (:class:`~uav_tl.radio.antenna.AntennaPlan`; for NLoS links too,
    an approximation: the ray tracer weights every path by its own departure direction). The
    UAV's antenna is isotropic, as in Sionna's radio maps. Transmitters are the sites' sectors in
    :class:`AntennaPlan` order (``[site 0 sector 0, site 0 sector 1, ...]``); one per site for omni.
    """
    plan = plan or AntennaPlan(antenna or AntennaConfig(), city.stations)  # plan: one given, e.g. with errors
    xs, ys = city.window.cell_centers()
    gx, gy = np.meshgrid(xs, ys)
    uav_z = city.ground_or_zero + city.altitude
    st = city.stations[:, :, None, None]
    d3d = np.sqrt((gx - st[:, 0]) ** 2 + (gy - st[:, 1]) ** 2 + (uav_z - st[:, 2]) ** 2)
    los = line_of_sight(city, samples_per_100m=samples_per_100m)
    path_loss = a2g_path_loss_db(d3d, city.altitude, los, frequency_hz, environment)
    uav = np.stack([gx, gy, uav_z], axis=-1)
    gain_db = plan.gain_db(uav) - path_loss[plan.site_of]
    return 10.0 ** (gain_db / 10.0)
