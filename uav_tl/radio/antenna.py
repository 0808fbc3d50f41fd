"""Station antennas: the omnidirectional dipole, or sectorised sites with down-tilted panels.

A **site** (a station of a :class:`~uav_tl.cities.City`) carries ``sectors`` transmitters at one
position, each a vertical column of ``rows`` elements with the 3GPP TR 38.901 element pattern
(Table 7.3-1: 65 degree half-power beam widths, 8 dBi, 30 dB front-to-back), pointing at its own
azimuth and tilted down electrically (a phase progression across the column, the precoding a
real panel applies) and/or mechanically (the whole panel pitched down). The default plan is
the layout of 3GPP's macro-cell evaluations (TR 38.901 UMa, TR 36.873 3D-UMa, TR 36.777 for
aerial users): 3 sectors at 30, 150 and 270 degrees, 25 m masts, a column of 8 elements at half a
wavelength, 10 degrees of electrical down-tilt. It is what makes aerial coverage look as the
cellular-connected-UAV literature reports it: the main lobes point below the UAV, so a UAV above
the roofs is served by side lobes, with holes in the sky where a null of the serving panel
meets the side lobe of another. ``sectors=0`` is the single vertical half-wave dipole per site.

One implementation of the gain for both channels: the analytic channel multiplies its path loss
by :meth:`AntennaPlan.gain_db` towards the direct path, and the ray tracer hands the same plan to
Sionna RT (``pattern="tr38901"``, a ``PlanarArray`` column, each sector a ``Transmitter`` with its
orientation and a precoding vector for the electrical tilt), where every ray departs with the
gain of its own direction. Angles follow Sionna's conventions: zenith angle theta from +z,
azimuth phi from +x (east) counter-clockwise; an orientation (yaw, pitch, roll) rotates about
z, y, x, and a positive pitch points the boresight down.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from uav_tl.radio.config import PATTERNS, AntennaConfig  # noqa: F401  (defined there, re-exported)


@dataclass(frozen=True)
class Transmitter:
    """One radiating panel (or dipole) of a site."""

    site: int
    position: tuple[float, float, float]
    yaw: float  # radians
    pitch: float  # radians, positive = down


class AntennaPlan:
    """The transmitters of a set of sites, and the gain of each towards any direction.

    ``azimuth_errors_deg`` / ``tilt_errors_deg`` ([sites] or None): per-site turns of every sector of
    a site (counter-clockwise) and extra mechanical down-tilt, for a plan that is not the one built:
    an operator's site database off by a few degrees (:mod:`uav_tl.radio.twin`)."""

    def __init__(
        self,
        cfg: AntennaConfig,
        sites: np.ndarray,
        azimuth_errors_deg: np.ndarray | None = None,
        tilt_errors_deg: np.ndarray | None = None,
    ):
        cfg.validate()
        self.cfg = cfg
        self.sites = np.asarray(sites, dtype=np.float64).reshape(-1, 3)
        n_sec = max(cfg.sectors, 1)
        yaw = [np.deg2rad(cfg.azimuth_offset_deg + 360.0 * s / n_sec) if not cfg.omni else 0.0 for s in range(n_sec)]
        pitch = 0.0 if cfg.omni else np.deg2rad(cfg.mechanical_tilt_deg)
        zero = np.zeros(len(self.sites))
        d_yaw = np.deg2rad(zero if azimuth_errors_deg is None else np.asarray(azimuth_errors_deg, np.float64))
        d_pitch = np.deg2rad(zero if tilt_errors_deg is None or cfg.omni else np.asarray(tilt_errors_deg, np.float64))
        self.transmitters = [
            Transmitter(k, tuple(map(float, p)), float(y + d_yaw[k]), float(pitch + d_pitch[k]))
            for k, p in enumerate(self.sites)
            for y in yaw
        ]

    def __len__(self) -> int:
        return len(self.transmitters)

    @property
    def rows(self) -> int:
        return 1 if self.cfg.omni else self.cfg.rows

    @property
    def pattern(self) -> str:
        return "hw_dipole" if self.cfg.omni else self.cfg.pattern

    @property
    def positions(self) -> np.ndarray:
        """[T, 3] transmitter positions (a site's sectors share its position)."""
        return np.array([t.position for t in self.transmitters]).reshape(-1, 3)

    @property
    def site_of(self) -> np.ndarray:
        return np.array([t.site for t in self.transmitters], dtype=np.int64)

    def element_z(self) -> np.ndarray:
        """Element heights in wavelengths within a panel, top first (Sionna's PlanarArray order)."""
        m, d = self.rows, self.cfg.spacing_wavelengths
        return -d * np.arange(m) + (m - 1) * d / 2.0

    def precoding(self) -> np.ndarray:
        """Complex weights [rows] that steer the column ``electrical_tilt_deg`` below its horizon.

        Sionna sums element k's channel times weight k without conjugation, and element k sees
        the phase 2 pi z_k cos(theta); the weights cancel it at the tilt direction."""
        if self.cfg.omni:
            return np.ones(1, dtype=np.complex128)
        cos_t0 = np.cos(np.pi / 2 + np.deg2rad(self.cfg.electrical_tilt_deg))
        return np.exp(-2j * np.pi * self.element_z() * cos_t0) / np.sqrt(self.rows)

    def as_dict(self) -> dict:
        return {**asdict(self.cfg), "transmitters": len(self), "description": self.cfg.describe()}

    # gains ---------------------------------------------------------------------------------
    def gain_db(self, targets: np.ndarray) -> np.ndarray:
        """Antenna gain (dBi) of every transmitter towards points ``targets [..., 3]``: ``[T, ...]``."""
        pts = np.asarray(targets, dtype=np.float64)
        out = np.empty((len(self),) + pts.shape[:-1])
        for i, t in enumerate(self.transmitters):
            d = pts - np.asarray(t.position)
            out[i] = self.gain_towards_db(d, t.yaw, t.pitch)
        return out

    def gain_towards_db(self, direction: np.ndarray, yaw: float, pitch: float) -> np.ndarray:
        """Gain (dBi) of one panel with orientation (yaw, pitch, 0) towards ``direction [..., 3]``."""
        local = _to_local(np.asarray(direction, dtype=np.float64), yaw, pitch)
        r = np.linalg.norm(local, axis=-1)
        cos_theta = np.divide(local[..., 2], r, out=np.zeros_like(r), where=r > 0)
        theta = np.arccos(np.clip(cos_theta, -1.0, 1.0))
        phi = np.arctan2(local[..., 1], local[..., 0])
        if self.pattern == "hw_dipole":
            element = hw_dipole_gain_db(theta)
        else:
            element = tr38901_element_gain_db(theta, phi)
        return element + array_factor_db(cos_theta, self.element_z(), self.precoding())


