"""`RadioMap`: per-cell SINR and outage probability on a regular grid at the UAV altitude.

Grid convention: arrays are indexed ``[iy, ix]``; cell ``(iy, ix)`` covers
``x in [x0 + ix*c, x0 + (ix+1)*c)`` and ``y in [y0 + iy*c, y0 + (iy+1)*c)`` where
``(x0, y0)`` is the ``origin`` (south-west corner, metres) and ``c`` the cell size.
+x is east, +y is north.
"""

from __future__ import annotations

import dataclasses
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from uav_tl.npzfile import read_npz, write_npz

FORMAT_VERSION = 1


class RadioMapError(ValueError):
    """A radio map (or a file holding one) is malformed."""


@dataclass(frozen=True)
class Provenance:
    """Where a radio map came from."""

    channel_model: str  # e.g. "sionna-rt", "3gpp-a2g", "procedural-log-distance"
    frequency_hz: float
    samples_per_tx: int = 0  # rays per station; 0 for analytic models
    fading: str = "rayleigh"  # small-scale fading behind psi: "rayleigh" or "rician(K=..)"
    notes: str = ""


@dataclass
class RadioMap:
    sinr_db: np.ndarray  # [ny, nx] mean SINR of the serving station (dB)
    psi: np.ndarray  # [ny, nx] outage probability Pr(SINR <= threshold) in [0, 1]
    origin: tuple[float, float]  # south-west corner (x0, y0), metres
    cell_size: float  # metres
    altitude: float  # UAV altitude of the map, metres
    stations: np.ndarray  # [K, 3] station positions (x, y, z), metres
    provenance: Provenance
    outage_threshold_db: float = 0.0
    extra: dict = field(default_factory=dict)  # free-form metadata, JSON-serialisable

    def __post_init__(self) -> None:
        self.sinr_db = np.asarray(self.sinr_db, dtype=np.float32)
        self.psi = np.asarray(self.psi, dtype=np.float32)
        self.stations = np.asarray(self.stations, dtype=np.float64)
        self.origin = tuple(float(v) for v in np.asarray(self.origin).reshape(-1))
        self.validate()

    def validate(self) -> None:
        def bad(name: str, why: str) -> RadioMapError:
            return RadioMapError(f"RadioMap.{name}: {why}")

        if self.sinr_db.ndim != 2 or min(self.sinr_db.shape) < 2:
            raise bad("sinr_db", f"expected a 2-D grid of at least 2x2 cells, got shape {self.sinr_db.shape}")
        if self.psi.shape != self.sinr_db.shape:
            raise bad("psi", f"shape {self.psi.shape} differs from sinr_db's {self.sinr_db.shape}")
        for name in ("sinr_db", "psi"):
            arr = getattr(self, name)
            n_bad = int((~np.isfinite(arr)).sum())
            if n_bad:
                raise bad(name, f"{n_bad} cells are NaN or inf")
        if self.psi.min() < 0.0 or self.psi.max() > 1.0:
            raise bad("psi", f"values must lie in [0, 1], found [{self.psi.min():.4g}, {self.psi.max():.4g}]")
        if len(self.origin) != 2 or not all(np.isfinite(self.origin)):
            raise bad("origin", f"expected two finite numbers (x0, y0), got {self.origin}")
        if not (np.isfinite(self.cell_size) and self.cell_size > 0):
            raise bad("cell_size", f"must be a positive number of metres, got {self.cell_size}")
        if not (np.isfinite(self.altitude) and self.altitude > 0):
            raise bad("altitude", f"must be a positive number of metres, got {self.altitude}")
        if self.stations.ndim != 2 or self.stations.shape[1] != 3 or len(self.stations) == 0:
            raise bad("stations", f"expected shape [K>=1, 3] (x, y, z), got {self.stations.shape}")
        if not np.isfinite(self.stations).all():
            raise bad("stations", "positions contain NaN or inf")
        if not isinstance(self.provenance, Provenance):
            raise bad("provenance", f"expected a Provenance, got {type(self.provenance).__name__}")

    # geometry -------------------------------------------------------------------------
    @property
    def shape(self) -> tuple[int, int]:
        return self.sinr_db.shape  # (ny, nx)

    @property
    def extent(self) -> tuple[float, float, float, float]:
        """(x_min, x_max, y_min, y_max) in metres."""
        ny, nx = self.shape
        x0, y0 = self.origin
        return (x0, x0 + nx * self.cell_size, y0, y0 + ny * self.cell_size)

    @property
    def size_m(self) -> tuple[float, float]:
        ny, nx = self.shape
        return (nx * self.cell_size, ny * self.cell_size)

    def outage(self) -> np.ndarray:
        """Boolean [ny, nx]: the mean SINR is at or below the outage threshold."""
        return self.sinr_db <= self.outage_threshold_db

    # persistence ----------------------------------------------------------------------
    def save(self, path: str | os.PathLike) -> Path:
        """Write an ``.npz`` atomically: a reader never sees a half-written file."""
        meta = {
            "origin": list(self.origin),
            "cell_size": self.cell_size,
            "altitude": self.altitude,
            "outage_threshold_db": self.outage_threshold_db,
            "provenance": dataclasses.asdict(self.provenance),
            "extra": self.extra,
        }
        return write_npz(path, meta, FORMAT_VERSION, sinr_db=self.sinr_db, psi=self.psi, stations=self.stations)

    @classmethod
    def load(cls, path: str | os.PathLike) -> "RadioMap":
        arrays, meta = read_npz(path, "radio map", FORMAT_VERSION, RadioMapError)
        return cls(
            sinr_db=arrays["sinr_db"],
            psi=arrays["psi"],
            stations=arrays["stations"],
            origin=tuple(meta["origin"]),
            cell_size=float(meta["cell_size"]),
            altitude=float(meta["altitude"]),
            outage_threshold_db=float(meta.get("outage_threshold_db", 0.0)),
            provenance=Provenance(**meta["provenance"]),
            extra=meta.get("extra", {}),
        )
