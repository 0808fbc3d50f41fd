"""Frames of the world as RGB arrays, numpy only (the gymnasium env's ``render_mode="rgb_array"``).

A frame is ``scale`` x ``scale`` pixels per map cell, north up: the outage probability psi in
grey (white: psi = 0, dark grey: psi = 1), the launch area (green outline) and target area
(purple outline), the path flown so far (orange), the target with the circle within which it
counts as reached (red) and the UAV (a blue disc). The marker colours are saturated and the map
is grey, so a marker's pixels are exactly those of its colour until another marker covers them.
"""

from __future__ import annotations

import numpy as np

from uav_tl.env.dynamics import Geometry
from uav_tl.env.users import Area

UAV_RGB = (0, 90, 255)
TARGET_RGB = (230, 0, 0)
PATH_RGB = (255, 150, 0)
LAUNCH_AREA_RGB = (0, 150, 0)
TARGET_AREA_RGB = (160, 0, 200)


def default_scale(geo: Geometry, min_side_px: int = 384) -> int:
    """Pixels per cell so that the frame's longer side has at least ``min_side_px`` pixels."""
    return max(1, -(-min_side_px // max(geo.nx, geo.ny)))


def psi_image(psi: np.ndarray, scale: int) -> np.ndarray:
    """The map's background, ``[ny * scale, nx * scale, 3]`` uint8: psi ``[ny, nx]`` (row 0 the
    southernmost) in grey, north up."""
    grey = np.rint(245.0 - 185.0 * np.clip(np.nan_to_num(psi, nan=1.0), 0.0, 1.0)).astype(np.uint8)
    grey = np.repeat(np.repeat(grey[::-1], scale, axis=0), scale, axis=1)
    return np.repeat(grey[:, :, None], 3, axis=2)


class Canvas:
    """Drawing in map metres on a frame of a map with geometry ``geo``."""

    def __init__(self, image: np.ndarray, geo: Geometry, scale: int):
        self.image, self.geo, self.scale = image, geo, scale
        self.h, self.w = image.shape[:2]

    def px(self, xy) -> tuple[float, float]:
        """(column, row) pixel coordinates of a point in metres (row 0 at the map's north edge)."""
        x, y = float(xy[0]), float(xy[1])
        per_m = self.scale / self.geo.cell
        return (x - self.geo.x0) * per_m, self.h - (y - self.geo.y0) * per_m

    def disc(self, xy, radius_px: float, rgb) -> None:
        c, r = self.px(xy)
        r0, r1 = max(0, int(np.floor(r - radius_px))), min(self.h, int(np.ceil(r + radius_px)) + 1)
        c0, c1 = max(0, int(np.floor(c - radius_px))), min(self.w, int(np.ceil(c + radius_px)) + 1)
        if r0 >= r1 or c0 >= c1:
            return
        rows, cols = np.ogrid[r0:r1, c0:c1]
        inside = (rows + 0.5 - r) ** 2 + (cols + 0.5 - c) ** 2 <= radius_px**2
        self.image[r0:r1, c0:c1][inside] = rgb

    def ring(self, xy, radius_px: float, rgb, width_px: float = 1.0) -> None:
        c, r = self.px(xy)
        reach = radius_px + width_px
        r0, r1 = max(0, int(np.floor(r - reach))), min(self.h, int(np.ceil(r + reach)) + 1)
        c0, c1 = max(0, int(np.floor(c - reach))), min(self.w, int(np.ceil(c + reach)) + 1)
        if r0 >= r1 or c0 >= c1:
            return
        rows, cols = np.ogrid[r0:r1, c0:c1]
        d = np.sqrt((rows + 0.5 - r) ** 2 + (cols + 0.5 - c) ** 2)
        self.image[r0:r1, c0:c1][np.abs(d - radius_px) <= width_px / 2] = rgb

    def rect(self, area: Area, rgb, width_px: int = 1) -> None:
        """The outline of an area, drawn just inside it."""
        (c0, r1), (c1, r0) = self.px(area.lo), self.px(area.hi)
        c0, c1 = max(0, int(round(c0))), min(self.w, int(round(c1)))
        r0, r1 = max(0, int(round(r0))), min(self.h, int(round(r1)))
        if c0 >= c1 or r0 >= r1:
            return
        wd = max(1, width_px)
        self.image[r0 : r0 + wd, c0:c1] = rgb
        self.image[max(r0, r1 - wd) : r1, c0:c1] = rgb
        self.image[r0:r1, c0 : c0 + wd] = rgb
        self.image[r0:r1, max(c0, c1 - wd) : c1] = rgb

    def polyline(self, points: np.ndarray, rgb, width_px: int = 1) -> None:
        """Segments between consecutive points (metres, ``[n, 2]``), ``width_px`` pixels wide."""
        if len(points) < 2:
            return
        px = np.array([self.px(p) for p in points])
        half = (max(1, width_px) - 1) / 2
        for (ca, ra), (cb, rb) in zip(px[:-1], px[1:]):
            n = int(np.ceil(max(abs(cb - ca), abs(rb - ra)))) + 1
            cs, rs = np.linspace(ca, cb, n), np.linspace(ra, rb, n)
            for dc in np.arange(-half, half + 1):
                for dr in np.arange(-half, half + 1):
                    cc = np.clip(np.floor(cs + dc).astype(int), 0, self.w - 1)
                    rr = np.clip(np.floor(rs + dr).astype(int), 0, self.h - 1)
                    self.image[rr, cc] = rgb


def draw_frame(
    background: np.ndarray,
    geo: Geometry,
    scale: int,
    launch_area: Area,
    target_area: Area,
    path: np.ndarray | None = None,
    target=None,
) -> np.ndarray:
    """A new frame: ``background`` (:func:`psi_image`, not modified), the areas, and when given
    the path flown (``[n, 2]`` metres, the UAV at its last point) and the target."""
    canvas = Canvas(background.copy(), geo, scale)
    line = max(1, scale // 2)
    canvas.rect(launch_area, LAUNCH_AREA_RGB, line)
    canvas.rect(target_area, TARGET_AREA_RGB, line)
    per_m = scale / geo.cell
    if target is not None:
        canvas.ring(target, geo.step * per_m, TARGET_RGB, line)  # reached within one step
        canvas.disc(target, max(1.5, 0.75 * scale), TARGET_RGB)
    if path is not None and len(path):
        canvas.polyline(np.asarray(path, dtype=np.float64), PATH_RGB, line)
        canvas.disc(path[-1], max(3.5, 2.0 * scale), UAV_RGB)
    return canvas.image
