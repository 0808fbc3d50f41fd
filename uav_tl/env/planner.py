"""The optimal reference: exact shortest paths on the world's own grid and move set.

A move from cell u to cell v (one step along N/S/E/W) costs 1 + w_r * psi(v); an episode
ends at any cell whose centre lies within one step of the target, as in the world. Leaving
the map is never part of an optimal path. Dijkstra (scipy, in C) runs once per target on the
reversed graph, giving the optimal cost from every launch cell at once.
"""

from __future__ import annotations

import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra

from uav_tl.env import dynamics as dyn
from uav_tl.env.users import Area
from uav_tl.radio.radio_map import RadioMap


def grid_of(radio_map: RadioMap, step_length: float) -> tuple[dyn.Geometry, np.ndarray]:
    """The map's geometry for moves of ``step_length`` and every cell centre, shape [ny * nx, 2]."""
    ny, nx = radio_map.shape
    (x0, y0), c = radio_map.origin, radio_map.cell_size
    geo = dyn.Geometry(x0=x0, y0=y0, cell=c, nx=nx, ny=ny, step=float(step_length), altitude=radio_map.altitude)
    dyn.check_step_fits_grid(geo)
    iy, ix = np.mgrid[0:ny, 0:nx]
    return geo, np.stack([x0 + (ix.reshape(-1) + 0.5) * c, y0 + (iy.reshape(-1) + 0.5) * c], -1)


class OptimalPlanner:
    def __init__(self, radio_map: RadioMap, step_length: float, w_r: float):
        self.map = radio_map
        self.step = float(step_length)
        self.geo, self._centres = grid_of(radio_map, self.step)
        ny, nx = radio_map.shape
        s = int(round(step_length / radio_map.cell_size))
        iy, ix = np.mgrid[0:ny, 0:nx]
        src, dst = [], []
        for dx, dy in dyn.MOVES:
            jx, jy = ix + int(dx) * s, iy + int(dy) * s
            ok = (jx >= 0) & (jx < nx) & (jy >= 0) & (jy < ny)
            src.append((iy * nx + ix)[ok])
            dst.append((jy * nx + jx)[ok])
        src, dst = np.concatenate(src), np.concatenate(dst)
        weight = 1.0 + w_r * radio_map.psi.reshape(-1).astype(np.float64)[dst]
        # reversed edges (v -> u): distances from the goal set are costs-to-go in the world
        self._reverse = csr_matrix((weight, (dst, src)), shape=(ny * nx, ny * nx))

    def cost_to_go(self, target: np.ndarray) -> np.ndarray:
        """Optimal cost from every cell to ``target`` (inf where unreachable), shape [ny * nx]."""
        d = np.sqrt(((self._centres - np.asarray(target, dtype=np.float64)) ** 2).sum(-1))
        goals = np.flatnonzero(d <= self.step + 1e-6)
        if len(goals) == 0:
            return np.full(len(self._centres), np.inf)
        dist = dijkstra(self._reverse, directed=True, indices=goals, min_only=True)
        dist[goals] = 0.0
        return dist

    def optimal_costs(self, launches: np.ndarray, targets: np.ndarray) -> np.ndarray:
        """Optimal episode cost for each launch/target pair, shape [P]."""
        launches, targets = np.asarray(launches, dtype=np.float64), np.asarray(targets, dtype=np.float64)
        cells = dyn.cell_index(np, self.geo, launches)
        out = np.empty(len(launches))
        for i, tgt in enumerate(targets):  # one C-level Dijkstra per target
            out[i] = self.cost_to_go(tgt)[cells[i]]
        return out


def evaluation_pairs(
    launch_area: Area, target_area: Area, n: int, seed: int, origin, cell: float, step: float
) -> tuple[np.ndarray, np.ndarray]:
    """A fixed, seeded set of launch/target pairs, each more than two steps apart."""
    rng = np.random.default_rng(seed)
    launches, targets = np.empty((0, 2)), np.empty((0, 2))
    while len(launches) < n:
        a = launch_area.sample_cell_centres(rng, n, origin, cell)
        b = target_area.sample(rng, n)
        ok = np.sqrt(((a - b) ** 2).sum(-1)) > 2 * step
        launches, targets = np.concatenate([launches, a[ok]]), np.concatenate([targets, b[ok]])
    return launches[:n], targets[:n]


def reward_optimal_episode(
    radio_map: RadioMap, cfg, launch: np.ndarray, target: np.ndarray, iterations: int = 1000, tol: float = 1e-9
) -> tuple[bool, float]:
    """Fly the exact optimum of the world's *reward* (not of the trajectory cost) for one pair.

    Value iteration over every cell with the world's own transition and reward
    (``cfg.reward``, discount ``cfg.reward.gamma``), then the greedy rollout from ``launch``.
    Returns (reached the target, trajectory cost sum(1 + w_r psi)). Dividing that cost by
    :meth:`OptimalPlanner.optimal_costs` tells how far a reward's optimum is from the
    trajectory problem's: a perfect learner cannot do better than this.
    """
    geo, pos = grid_of(radio_map, cfg.step_length)
    tgt = np.broadcast_to(np.asarray(target, dtype=np.float64), pos.shape)
    moves, psi, outage = np.asarray(dyn.MOVES), radio_map.psi.reshape(-1), radio_map.outage().reshape(-1)
    nxt, rew, end, cost, hit = [], [], [], [], []
    for a in range(len(dyn.MOVES)):
        p2, r, reached, left, _, _, c = dyn.transition(
            np, geo, cfg.reward, pos, tgt, np.full(len(pos), a), moves, psi, outage
        )
        nxt.append(dyn.cell_index(np, geo, p2))
        rew.append(r)
        end.append(reached | left)
        cost.append(c)
        hit.append(reached)
    nxt, rew, end, cost, hit = map(np.stack, (nxt, rew, end, cost, hit))
    gamma, v = cfg.reward.gamma, np.zeros(len(pos))
    for _ in range(iterations):
        q = rew + gamma * np.where(end, 0.0, v[nxt])
        v_new = q.max(0)
        if np.abs(v_new - v).max() < tol:
            break
        v = v_new
    s, total = int(dyn.cell_index(np, geo, np.asarray(launch, dtype=np.float64))), 0.0
    for _ in range(cfg.max_steps):
        a = int(q[:, s].argmax())
        total += float(cost[a, s])
        if end[a, s]:
            return bool(hit[a, s]), total
        s = int(nxt[a, s])
    return False, total
