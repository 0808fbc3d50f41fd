"""The world's physics as pure array functions: one implementation for every backend.

Each function takes ``xp`` (``numpy`` or ``torch``) and arrays of that library with any
leading batch shape, so the natively batched TorchRL env (torch, ``[N]`` UAVs) and the
single-UAV gymnasium env (numpy) fly exactly the same world.

Moves: 0 = north (+y), 1 = south (-y), 2 = east (+x), 3 = west (-x).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from uav_tl.env.config import OBS_MODES, REWARDS, RewardParams

MOVES = ((0.0, 1.0), (0.0, -1.0), (1.0, 0.0), (-1.0, 0.0))
FAR_SCALE_M = 100.0  # tanh(d / 100 m) resolves offsets up to a few hundred metres
OBS_SCALE_M = 500.0  # positions and offsets in the observation: metres / 500, whatever the map's size
CROP_SCALARS = 6  # crop: the target offset / 500 m, tanh(offset / 100 m), tanh(offset / step)
CROP_CHANNELS = 2  # crop: psi, off-map mask
COARSE_CHANNELS = 3  # crop with a coarse view: its mean psi, mean off-map share, and the target's point


@dataclass(frozen=True)
class Geometry:
    """Constants of one radio map, in metres and cells."""

    x0: float
    y0: float
    cell: float
    nx: int
    ny: int
    step: float  # metres per move
    altitude: float
    # a world of several cities (UAVWorld.from_cities) gives x0, y0, cell, nx, ny as per-UAV tensors
    # and stores its maps stacked in one flat array of rows of ``row`` cells, this map's first
    # cell at flat index ``base``; one map: row None (= nx), base 0
    row: object = None
    base: object = 0

    @property
    def width(self) -> float:
        return self.nx * self.cell

    @property
    def height(self) -> float:
        return self.ny * self.cell


def crop_channels(coarse: bool) -> int:
    """Image channels of a crop: psi and the off-map mask, then (``coarse``) the coarse view's three."""
    return CROP_CHANNELS + (COARSE_CHANNELS if coarse else 0)


def obs_layout(
    mode: str,
    patch_size: int,
    crop_cells: int = 31,
    crop_coarse_m: float = 0.0,
    measurements: int = 0,
    position_features: int = 0,
) -> tuple[int, int, int]:
    """``(scalar features, image channels, image side k)`` of an observation: the scalars come first,
    then ``channels x k x k`` image features, flattened row-major (rows south to north, columns west
    to east). ``paper``/``relative``: no image (0 channels, k = 0); ``patch``: 8 scalars and one
    psi channel of ``patch_size``; ``crop``: 6 scalars and two channels (psi, off-map) of
    ``crop_cells``, five with a coarse view (``crop_coarse_m`` > 0: :func:`observe`). The UAV's
    ``measurements`` (``env.measurements``) are the last scalars, in every mode, after the
    ``position_features`` (``relative`` and ``patch``: 4 per wavelength, :func:`position_encoding`;
    ``crop``: the position from the map's centre, 2, which a ``vin`` network encodes at every point)."""
    enc = 4 * int(position_features)
    if mode == "paper":
        base = 5, 0, 0
    elif mode == "relative":
        base = 8 + enc, 0, 0
    elif mode == "patch":
        base = 8 + enc, 1, int(patch_size)
    elif mode == "crop":  # with position features, the UAV's position (a vin network encodes it per point)
        base = CROP_SCALARS + (2 if position_features else 0), crop_channels(crop_coarse_m > 0), int(crop_cells)
    else:
        raise ValueError(f"unknown observation mode {mode!r}; choose one of {', '.join(OBS_MODES)}")
    return base[0] + int(measurements), base[1], base[2]


def obs_dim(*layout, **named) -> int:
    """Features per observation of :func:`obs_layout`'s arguments: its scalars plus its image."""
    scalars, channels, k = obs_layout(*layout, **named)
    return scalars + channels * k * k


