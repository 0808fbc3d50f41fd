"""Publication figures of a city: building heights, mean SINR and outage probability, with the
stations and the launch and target areas drawn, axes in metres and a colour bar each."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.patches import Rectangle  # noqa: E402

from uav_tl.cities import Area, City  # noqa: E402
from uav_tl.radio import RadioMap  # noqa: E402


def draw_overlay(ax, stations: np.ndarray, launch: Area, target: Area) -> None:
    ax.scatter(
        stations[:, 0],
        stations[:, 1],
        marker="^",
        s=70,
        c="white",
        edgecolors="black",
        linewidths=1.2,
        label="station",
        zorder=5,
    )
    for area, colour, label in ((launch, "tab:green", "launch area"), (target, "tab:red", "target area")):
        (x0, y0) = area.lo
        ax.add_patch(Rectangle((x0, y0), area.width, area.height, fill=False, lw=2, ls="--", ec=colour, label=label))
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.14), ncol=3, fontsize=8, frameon=False)


def draw_panel(ax, fig, data: np.ndarray, extent, title: str, cmap: str, label: str, vmin=None, vmax=None) -> None:
    im = ax.imshow(data, origin="lower", extent=extent, cmap=cmap, vmin=vmin, vmax=vmax, interpolation="nearest")
    ax.set_title(title, fontsize=10)
    ax.set_xlabel("x (m, east)")
    ax.set_ylabel("y (m, north)")
    ax.set_aspect("equal")
    fig.colorbar(im, ax=ax, label=label, shrink=0.85)


def render_city(
    city: Optional[City],
    radio_map: RadioMap,
    launch: Area,
    target: Area,
    out_dir: str | Path,
    name: str,
    dpi: int = 150,
) -> list[Path]:
    """Write ``<name>_heights.png`` (if the city has geometry), ``<name>_sinr.png``, ``<name>_outage.png``
    and ``<name>_maps.png`` (all panels side by side); returns the paths."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    prov = radio_map.provenance
    sub = f"{prov.channel_model}, {prov.frequency_hz / 1e6:g} MHz, UAV at {radio_map.altitude:g} m"
    panels = []
    if city is not None:
        x0, x1, y0, y1 = city.window.extent
        panels.append(
            (
                "heights",
                city.heights,
                (x0, x1, y0, y1),
                f"{name}: building height",
                "viridis",
                "height above ground (m)",
                0,
                None,
            )
        )
    panels.append(
        (
            "sinr",
            radio_map.sinr_db,
            radio_map.extent,
            f"{name}: mean SINR ({sub})",
            "RdYlGn",
            "SINR of the serving station (dB)",
            -10,
            30,
        )
    )
    panels.append(
        (
            "outage",
            radio_map.psi,
            radio_map.extent,
            f"{name}: outage probability ({prov.fading})",
            "magma_r",
            "psi = Pr(SINR <= 0 dB)",
            0,
            1,
        )
    )
    paths = []
    for key, data, extent, title, cmap, label, vmin, vmax in panels:
        fig, ax = plt.subplots(figsize=(7, 5))
        draw_panel(ax, fig, data, extent, title, cmap, label, vmin, vmax)
        draw_overlay(ax, radio_map.stations, launch, target)
        fig.tight_layout()
        paths.append(out_dir / f"{name}_{key}.png")
        fig.savefig(paths[-1], dpi=dpi)
        plt.close(fig)
    fig, axes = plt.subplots(1, len(panels), figsize=(6.5 * len(panels), 5))
    for ax, (_key, data, extent, title, cmap, label, vmin, vmax) in zip(np.atleast_1d(axes), panels):
        draw_panel(ax, fig, data, extent, title, cmap, label, vmin, vmax)
        draw_overlay(ax, radio_map.stations, launch, target)
    fig.tight_layout()
    paths.append(out_dir / f"{name}_maps.png")
    fig.savefig(paths[-1], dpi=dpi)
    plt.close(fig)
    return paths
