"""The world's physics as pure array functions: one implementation for every backend.

Each function takes ``xp`` (``numpy`` or ``torch``) and arrays of that library with any
leading batch shape, so the natively batched TorchRL env (torch, ``[N]`` UAVs) and the
single-UAV gymnasium env (numpy) fly exactly the same world.

Moves: 0 = north (+y), 1 = south (-y), 2 = east (+x), 3 = west (-x).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from uav_tl.env.config import OBS_MODES, REWARDS, RewardParams

MOVES = ((0.0, 1.0), (0.0, -1.0), (1.0, 0.0), (-1.0, 0.0))
FAR_SCALE_M = 100.0  # tanh(d / 100 m) resolves offsets up to a few hundred metres
OBS_SCALE_M = 500.0  # positions and offsets in the observation: metres / 500, whatever the map's size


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

    @property
    def width(self) -> float:
        return self.nx * self.cell

    @property
    def height(self) -> float:
        return self.ny * self.cell


def obs_dim(mode: str, patch_size: int) -> int:
    if mode == "paper":
        return 5
    if mode == "relative":
        return 8
    if mode == "patch":
        return 8 + patch_size * patch_size
    raise ValueError(f"unknown observation mode {mode!r}; choose one of {', '.join(OBS_MODES)}")


def _as_int(xp, a):
    return xp.asarray(a, dtype=xp.int64)


def cell_xy(xp, geo: Geometry, pos):
    """Cell column and row ``(ix, iy)`` of positions ``[..., 2]``, clamped to the map."""
    ix = xp.clip(_as_int(xp, xp.floor((pos[..., 0] - geo.x0) / geo.cell)), 0, geo.nx - 1)
    iy = xp.clip(_as_int(xp, xp.floor((pos[..., 1] - geo.y0) / geo.cell)), 0, geo.ny - 1)
    return ix, iy


def cell_index(xp, geo: Geometry, pos, pad: int = 0):
    """Flat cell index ``iy * nx + ix`` (of the grid padded by ``pad`` cells on every side)."""
    ix, iy = cell_xy(xp, geo, pos)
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


def observe(xp, geo: Geometry, mode: str, pos, target, psi_padded=None, patch_offsets=None, patch_pad: int = 0):
    """Observation features, float32 ``[..., obs_dim]``.

    paper:    position (x, y, h) and target (x, y), normalised to [-1, 1] by the map's size;
    relative: position (from the map's centre) and the target offset in units of 500 m, whatever
              the map's size (a policy moved to a larger or smaller city reads distances the
              same), and tanh features of the offset at 100 m and at one step, which resolve the
              last few metres;
    patch:    relative + the k x k psi patch around the UAV (step spacing, psi = 1 off the map).
    """
    half = xp.asarray([geo.width / 2, geo.height / 2], dtype=pos.dtype)
    centre = xp.asarray([geo.x0, geo.y0], dtype=pos.dtype) + half
    p = (pos - centre) / half
    if mode == "paper":
        h = xp.zeros_like(p[..., :1]) + (geo.altitude / 100.0 - 1.0)
        parts = [p, h, (target - centre) / half]
    elif mode in ("relative", "patch"):
        off = target - pos
        parts = [(pos - centre) / OBS_SCALE_M, off / OBS_SCALE_M, xp.tanh(off / FAR_SCALE_M), xp.tanh(off / geo.step)]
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