def obs_layout_of(cfg) -> tuple[int, int, int]:
    """:func:`obs_layout` of a :class:`~uav_tl.env.config.WorldConfig`: (scalar features, image
    channels, image side)."""
    return obs_layout(
        cfg.obs_mode,
        cfg.patch_size,
        cfg.crop_cells,
        cfg.crop_coarse_m,
        cfg.measurements,
        cfg.position_features,
    )


def obs_dim_of(cfg) -> int:
    """Features per observation of a :class:`~uav_tl.env.config.WorldConfig`."""
    scalars, channels, k = obs_layout_of(cfg)
    return scalars + channels * k * k


POSITION_WAVELENGTHS_M = (40.0, 5120.0)  # the shortest and the longest wavelength of position_encoding


def position_encoding(xp, rel, n: int):
    """``[..., 4 n]``: sin and cos of 2 pi x / lambda and 2 pi y / lambda for ``n`` wavelengths lambda
    spaced evenly on a log scale over :data:`POSITION_WAVELENGTHS_M` (``rel``: metres from the map's centre)."""
    lo, hi = POSITION_WAVELENGTHS_M
    lam = np.geomspace(lo, hi, n) if n > 1 else np.array([lo])
    k = 2 * np.pi / lam
    if xp is not np:
        k = xp.as_tensor(k, dtype=rel.dtype, device=rel.device)
    ang = (rel[..., :, None] * k).reshape(*rel.shape[:-1], -1)  # [..., 2 n]: x at every wavelength, then y
    return xp.concatenate([xp.sin(ang), xp.cos(ang)], -1) if xp is np else xp.cat([xp.sin(ang), xp.cos(ang)], -1)


def measure(xp, history, psi):
    """The UAV's measurement record after a move: ``psi`` ([...], the truth at the cell it is in now)
    first, then ``history`` ([..., H]) shifted by one, its oldest value dropped."""
    if xp is np:
        return np.concatenate([np.asarray(psi, history.dtype)[..., None], history[..., :-1]], -1)
    return xp.cat([psi.to(history.dtype).unsqueeze(-1), history[..., :-1]], -1)


def image_layout(obs_dim: int, k: int) -> tuple[int, int]:
    """``(scalar features, channels)`` of an observation of ``obs_dim`` features ending in a k x k
    image: a crop (``CROP_SCALARS`` + 2 k^2, or + 5 k^2 with the coarse view: see :func:`obs_layout`)
    or else one channel (a patch)."""
    for coarse in (False, True):
        c = crop_channels(coarse)
        if k >= 1 and obs_dim == CROP_SCALARS + c * k * k:
            return CROP_SCALARS, c
    return obs_dim - k * k, 1


def _as_int(xp, a):
    return xp.asarray(a, dtype=xp.int64)


def _clip(xp, a, lo, hi):
    if xp is np or isinstance(hi, (int, np.integer)):
        return xp.clip(a, lo, hi)
    return xp.minimum(xp.maximum(a, xp.zeros_like(a) + lo), hi)  # per-UAV bounds (several cities)


def raw_cell_xy(xp, geo: Geometry, pos):
    """Cell column and row ``(ix, iy)`` of positions ``[..., 2]``, not clamped (off the map: < 0 or >= n)."""
    ix = _as_int(xp, xp.floor((pos[..., 0] - geo.x0) / geo.cell))
    iy = _as_int(xp, xp.floor((pos[..., 1] - geo.y0) / geo.cell))
    return ix, iy


def cell_xy(xp, geo: Geometry, pos):
    """Cell column and row ``(ix, iy)`` of positions ``[..., 2]``, clamped to the map."""
    ix, iy = raw_cell_xy(xp, geo, pos)
    return _clip(xp, ix, 0, geo.nx - 1), _clip(xp, iy, 0, geo.ny - 1)


def cell_index(xp, geo: Geometry, pos, pad: int = 0):
    """Flat cell index ``iy * nx + ix`` (of the grid padded by ``pad`` cells on every side); in a
    world of several cities, ``base + iy * row + ix`` in their stacked maps."""
    ix, iy = cell_xy(xp, geo, pos)
    if geo.row is not None:
        return geo.base + iy * geo.row + ix
    return (iy + pad) * (geo.nx + 2 * pad) + ix + pad