def _to_local(d: np.ndarray, yaw: float, pitch: float) -> np.ndarray:
    """Global direction vectors into the panel's frame: R^T d with R = Rz(yaw) Ry(pitch)."""
    ca, sa, cb, sb = np.cos(yaw), np.sin(yaw), np.cos(pitch), np.sin(pitch)
    rot = np.array([[ca * cb, -sa, ca * sb], [sa * cb, ca, sa * sb], [-sb, 0.0, cb]])
    return d @ rot  # row vectors: (R^T d)^T = d^T R


def tr38901_element_gain_db(theta: np.ndarray, phi: np.ndarray) -> np.ndarray:
    """3GPP TR 38.901 Table 7.3-1 element gain (dBi) at zenith ``theta`` and azimuth ``phi`` (rad)."""
    phi = np.mod(phi + np.pi, 2 * np.pi) - np.pi
    beam = np.deg2rad(65.0)
    a_v = -np.minimum(12.0 * ((theta - np.pi / 2) / beam) ** 2, 30.0)
    a_h = -np.minimum(12.0 * (phi / beam) ** 2, 30.0)
    return -np.minimum(-(a_v + a_h), 30.0) + 8.0


def hw_dipole_gain_db(theta: np.ndarray) -> np.ndarray:
    """Vertical half-wave dipole (Balanis eq. 4-84, 2.15 dBi), with its null straight up and down."""
    s = np.sin(theta)
    with np.errstate(divide="ignore", invalid="ignore"):
        f = np.where(np.abs(s) < 1e-5, 0.0, np.cos(np.pi / 2 * np.cos(theta)) / np.where(s == 0, 1.0, s))
    return 10.0 * np.log10(np.maximum(1.643 * f**2, 1e-30))


def array_factor_db(cos_theta: np.ndarray, z: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """|sum_k w_k exp(j 2 pi z_k cos theta)|^2 in dB for element heights ``z`` (wavelengths)."""
    phase = np.exp(2j * np.pi * np.multiply.outer(cos_theta, z))  # [..., rows]
    af = np.abs(phase @ weights) ** 2
    return 10.0 * np.log10(np.maximum(af, 1e-30))
