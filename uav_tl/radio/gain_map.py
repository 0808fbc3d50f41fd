"""`GainMap`: per-station path gain on a city's grid at the UAV altitude, the expensive part of a
radio map. SINR and outage probability are derived from it cheaply (:mod:`uav_tl.radio.builder`),
so one traced gain map serves every noise figure, fading model and threshold.
"""

from __future__ import annotations

import dataclasses
import hashlib
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from uav_tl.npzfile import read_npz, write_npz
from uav_tl.radio.radio_map import RadioMapError

GAIN_FORMAT_VERSION = 1


@dataclass
class GainMap:
    gain_db: np.ndarray  # [K, ny, nx] path gain per station (dB); NaN where no ray reached the cell
    origin: tuple[float, float]  # south-west corner of the grid, metres
    cell_size: float
    altitude: float
    stations: np.ndarray  # [K, 3]
    channel_model: str  # "sionna-rt", "3gpp-tr36777-uma-av", ...
    frequency_hz: float
    samples_per_tx: int = 0
    info: dict = field(default_factory=dict)  # solver settings, versions, timings, no-ray fraction

    def __post_init__(self) -> None:
        self.gain_db = np.asarray(self.gain_db, dtype=np.float32)
        self.stations = np.asarray(self.stations, dtype=np.float64).reshape(-1, 3)
        self.origin = tuple(float(v) for v in self.origin)
        if self.gain_db.ndim != 3 or self.gain_db.shape[0] != len(self.stations):
            raise RadioMapError(f"GainMap.gain_db: expected [K={len(self.stations)}, ny, nx], got {self.gain_db.shape}")
        if np.isinf(self.gain_db).any() or (self.gain_db[np.isfinite(self.gain_db)] > 0.0).any():
            raise RadioMapError("GainMap.gain_db: path gain must be finite and <= 0 dB (NaN marks a cell with no ray)")

    @property
    def missing(self) -> np.ndarray:
        return np.isnan(self.gain_db)

    @property
    def no_ray_fraction(self) -> float:
        return float(self.missing.mean())

    def checksum(self) -> str:
        return hashlib.sha256(np.ascontiguousarray(self.gain_db).tobytes()).hexdigest()

    def save(self, path: str | os.PathLike) -> Path:
        """Atomic write with a checksum of the gains, so a damaged file is detected on load."""
        meta = {k: v for k, v in dataclasses.asdict(self).items() if k not in ("gain_db", "stations")}
        meta["checksum"] = self.checksum()
        return write_npz(path, meta, GAIN_FORMAT_VERSION, gain_db=self.gain_db, stations=self.stations)

    @classmethod
    def load(cls, path: str | os.PathLike) -> "GainMap":
        arrays, meta = read_npz(path, "gain map", GAIN_FORMAT_VERSION, RadioMapError)
        checksum = meta.pop("checksum", None)
        gm = cls(gain_db=arrays["gain_db"], stations=arrays["stations"], **meta)
        if gm.checksum() != checksum:
            raise RadioMapError(f"gain map file {path} fails its checksum (damaged)")
        return gm