def inside(geo: Geometry, pos):
    x, y = pos[..., 0], pos[..., 1]
    return (x >= geo.x0) & (x < geo.x0 + geo.width) & (y >= geo.y0) & (y < geo.y0 + geo.height)


def distance(xp, a, b):
    d = a - b
    return xp.sqrt(d[..., 0] ** 2 + d[..., 1] ** 2)


def move(xp, geo: Geometry, pos, action, moves):
    """``moves`` is ``MOVES`` as an array of this backend, shape [4, 2]."""
    return pos + moves[action] * geo.step


def observe(
    xp,
    geo: Geometry,
    mode: str,
    pos,
    target,
    psi_padded=None,
    patch_offsets=None,
    patch_pad: int = 0,
    crop=None,
    coarse=None,
    scratch: dict | None = None,
    measured=None,
    position_features: int = 0,
):
    """Observation features, float32 ``[..., obs_dim]``.

    paper:    position (x, y, h) and target (x, y), normalised to [-1, 1] by the map's size;
    relative: position (from the map's centre) and the target offset in units of 500 m, whatever
              the map's size (a policy moved to a larger or smaller city reads distances the
              same), and tanh features of the offset at 100 m and at one step, which resolve the
              last few metres;
    patch:    relative + the k x k psi patch around the UAV (step spacing, psi = 1 off the map);
    crop:     the target offset features of relative (not the position: nothing ties the policy to
              one map), then the k x k crop of psi around the UAV at a fixed metric spacing
              (``crop``, a :class:`Crop`: see :func:`crop_features`) and its off-map mask; with a
              coarse view (``coarse``, a :class:`Crop` of a wider spacing over the box-averaged
              maps), its k x k mean psi and mean off-map share, and a channel that is 1 at the
              coarse point nearest the target (beyond the view: on its edge, along the target's
              bearing; :func:`target_point`).

    The map these read (``psi_padded``, ``crop``, ``coarse``) is the one the policy is shown: the
    truth, or the operator's prior of it (``env.prior``). ``measured`` ([..., H] or None): what the
    UAV measured of the truth (:func:`measure`), the last scalars before the image.

    ``scratch`` (torch): a dict the caller keeps between calls, for the crop's gathers to write
    into (:func:`crop_features`), so that the observation is the one fresh tensor of a call.
    """
    sensed = [] if measured is None else [measured.astype(pos.dtype) if xp is np else measured.to(pos.dtype)]
    if mode == "crop":
        off = target - pos
        cat = xp.concatenate if xp is np else xp.cat
        if position_features:  # a per-city learner's: the position from the map's centre
            centre = xp.asarray([geo.x0 + geo.width / 2, geo.y0 + geo.height / 2], dtype=pos.dtype)
            sensed = [(pos - centre) / OBS_SCALE_M, *sensed]
        parts = [
            off / OBS_SCALE_M,
            xp.tanh(off / FAR_SCALE_M),
            xp.tanh(off / geo.step),
            *sensed,
            crop_features(xp, geo, pos, crop, scratch, "crop"),
        ]
        if coarse is not None:
            parts += [
                crop_features(xp, geo, pos, coarse, scratch, "coarse"),
                target_point(xp, off, len_of(coarse), coarse.spacing_m),
            ]
        return xp.asarray(cat(parts, -1), dtype=xp.float32)
    half = xp.asarray([geo.width / 2, geo.height / 2], dtype=pos.dtype)
    centre = xp.asarray([geo.x0, geo.y0], dtype=pos.dtype) + half
    p = (pos - centre) / half
    if mode == "paper":
        h = xp.zeros_like(p[..., :1]) + (geo.altitude / 100.0 - 1.0)
        parts = [p, h, (target - centre) / half, *sensed]
    elif mode in ("relative", "patch"):
        off = target - pos
        parts = [
            (pos - centre) / OBS_SCALE_M,
            off / OBS_SCALE_M,
            xp.tanh(off / FAR_SCALE_M),
            xp.tanh(off / geo.step),
            *([position_encoding(xp, pos - centre, position_features)] if position_features else []),
            *sensed,
        ]
        if mode == "patch":
            idx = cell_index(xp, geo, pos, patch_pad)
            parts.append(psi_padded[idx[..., None] + patch_offsets])
    else:
        raise ValueError(f"unknown observation mode {mode!r}; choose one of {', '.join(OBS_MODES)}")
    cat = xp.concatenate if xp is np else xp.cat
    return xp.asarray(cat(parts, -1), dtype=xp.float32)


