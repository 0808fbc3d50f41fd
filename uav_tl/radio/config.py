"""The radio map's typed config (``radio.*``): :class:`RadioConfig`, the station antennas
(:class:`AntennaConfig`, ``radio.antenna.*``) and the :data:`CHANNELS` registry (``radio.channel``).

Nothing here imports NumPy, SciPy or Sionna: the command line reads the schema without loading
the channels (:mod:`uav_tl.radio.builder` and :mod:`uav_tl.radio.antenna` use these and
re-export them). The built-in channels are listed by ``"module:attribute"``, imported when first used.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Optional

from uav_tl.ranges import bounded, check_ranges
from uav_tl.registry import Registry

# radio.channel -> a function (City, RadioConfig, GainMapCache) -> GainMap
CHANNELS: Registry = Registry(
    "radio channel",
    {
        "auto": "uav_tl.radio.builder:auto_channel",
        "raytrace": "uav_tl.radio.builder:raytraced_channel",
        "analytic": "uav_tl.radio.builder:analytic_channel",
    },
)
# env.prior -> a function (CityConfig, City or None, the true RadioMap, RadioConfig) -> the RadioMap the
# policy observes (uav_tl.radio.twin): the truth itself (an oracle) or the operator's prediction of it
PRIORS: Registry = Registry(
    "prior radio map",
    {
        "truth": "uav_tl.radio.twin:truth_prior",
        "analytic": "uav_tl.radio.twin:analytic_prior",
        "raytraced": "uav_tl.radio.twin:raytraced_prior",
    },
)
PATTERNS = ("tr38901", "hw_dipole")  # element patterns of a sector panel (uav_tl.radio.antenna)


@dataclass
class AntennaConfig:
    """The antennas of every site (typed config behind ``radio.antenna``)."""

    sectors: int = bounded(3, ge=0)  # transmitters per site; 0: one omnidirectional vertical half-wave dipole
    pattern: str = bounded("tr38901", choices=PATTERNS)  # element pattern of a sector panel
    rows: int = bounded(8, ge=1)  # elements in the panel's vertical column
    spacing_wavelengths: float = bounded(0.5, gt=0)  # vertical element spacing
    electrical_tilt_deg: float = bounded(10.0, ge=-90, le=90)  # down-tilt by precoding (degrees below the horizon)
    mechanical_tilt_deg: float = bounded(0.0, ge=-90, le=90)  # down-tilt by pitching the panel
    azimuth_offset_deg: float = 30.0  # boresight of the first sector (from east, counter-clockwise)

    def validate(self) -> None:
        check_ranges(self, "radio.antenna.")

    @property
    def omni(self) -> bool:
        return self.sectors == 0

    def describe(self) -> str:
        if self.omni:
            return "omnidirectional vertical half-wave dipole per site"
        return (
            f"{self.sectors} sectors per site ({self.pattern} element, {self.rows}-element column at "
            f"{self.spacing_wavelengths:g} wavelengths, tilt {self.electrical_tilt_deg:g} deg electrical + "
            f"{self.mechanical_tilt_deg:g} deg mechanical, first boresight {self.azimuth_offset_deg:g} deg)"
        )


@dataclass
class PriorErrors:
    """How the operator's site database, which the priors plan with (``env.prior=analytic`` and
    ``raytraced``, :mod:`uav_tl.radio.twin`), differs from the network as built (typed config behind
    ``radio.prior_errors``): every sector of a site turned by the same error, drawn uniformly within
    +/- ``azimuth_deg`` per site, and every panel's down-tilt off by ``tilt_bias_deg`` (a mechanical
    pitch; negative: tilted up) at every site
    (the database predates a re-tilt), plus a per-site error within +/- ``tilt_deg``. Seeded per city
    (``seed`` and the city's name)."""

    azimuth_deg: float = bounded(5.0, ge=0, le=180)
    tilt_bias_deg: float = bounded(-2.0, ge=-30, le=30)
    tilt_deg: float = bounded(0.0, ge=0, le=30)
    seed: int = bounded(0, ge=0)


@dataclass
class TwinErrors:
    """How the operator's digital twin of a city, which the ray-traced prior is traced in
    (``env.prior=raytraced``, :mod:`uav_tl.radio.twin`), differs from the city as built, and how
    coarsely it is traced (typed config behind ``radio.twin_errors``; docs/twin-raytraced.md):

    * buildings with a plan area under ``min_footprint_m2`` are not in the twin (sheds, garages,
      kiosks: the structures open building data and cadastres miss first);
    * a share ``untagged_share`` of the buildings, drawn per building, carry no height in the twin's
      data and stand ``default_height_m`` tall (an OpenStreetMap importer's default for a building
      without ``height`` or ``building:levels``: 3 storeys of 3 m);
    * the others are known in whole storeys: their height rounded to a multiple of ``level_height_m``
      (at least one storey), as a height derived from ``building:levels`` is;
    * ``generic_material``: every surface, the ground included, is one ITU-R P.2040 concrete (the truth's
      ground is medium-dry ground);
    * ``samples_per_tx`` rays per transmitter, with no top-up where rays are missing (the truth shoots
      more and tops up: :class:`RadioConfig`).

    Drawn per city from ``seed`` and the city's name, so every run sees the same twin. The antennas
    are the site database's (:class:`PriorErrors`), as for the analytic prior."""

    min_footprint_m2: float = bounded(50.0, ge=0)
    untagged_share: float = bounded(0.5, ge=0, le=1)
    default_height_m: float = bounded(9.0, gt=0)
    level_height_m: float = bounded(3.0, gt=0)
    generic_material: bool = True
    samples_per_tx: int = bounded(3_000_000, ge=1)
    seed: int = bounded(0, ge=0)


@dataclass
class RadioConfig:
    channel: str = bounded("auto", choices=CHANNELS)
    frequency_hz: float = bounded(450e6, gt=0)
    samples_per_tx: int = bounded(10_000_000, ge=1)
    # coverage check: shoot more rays while more than this share of station-cell pairs got none
    max_no_ray_fraction: float = bounded(0.02, ge=0, le=1)
    max_samples_per_tx: int = bounded(40_000_000, ge=1)
    max_depth: int = bounded(3, ge=0)  # reflections
    diffraction: bool = True
    trace_seed: int = 0
    # fading behind psi: 0 Rayleigh, > 0 Rician with this K (linear). 10 (10 dB): a UAV above the roofs
    # sees its serving station mostly in line of sight (docs/task.md, "Stations")
    k_factor: float = bounded(10.0, ge=0)
    noise_figure_db: float = 7.0
    bandwidth_hz: float = bounded(1e6, gt=0)
    outage_threshold_db: float = 0.0
    load: float = bounded(1.0, ge=0, le=1)  # share of the interferers' resources in use (1: full buffer)
    cache_dir: Optional[str] = None  # None: $UAV_TL_CACHE or ~/.cache/uav-tl/radio-maps
    antenna: AntennaConfig = field(default_factory=AntennaConfig)  # sectorised sites (uav_tl.radio.antenna)
    prior_errors: PriorErrors = field(default_factory=PriorErrors)  # the priors' site database (analytic, raytraced)
    twin_errors: TwinErrors = field(default_factory=TwinErrors)  # the ray-traced prior's digital twin

    def validate(self) -> None:
        check_ranges(self, "radio.")
