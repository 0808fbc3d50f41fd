"""The references a policy is scored against: the exact optimum and the map-blind path.

A move from cell u to cell v (one step along N/S/E/W) costs 1 + w_r * psi(v); an episode
ends at any cell whose centre lies within one step of the target, as in the world. Leaving
the map is never part of an optimal path. Dijkstra (scipy, in C) runs once per target on the
reversed graph, giving the optimal cost from every launch cell at once.

The map-blind reference (:func:`blind_costs`) is what a policy that never looks at the radio
map can expect: the exact mean cost of a path drawn uniformly among the fewest-steps paths
from the launch to the target, by path counting (no sampling).
"""

from __future__ import annotations

import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra
from scipy.special import gammaln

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
        self.step, self.w_r = float(step_length), float(w_r)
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
        # the cell each stored edge enters (its row), for set_psi
        self._entered = np.repeat(np.arange(ny * nx), np.diff(self._reverse.indptr))

    def set_psi(self, psi: np.ndarray) -> None:
        """Plan on another map of the same grid (``psi`` ``[ny * nx]`` or ``[ny, nx]``): each move then
        costs 1 + w_r psi of the cell it enters. A learner that plans on what it has learned of the
        map calls this as its estimate changes (:mod:`uav_tl.agent.mapping`)."""
        psi = np.asarray(psi, np.float64).reshape(-1)
        if psi.size != self._reverse.shape[0]:
            raise ValueError(f"a map of {psi.size} cells for a planner over {self._reverse.shape[0]}")
        self._reverse.data[:] = 1.0 + self.w_r * psi[self._entered]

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


def blind_costs(
    radio_map: RadioMap, step_length: float, w_r: float, launches: np.ndarray, targets: np.ndarray
) -> np.ndarray:
    """Exact expected cost, per launch/target pair, of a uniformly random fewest-steps path: [P].

    From the launch, moves of one step span the lattice launch + step * Z^2; the goal set is the
    lattice points on the map within one step of the target (where the world ends an episode).
    Let L be the fewest moves to any goal point; a path of L moves to a goal point g is monotone
    and meets no other goal point before g (that one would be nearer). Every such path is equally
    likely, so a lattice point v lies on ``f(v) b_g(v)`` of the ``N = sum_g C(L, |g_x|)`` paths, with
    ``f(v) = C(|v_x| + |v_y|, |v_x|)`` from the launch and ``b_g(v)`` likewise from v to g, and
    the expected cost is ``sum_g sum_v f(v) b_g(v) c(v) / N`` (c = 1 + w_r psi at v, launch
    excluded). ``inf`` where no goal point lies on the map.
    """
    geo, _ = grid_of(radio_map, step_length)
    step = float(step_length)
    psi = radio_map.psi.astype(np.float64)
    out = np.empty(len(launches))
    for p, (a, t) in enumerate(zip(np.asarray(launches, np.float64), np.asarray(targets, np.float64))):
        off = (t - a) / step
        lo, hi = np.floor(off - 1.0).astype(int), np.ceil(off + 1.0).astype(int)
        gi, gj = np.meshgrid(np.arange(lo[0], hi[0] + 1), np.arange(lo[1], hi[1] + 1), indexing="ij")
        gi, gj = gi.ravel(), gj.ravel()
        pts = a + step * np.stack([gi, gj], -1)
        goal = (np.hypot(pts[:, 0] - t[0], pts[:, 1] - t[1]) <= step + 1e-6) & dyn.inside(geo, pts)
        if not goal.any():
            out[p] = np.inf
            continue
        gi, gj = gi[goal], gj[goal]
        length = np.abs(gi) + np.abs(gj)
        keep = length == length.min()
        num, total = 0.0, 0.0
        for i_g, j_g in zip(gi[keep], gj[keep]):
            sx, sy = (1 if i_g >= 0 else -1), (1 if j_g >= 0 else -1)
            ai, aj = abs(int(i_g)), abs(int(j_g))
            vi, vj = np.meshgrid(np.arange(ai + 1), np.arange(aj + 1), indexing="ij")
            log_w = _log_binom(vi + vj, vi) + _log_binom(ai - vi + aj - vj, ai - vi)
            log_n = _log_binom(np.array(ai + aj), np.array(ai))
            w = np.exp(log_w - log_n)  # paths through v, per path to g
            v = a + step * np.stack([sx * vi, sy * vj], -1)
            ix, iy = dyn.cell_xy(np, geo, v)
            c = 1.0 + w_r * psi[iy, ix]
            c[0, 0] = 0.0  # the launch itself is not a move
            n_g = np.exp(log_n)
            num += n_g * float((w * c).sum())
            total += n_g
        out[p] = num / total
    return out


def _log_binom(n: np.ndarray, k: np.ndarray) -> np.ndarray:
    return gammaln(n + 1.0) - gammaln(k + 1.0) - gammaln(n - k + 1.0)


def area_entropy(area: Area) -> list[int]:
    """An area's centre and size in centimetres, as non-negative seed words."""
    return [int(round(v * 100.0)) % 2**32 for v in (area.cx, area.cy, area.width, area.height)]


def evaluation_pairs(
    launch_area: Area, target_area: Area, n: int, seed: int, origin, cell: float, step: float
) -> tuple[np.ndarray, np.ndarray]:
    """A fixed, seeded set of launch/target pairs, each more than two steps apart. The pairs are
    drawn from ``seed`` and the areas together, so cities with areas of their own get pairs of their
    own (one seed alone placed them alike relative to every city's areas)."""
    rng = np.random.default_rng([seed, *area_entropy(launch_area), *area_entropy(target_area)])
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