def pad_psi(geo: Geometry, psi: np.ndarray, patch_size: int, stride: int) -> tuple[np.ndarray, np.ndarray, int]:
    """Flattened psi padded with 1 (off-map counts as outage) and the patch's flat offsets."""
    pad = (patch_size // 2) * stride
    padded = np.pad(psi, pad, constant_values=1.0)
    width = geo.nx + 2 * pad
    r = (np.arange(patch_size) - patch_size // 2) * stride
    offsets = (r[:, None] * width + r[None, :]).reshape(-1)
    return padded.reshape(-1).astype(np.float32), offsets.astype(np.int64), pad


@dataclass(frozen=True)
class Crop:
    """What :func:`crop_features` gathers from, for one map or (stacked) several.

    The maps are padded by ``pad`` cells (off the map: psi = 1, mask = 1) and placed in blocks of
    the largest map's size plus padding, rows of ``row`` cells, first psi then the mask
    (``channel`` cells each). ``windows[i]`` is the crop's row of k sample points that starts at
    padded cell ``i``: ``table[i + offsets[j] - offsets[0]]`` with the offsets of that map, so a crop
    is a gather of 2 k rows. ``base``: the first cell of each UAV's map's block (0: one map);
    ``offsets``: ``[k]`` (or ``[..., k]`` per UAV) cell offsets of the sample points from the UAV's
    cell, the same along x and y; ``nx``, ``ny``: the largest map's size in cells; ``margin``: how
    far off the map (in cells) the UAV's cell is followed exactly (one step: edge=exit observes a
    UAV one step off the map), beyond which it is clamped. A coarse view's maps are box-averaged
    before they are tabled (:func:`crop_tables`, ``mean_m``)."""

    windows: object
    channel: int
    offsets: object
    pad: int
    row: int
    nx: int
    ny: int
    margin: int
    base: object = 0
    spacing_m: float = 0.0  # metres between sample points (crop_cell_m, or the coarse view's)


def crop_offsets(cell: float, crop_cells: int, crop_cell_m: float) -> np.ndarray:
    """Cell offsets of the crop's sample points (``crop_cell_m`` apart, centred on the UAV's cell
    centre) on a map of ``cell`` metre cells: the cell each point lies in (nearest-cell sampling)."""
    if crop_cells < 1 or crop_cells % 2 == 0:
        raise ValueError(f"env.crop_cells must be an odd number >= 1, got {crop_cells}")
    metres = (np.arange(crop_cells) - crop_cells // 2) * float(crop_cell_m)
    return np.floor(0.5 + metres / float(cell) + 1e-9).astype(np.int64)


def box_mean(a: np.ndarray, w: int) -> np.ndarray:
    """The mean of ``a`` ([ny, nx]) over the w x w square (w odd) centred on each cell, the cells
    beyond its edge reading 1 (off the map: psi 1, mask 1); an integral image, construction only."""
    h = w // 2
    p = np.pad(np.asarray(a, np.float64), h, constant_values=1.0)
    s = np.pad(p.cumsum(0).cumsum(1), ((1, 0), (1, 0)))
    return ((s[w:, w:] - s[:-w, w:] - s[w:, :-w] + s[:-w, :-w]) / (w * w)).astype(np.float32)


def crop_tables(
    geos: list[Geometry], maps: list[np.ndarray], crop_cells: int, crop_cell_m: float, mean_m: float = 0.0
) -> Crop:
    """The :class:`Crop` (numpy) of one or several maps (psi arrays ``[ny, nx]`` and their
    geometries); ``offsets`` is ``[K, k]``, one row per map, and ``base`` 0 (set per UAV).

    ``mean_m`` > 0 (a coarse view): each point reads the mean of psi and of the off-map mask over
    the square of about that side (an odd number of the map's cells) around it, not one cell."""
    offsets = np.stack([crop_offsets(g.cell, crop_cells, crop_cell_m) for g in geos])
    margin = max(int(math.ceil(g.step / g.cell)) for g in geos) + 1
    pad = int(np.abs(offsets).max()) + margin
    ny, nx = max(m.shape[0] for m in maps), max(m.shape[1] for m in maps)
    psi = np.ones((len(maps), ny + 2 * pad, nx + 2 * pad), np.float32)
    off = np.ones_like(psi)
    for c, m in enumerate(maps):  # construction only
        h, w = m.shape
        psi[c, pad : pad + h, pad : pad + w] = m
        off[c, pad : pad + h, pad : pad + w] = 0.0
        if mean_m > 0:
            width = int(round(mean_m / geos[c].cell)) | 1
            psi[c], off[c] = box_mean(psi[c], width), box_mean(off[c], width)
    block = psi[0].size
    table = np.concatenate([psi.reshape(-1), off.reshape(-1)])
    cells = np.arange(block)
    windows = np.empty((table.size, crop_cells), np.float32)
    for c in range(len(maps)):  # construction only
        idx = np.minimum(cells[:, None] + (offsets[c] - offsets[c, 0]), block - 1)
        for ch in (0, 1):
            first = ch * psi.size + c * block
            windows[first : first + block] = table[first + idx]
    return Crop(windows, psi.size, offsets, pad, nx + 2 * pad, nx, ny, margin, spacing_m=float(crop_cell_m))


def len_of(crop: Crop) -> int:
    """The side k of a crop (its sample points per row)."""
    return int(crop.windows.shape[-1])


def target_point(xp, off, k: int, spacing_m: float):
    """``[..., k^2]``: 1 at the point of a k x k view (``spacing_m`` apart, centred on the UAV) nearest
    the target offset ``off`` ``[..., 2]``, 0 elsewhere (rows south to north, columns west to east).
    A target beyond the view is drawn in to its edge along its bearing (the offset scaled down until
    its larger component reaches the edge)."""
    h = k // 2
    u = off / spacing_m
    reach = xp.abs(u).max(-1, keepdims=True) if xp is np else u.abs().amax(-1, keepdim=True)
    u = u * (h / xp.maximum(reach, h + 0 * reach))  # unchanged inside the view
    j = xp.floor(u + 0.5) + h
    j = _as_int(xp, xp.clip(j, 0, k - 1) if xp is np else j.clamp(0, k - 1))
    idx = j[..., 1] * k + j[..., 0]
    if xp is np:
        out = np.zeros((*idx.shape, k * k), np.float32)
        np.put_along_axis(out, idx[..., None], 1.0, -1)
        return out
    return xp.zeros((*idx.shape, k * k), dtype=xp.float32, device=idx.device).scatter_(-1, idx.unsqueeze(-1), 1.0)


def view_spacings(cfg) -> list[tuple[float, float]]:
    """``(spacing_m, mean_m)`` of each view a crop observation gathers, in order (a
    :class:`~uav_tl.env.config.WorldConfig`): the crop, then the coarse view if ``crop_coarse_m`` > 0."""
    coarse = [(cfg.crop_coarse_m, cfg.crop_coarse_m)] if cfg.crop_coarse_m > 0 else []
    return [(cfg.crop_cell_m, 0.0), *coarse]


def crop_table(geo: Geometry, psi: np.ndarray, crop_cells: int, crop_cell_m: float, mean_m: float = 0.0) -> Crop:
    """The :class:`Crop` of one map."""
    crop = crop_tables([geo], [np.asarray(psi, np.float32)], crop_cells, crop_cell_m, mean_m)
    return dataclasses.replace(crop, offsets=crop.offsets[0])


def crop_features(xp, geo: Geometry, pos, crop: Crop, scratch: dict | None = None, key: str = "crop"):
    """``[..., 2 k^2]``: psi at the k x k sample points around the UAV (rows south to north, columns
    west to east), then the off-map mask (1 where the point is off the map, where psi reads 1).

    The points lie ``crop_cell_m`` apart, centred on the centre of the UAV's cell, and each reads
    the cell it falls in (nearest cell: a 5 m map sampled every 10 m reads every other cell; a map
    coarser than the spacing repeats its cells). Both channels are one gather of 2 k precomputed
    rows (:class:`Crop`) per UAV, with no loop over UAVs.

    ``scratch`` (torch): the gather writes into ``scratch[key]`` (made, or remade for another batch
    size, as needed) instead of a fresh tensor, and the result is a view of it, valid until the
    next call with the same buffer: for a caller that copies it at once (:func:`observe`'s
    concatenation). A fresh tensor of tens of MB costs its page faults on every allocation."""
    ix, iy = raw_cell_xy(xp, geo, pos)
    m, off = crop.margin, crop.offsets
    ix = _clip(xp, ix, -m, crop.nx - 1 + m)
    iy = _clip(xp, iy, -m, crop.ny - 1 + m)
    start = ix + off[..., 0] + crop.pad + crop.base  # [...]: the first sample point's column, in its block
    rows = (iy[..., None] + off + crop.pad) * crop.row + start[..., None]  # [..., k]
    rows = xp.stack([rows, rows + crop.channel], -2)  # [..., 2, k]: psi, then the mask
    if xp is np:
        out = crop.windows[rows]
    else:
        idx = rows.reshape(-1)
        buf = None if scratch is None else scratch.get(key)
        if scratch is not None and (buf is None or buf.shape[0] != idx.shape[0]):
            buf = scratch[key] = xp.empty(idx.shape[0], len_of(crop), device=idx.device)
        out = xp.index_select(crop.windows, 0, idx, out=buf).reshape(*rows.shape, -1)
    return out.reshape(*out.shape[:-3], -1)


def transition(xp, geo: Geometry, rp: RewardParams, pos, target, action, moves, psi_flat, outage_flat):
    """One move of every UAV. Returns (new_pos, reward, reached, left, psi, in_outage, cost).

    ``cost`` is the planner's step cost 1 + w_r * psi(s'), the quantity the regret ratio uses.
    """
    new_pos = move(xp, geo, pos, action, moves)
    left = ~inside(geo, new_pos)
    if rp.edge == "fence":  # a move off the map is refused: the UAV stays and pays for its cell
        new_pos = xp.where(left[..., None], pos, new_pos)
        left = xp.zeros_like(left)
    d_old = distance(xp, pos, target)
    d_new = distance(xp, new_pos, target)
    reached = (d_new <= geo.step + 1e-6) & ~left
    idx = cell_index(xp, geo, new_pos)
    psi = xp.where(left, xp.ones_like(d_new), psi_flat[idx])
    in_outage = outage_flat[idx] & ~left
    cost = 1.0 + rp.w_r * psi
    if rp.kind == "paper":
        reward = -d_new / rp.distance_unit_m - rp.w_r * psi - rp.step_penalty
        reward = reward + rp.r_goal * reached - rp.c_out * left
    elif rp.kind == "shaped":
        phi_old = -d_old / geo.step
        phi_new = xp.where(reached, xp.zeros_like(d_new), -d_new / geo.step)
        reward = -cost + rp.gamma * phi_new - phi_old + rp.goal_bonus * reached - rp.exit_penalty * left
        reward = rp.scale * reward
    else:
        raise ValueError(f"unknown reward {rp.kind!r}; choose one of {', '.join(REWARDS)}")
    return new_pos, reward, reached, left, psi, in_outage, cost


def check_step_fits_grid(geo: Geometry) -> None:
    ratio = geo.step / geo.cell
    if not math.isclose(ratio, round(ratio), abs_tol=1e-9) or round(ratio) < 1:
        raise ValueError(
            f"step length {geo.step:g} m (speed x step time) must be a whole number of {geo.cell:g} m cells"
        )
